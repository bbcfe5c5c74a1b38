#!/usr/bin/env bash
# Written for layer 2's preset before 2026-12-21: under today's detour preset a layer-2 iteration is 12.5x that
# physics; pin the old preset's flags (listed in docs/lab/layer2.md §28, "The default") or cut the iterations.
# Issue #14 §2's lead "train the fold on a moving base", on the device machine (one GPU):
#   1. fold policies, 4096 worlds: the 99.3 % fold ($LOCAL) trained 150 iterations more on a grounded mount (the
#      control), on a carrier swinging 0.15 rad and 0.3 rad (ReachConfig.base_motion), and one trained from scratch
#      for 200 iterations at 0.3 rad; every one chosen on grounded validation goals, held-out at the end (grounded);
#   2. for each of them and $LOCAL itself: theta = 0 on 3, 4 and 6 folds (benchmarks/fold_settling.py, 300
#      validation goals, CPU) and layer 2 on 4 folds (150 iterations of 4096 worlds, validation every 25).
# PART=2 (R=/tmp/mb2): the follow-up, fold policies from scratch on a grounded mount (seeds 0, 1: the controls),
# at 0.3 rad (seed 1) and at 0.6 rad (seed 0), each with its stacks; layer 2 over PART 1's scratch_bm30 fold 150
# iterations more on 4 folds (in place) and 300 on 6. PART=3 (R=/tmp/mb3) and PART=4 (R=/tmp/mb4): see their branches.
# Every setsid'd part must run to its end on the machine: a job started with a plain `&` in a device call was
# killed when the call returned (docs §16).
# Run in the background:  setsid bash benchmarks/gpu/moving_base.sh > /tmp/mb/mb.log 2>&1 &
# (W, IT_FT, IT_SCRATCH, IT_G, EPISODES shrink it for a smoke run) and poll with `bash benchmarks/gpu/poll.sh /tmp/mb`. Expects /tmp/site as compare.sh does.
set -u
. "$(dirname "$0")/common.sh"
R=${R:-/tmp/mb}
LOCAL=${LOCAL:-$REPO/runs/gpu_local_servo}
DEV=${DEV:-cuda:0}
W=${W:-4096}; IT_FT=${IT_FT:-150}; IT_SCRATCH=${IT_SCRATCH:-200}; IT_G=${IT_G:-150}; EPISODES=${EPISODES:-300}
campaign_dir LOCAL
stacks() {  # stacks NAME DIR: layer 2 on 4 folds (GPU) and theta = 0 on 3, 4, 6 folds (CPU) over fold policy DIR
  [ -f "$2/policy.pt" ] || return
  job "g4_$1" 900 $M train global --local "$2" --device $DEV --num-envs $W --iterations $IT_G \
    --set eval_every=25 --set spec.n=4 --out "$R/g4_$1" &
  for n in 3 4 6; do
    job "t0_$1_n$n" 900 python3 "$REPO/benchmarks/fold_settling.py" --local "$2" --folds $n --episodes $EPISODES &
  done
  wait
}
finetune() {  # finetune NAME MOTION: $IT_FT more iterations of $LOCAL's weights (its best checkpoint, iteration 340)
  mkdir -p "$R/$1"; cp "$LOCAL/model_best.pt" "$R/$1/model.pt"
  job "$1" 1200 $M train local --device $DEV --num-envs $W --iterations $IT_FT --resume --set eval_every=25 \
    --set reach.base_motion="$2" --out "$R/$1"
  stacks "$1" "$R/$1"
}
scratch() {  # scratch NAME SEED MOTION: a fold policy from scratch ($IT_SCRATCH iterations), then its stacks
  job "$1" 1200 $M train local --device $DEV --num-envs $W --iterations $IT_SCRATCH --set eval_every=25 --seed "$2" \
    --set reach.base_motion="$3" --out "$R/$1"
  stacks "$1" "$R/$1"
}
if [ "${PART:-1}" = 2 ]; then  # the follow-up: from-scratch controls and seeds, and layer 2 longer and on 6 folds
  scratch scratch_grounded 0 0.0 &
  scratch scratch_grounded_s1 1 0.0 &
  scratch scratch_bm30_s1 1 0.3 &
  scratch scratch_bm60 0 0.6 &
  G=${G:-$R/../mb/g4_scratch_bm30}
  [ -d "$G" ] && job g4_scratch_bm30_300 900 $M train global --local "$G/local" --device $DEV --num-envs $W \
    --iterations 150 --resume --set eval_every=25 --set spec.n=4 --out "$G" &
  [ -d "$G" ] && job g6_scratch_bm30 900 $M train global --local "$G/local" --device $DEV --num-envs $W \
    --iterations 300 --set eval_every=25 --set spec.n=6 --out "$R/g6_scratch_bm30" &
  wait
  all_done
  exit 0
fi
if [ "${PART:-1}" = 3 ]; then  # R=/tmp/mb3: seed 1 at 0.6 rad, 0.9 rad, and 2 / 3 / 4 folds over PART 2's 0.6 rad fold
  scratch scratch_bm60_s1 1 0.6 &
  scratch scratch_bm90 0 0.9 &
  F=${F:-$R/../mb2/scratch_bm60}; G4=$R/../mb2/g4_scratch_bm60
  [ -d "$G4" ] && job g4_scratch_bm60_300 900 $M train global --local "$G4/local" --device $DEV --num-envs $W \
    --iterations 150 --resume --set eval_every=25 --set spec.n=4 --out "$G4" &
  for n in 2 3; do
    [ -d "$F" ] && job "g${n}_scratch_bm60" 900 $M train global --local "$F" --device $DEV --num-envs $W \
      --iterations $IT_G --set eval_every=25 --set spec.n=$n --out "$R/g${n}_scratch_bm60" &
  done
  wait
  all_done
  exit 0
fi
if [ "${PART:-1}" = 4 ]; then  # R=/tmp/mb4: 0.9 rad seed 1 with layer 2 on 4 folds, and 6 folds over PART 3's 0.9 rad fold
  ( job scratch_bm90_s1 1200 $M train local --device $DEV --num-envs $W --iterations $IT_SCRATCH --set eval_every=25 \
      --seed 1 --set reach.base_motion=0.9 --out "$R/scratch_bm90_s1"
    job g4_scratch_bm90_s1 900 $M train global --local "$R/scratch_bm90_s1" --device $DEV --num-envs $W \
      --iterations $IT_G --set eval_every=25 --set spec.n=4 --out "$R/g4_scratch_bm90_s1" ) &
  F=${F:-$R/../mb3/scratch_bm90}
  [ -d "$F" ] && job g6_scratch_bm90 900 $M train global --local "$F" --device $DEV --num-envs $W --iterations 300 \
    --set eval_every=25 --set spec.n=6 --out "$R/g6_scratch_bm90" &
  wait
  all_done
  exit 0
fi
# each fold policy's stacks start as soon as it is trained
stacks ref "$LOCAL" &
finetune ft_grounded 0.0 &
finetune ft_bm15 0.15 &
finetune ft_bm30 0.3 &
scratch scratch_bm30 0 0.3 &
wait
all_done
