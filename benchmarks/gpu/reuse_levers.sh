#!/usr/bin/env bash
# Written for layer 2's preset before 2026-12-21: under today's detour preset a layer-2 iteration is 12.5x that
# physics; pin the old preset's flags (listed in docs/lab/layer2.md §28, "The default") or cut the iterations.
# Issue 29's levers 1, 3 and 5 on the device machine (one GPU), every fold policy over three seeds:
#   fold policies from scratch, 4096 worlds, $IT_L iterations (the local preset otherwise): grounded with delta
#   actions (the control), grounded with absolute actions (lever 1: a settled fold holds a constant command), and
#   delta on a base swinging 0.9 rad (lever 5, docs §16's best amplitude); each chosen on grounded validation
#   goals, held-out at the end;
#   for each: theta = 0 on 4 and 8 folds with the elbow and the re-planned ik_local anchors (lever 2;
#   benchmarks/fold_settling.py, 300 validation goals, CPU; the taper off for absolute folds, whose actions it
#   would pull to mid-range) and layer 2 on 4 folds ($IT_G iterations of 4096 worlds, validation every 25): the
#   default (elbow, sub-goal + residual) and ik_local with theta = sub-goal alone (levers 2 + 3);
#   the same stacks over $PIPE (default runs/pipe_local: `modsnake pipeline`'s CPU fold policy) when present, and
#   layer 2 over it on 6 and 8 folds (ik_local, sub-goal).
# PART=table (R=/tmp/rlt): layer 2 over $PIPE alone, ik_local + sub-goal, n = $FOLDS (2 3 4 6 8), seeds $SEEDS.
# Run in the background:  setsid nohup bash benchmarks/gpu/reuse_levers.sh > /tmp/rl.log 2>&1 &
# and poll with `bash benchmarks/gpu/poll.sh /tmp/rl`. Expects the wheels installed in /tmp/site (compare.sh).
set -u
. "$(dirname "$0")/common.sh"
R=${R:-/tmp/rl}
DEV=${DEV:-cuda:0}
W=${W:-4096}; IT_L=${IT_L:-200}; IT_G=${IT_G:-150}; EPISODES=${EPISODES:-300}; SEEDS=${SEEDS:-0 1 2}
PIPE=${PIPE:-$REPO/runs/pipe_local}  # the CPU pipeline's fold policy (modsnake pipeline's layer 1), if carried
campaign_dir PIPE
IKL="--set reuse.anchor=ik_local --set reuse.plan_every=1 --set reuse.plan_iterations=5"
stacks() {  # stacks NAME DIR TAPER: theta = 0 on 4 and 8 folds (elbow and ik_local anchors), layer 2 on 4 folds
  [ -f "$2/policy.pt" ] || return
  for n in 4 8; do
    job "t0_$1_n$n" 900 python3 "$REPO/benchmarks/fold_settling.py" --local "$2" --folds $n --episodes $EPISODES \
      --taper "$3" &
    job "t0ikl_$1_n$n" 900 python3 "$REPO/benchmarks/fold_settling.py" --local "$2" --folds $n --episodes $EPISODES \
      --taper "$3" --anchor ik_local --plan-every 1 --plan-iterations 5 &
  done
  job "g4_$1_default" 1200 $M train global --local "$2" --device $DEV --num-envs $W --iterations $IT_G \
    --set eval_every=25 --set spec.n=4 --set reuse.taper="$3" --out "$R/g4_$1_default" &
  # shellcheck disable=SC2086
  job "g4_$1_ikl" 1200 $M train global --local "$2" --device $DEV --num-envs $W --iterations $IT_G \
    --set eval_every=25 --set spec.n=4 --set reuse.taper="$3" --set reuse.theta=subgoal $IKL --out "$R/g4_$1_ikl" &
  wait
}
fold() {  # fold NAME SEED TAPER SET...: a fold policy from scratch, then its stacks
  local name=$1 seed=$2 taper=$3; shift 3
  job "$name" 1200 $M train local --device $DEV --num-envs $W --iterations $IT_L --set eval_every=25 --seed "$seed" \
    "$@" --out "$R/$name"
  stacks "$name" "$R/$name" "$taper"
}
if [ "${PART:-1}" = table ]; then  # R=/tmp/rlt: the scaling table's layer 2, ik_local + sub-goal over $PIPE, 3 seeds
  for n in ${FOLDS:-2 3 4 6 8}; do
    for s in $SEEDS; do  # shellcheck disable=SC2086
      job "g${n}_s$s" 1500 $M train global --local "$PIPE" --device $DEV --num-envs $W --iterations $IT_G --seed $s \
        --set eval_every=25 --set spec.n=$n --set reuse.theta=subgoal $IKL --out "$R/g${n}_s$s" &
    done
  done
  wait
  all_done
  exit 0
fi
if [ -f "$PIPE/policy.pt" ]; then
  stacks pipe "$PIPE" 0.2 &
  for n in 6 8; do  # shellcheck disable=SC2086
    job "g${n}_pipe_ikl" 1500 $M train global --local "$PIPE" --device $DEV --num-envs $W --iterations $IT_G \
      --set eval_every=25 --set spec.n=$n --set reuse.theta=subgoal $IKL --out "$R/g${n}_pipe_ikl" &
  done
fi
for s in $SEEDS; do
  fold "delta_s$s" "$s" 0.2 &
  fold "abs_s$s" "$s" 0 --set reach.action_mode=absolute &
  fold "bm90_s$s" "$s" 0.2 --set reach.base_motion=0.9 &
done
wait
all_done
