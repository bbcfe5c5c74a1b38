#!/usr/bin/env bash
# Written for layer 2's preset before 2026-12-21: under today's detour preset a layer-2 iteration is 12.5x that
# physics; pin the old preset's flags (listed in docs/lab/layer2.md §28, "The default") or cut the iterations.
# Issues #29 and #24 on the device machine (one GPU), every run side by side after one warm-up:
#   bench    the GPU physics of the default (servo) snake: chain solver against Newton's MuJoCo solver at 4k / 16k /
#            65k worlds (run beside the warm-up's compile, which is CPU work: compare the ratio, not the absolutes);
#   g6 / g8  layer 2 (the default: ik_local anchor, theta = sub-goal) over $PIPE, the CPU pipeline's fold policy,
#            on 6 and 8 folds, seeds $SEEDS, $IT_G iterations of $W worlds (does more data per iteration / more
#            iterations carry 8 folds past the CPU's 75 % at 300 iterations of 1024 worlds?);
#   lever 1  fold policies from scratch, $IT_L iterations of $W worlds, with absolute actions (a settled fold holds
#            a constant command) and, as the control, delta actions, seeds $FSEEDS; for each, theta = 0 on 4 and 8
#            folds (benchmarks/fold_settling.py, validation goals, CPU; taper 0 for absolute folds, whose actions it
#            would pull to mid-range) and layer 2 on 4 folds ($IT_G4 iterations);
#   flat36   flat PPO on 6 folds (36 DOF), seed 0, $B36 env steps, held-out curve every $EV36 steps;
#   cmpN     with CMP="N:BUDGET ...": `modsnake compare --folds N --methods reuse_pretrained flat` over $PIPE, seed 0,
#            held-out curves every $EVC steps (the steps-to-90 % figure on the task's current episode length);
#            seeds $CSEEDS, $CJOBS runs of each comparison at once;
#   learner  with LRUNS="e5 e3 h128 ...": layer 1 at the CPU pipeline's size ($LW worlds, $IT_LL iterations,
#            validation every 25) for seeds $LSEEDS and each variant: eN = N PPO epochs, bN = N mini-batches,
#            hN = [N, N] actor and critic (issue #24: does a cheaper update keep the fold's validation success?
#            chosen on validation, across seeds).
# Run in the background:  setsid nohup bash benchmarks/gpu/long_stacks.sh > /tmp/ls.log 2>&1 &
# and poll with `bash benchmarks/gpu/poll.sh /tmp/ls`. Expects the wheels installed in /tmp/site (compare.sh).
# Parts are skipped with BW="" (bench), FSEEDS="" (lever 1), B36=0 (flat36), GN="" (layer 2 over $PIPE).
# A smoke run of the script itself on any device: DEV=cpu BW=64 W=16 IT_G=2 IT_L=2 IT_G4=2 B36=2000 EV36=1000 EPISODES=8
set -u
. "$(dirname "$0")/common.sh"
R=${R:-/tmp/ls}
DEV=${DEV:-cuda:0}
W=${W:-4096}; IT_G=${IT_G:-300}; IT_L=${IT_L:-200}; IT_G4=${IT_G4:-150}; EPISODES=${EPISODES:-300}
SEEDS=${SEEDS:-0 1 2}; BW=${BW-4096 16384 65536}; GN=${GN-6 8}
# GSET: extra flags of every layer-2 run (e.g. "--set reuse.plan_chord=0.45"), GTAG names them in the run dirs;
# GSET2 / GTAG2 / SEEDS2: a second set of layer-2 runs beside the first (none unless GTAG2 is set)
GSET=${GSET:-}; GTAG=${GTAG:-}; GSET2=${GSET2:-}; GTAG2=${GTAG2:-}; SEEDS2=${SEEDS2:-$SEEDS}; FSEEDS=${FSEEDS-0 1}; B36=${B36:-60000000}; EV36=${EV36:-4000000}
LRUNS=${LRUNS:-}; LSEEDS=${LSEEDS:-0 1 2}; LW=${LW:-1024}; IT_LL=${IT_LL:-300}
CMP=${CMP:-}; EVC=${EVC:-2000000}; CJOBS=${CJOBS:-2}; CSEEDS=${CSEEDS:-0}
PIPE=${PIPE:-$REPO/runs/pipe_local}
campaign_dir PIPE
warm() {  # every CUDA module the runs share, compiled once before they start side by side
  job warm_local 900 $M train local --device "$DEV" --num-envs 64 --iterations 1 --set eval_episodes=64 --out "$R/warm_l" &&
    job warm_global 900 $M train global --local "$R/warm_l" --device "$DEV" --num-envs 64 --iterations 1 \
      --set eval_episodes=64 --set spec.n=4 --out "$R/warm_g" &&
    job warm_flat 900 $M train flat --device "$DEV" --num-envs 64 --iterations 1 --set eval_episodes=64 --out "$R/warm_f"
}
fold() {  # fold NAME SEED TAPER SET...: a fold policy from scratch, then theta = 0 on 4 / 8 folds and layer 2 on 4
  local name=$1 seed=$2 taper=$3; shift 3
  job "$name" 1500 $M train local --device "$DEV" --num-envs "$W" --iterations "$IT_L" --set eval_every=25 \
    --seed "$seed" "$@" --out "$R/$name"
  [ -f "$R/$name/policy.pt" ] || return
  for n in 4 8; do
    job "t0_${name}_n$n" 900 python3 "$REPO/benchmarks/fold_settling.py" --local "$R/$name" --folds $n \
      --episodes "$EPISODES" --goals validation --anchor ik_local --taper "$taper" &
  done
  job "g4_$name" 1500 $M train global --local "$R/$name" --device "$DEV" --num-envs "$W" --iterations "$IT_G4" \
    --set eval_every=25 --set spec.n=4 --set reuse.taper="$taper" --out "$R/g4_$name"
  wait
}
warm &
# shellcheck disable=SC2086
[ -n "$BW" ] && job bench 900 $M bench --device "$DEV" --worlds $BW --envs sim --solvers chain mujoco --seconds 2 \
  --out "$R/bench_gpu.json"
wait
layer2() {  # layer2 TAG "SEEDS" FLAGS: layer 2 over $PIPE on each of $GN folds, one run per seed
  local tag=$1 seeds=$2 flags=$3 n s
  for n in $GN; do
    for s in $seeds; do
      # shellcheck disable=SC2086
      job "g${n}${tag}_s$s" 1800 $M train global --local "$PIPE" --device "$DEV" --num-envs "$W" \
        --iterations "$IT_G" --seed "$s" --set eval_every=25 --set spec.n=$n $flags --out "$R/g${n}${tag}_s$s" &
    done
  done
}
layer2 "$GTAG" "$SEEDS" "$GSET"
[ -n "$GTAG2" ] && layer2 "$GTAG2" "$SEEDS2" "$GSET2"
for s in $FSEEDS; do
  fold "abs_s$s" "$s" 0 --set reach.action_mode=absolute &
  fold "delta_s$s" "$s" 0.2 &
done
for v in $LRUNS; do
  case $v in
    e*) flags="--set runner.algorithm.num_learning_epochs=${v#e}" ;;
    b*) flags="--set runner.algorithm.num_mini_batches=${v#b}" ;;
    h*) flags="--set runner.actor.hidden_dims=[${v#h},${v#h}] --set runner.critic.hidden_dims=[${v#h},${v#h}]" ;;
    *) echo "LRUNS: unknown variant $v" >> "$R/status"; continue ;;
  esac
  for s in $LSEEDS; do
    # shellcheck disable=SC2086
    job "l_${v}_s$s" 1800 $M train local --device "$DEV" --num-envs "$LW" --iterations "$IT_LL" --seed "$s" \
      $flags --out "$R/l_${v}_s$s" &
  done
done
for c in $CMP; do
  job "cmp${c%%:*}" 1800 $M compare --folds "${c%%:*}" --methods reuse_pretrained flat --local "$PIPE" \
    --budget "${c#*:}" --eval-every "$EVC" --seeds $CSEEDS --jobs "$CJOBS" --device "$DEV" --num-envs "$W" \
    --out "$R/cmp${c%%:*}" &
done
[ "$B36" != 0 ] && job flat36 1800 $M compare --folds 6 --methods flat --budget "$B36" --eval-every "$EV36" --seeds 0 --device "$DEV" \
  --num-envs "$W" --out "$R/flat36" &
wait
all_done
