#!/usr/bin/env bash
# Issue #14 §3 on the device machine: `modsnake compare --folds N` for n = 2, 4 (three seeds) and 8 (one seed),
# the PPO methods on the GPU (reuse from scratch, reuse over a trained fold policy, flat PPO), side by side with
# a few layer-2 probes of §2 (validation goals). A3C is not run here (its Hogwild workers are CPU processes).
# Run in the background:
#   setsid bash benchmarks/gpu/compare.sh > /tmp/cmp/compare.log 2>&1 &
# Expects the wheels and the project installed in /tmp/site (../shared/device/README.md) and the trained fold
# policy at $LOCAL (default runs/gpu_local_servo of the checkout). $R/status says what finished and how.
set -u
REPO=$(cd "$(dirname "$0")/../.." && pwd)
R=${R:-/tmp/cmp}
LOCAL=${LOCAL:-$REPO/runs/gpu_local_servo}
DEV=${DEV:-cuda:0}
B2=${B2:-20000000}; B4=${B4:-30000000}; B8=${B8:-40000000}  # env-step budgets per method and seed
PROBES=${PROBES:-0}  # 1: also the layer-2 probes and the §4 re-measurements below
mkdir -p "$R"
R=$(cd "$R" && pwd); LOCAL=$(cd "$LOCAL" && pwd)  # absolute: the runs start from /tmp
: > "$R/status"  # this campaign's lines only (phase 2 waits for one of them)
export PYTHONPATH=/tmp/site PYTHONUNBUFFERED=1 MODSNAKE_QUIET=1
cd /tmp
M="python3 -m modsnake_warp.cli"
run() {  # run NAME LIMIT CMD...: in the background, its log and exit code under $R
  local name=$1 limit=$2; shift 2
  echo "== $name start $(date +%T)" >> "$R/status"
  ( timeout "$limit" "$@" > "$R/$name.log" 2>&1; echo "== $name rc=$? end $(date +%T)" >> "$R/status" ) &
}
C="--device $DEV --methods reuse reuse_pretrained flat --local $LOCAL"

# 0. a smoke comparison compiles every CUDA module the runs share, once, before they start side by side
run warm 900 $M compare --quick $C --out "$R/warm"
wait

# 1. the comparisons (each child logs under its --out/logs) and the probes. Measured on an H100 host (16 cores):
# 21 compare processes of the CPU-sized presets (1024 worlds) beside 4 probes ran at 8k steps/s each (CPU-bound
# launches): 10 processes at a time is about what the host's cores feed.
run c2 1800 $M compare --folds 2 --budget "$B2" $C --seeds 0 1 2 --jobs 4 --out "$R/c2"
run c4 1800 $M compare --folds 4 --budget "$B4" $C --seeds 0 1 2 --jobs 4 --out "$R/c4"
run c8 1800 $M compare --folds 8 --budget "$B8" $C --seeds 0 --jobs 2 --out "$R/c8"
if [ "$PROBES" = 1 ]; then
  G="$M train global --local $LOCAL --device $DEV --num-envs 4096 --set eval_every=25"
  run p3 1800 $G --iterations 250 --set spec.n=3 --out "$R/p3"
  run p4 1800 $G --iterations 250 --set spec.n=4 --out "$R/p4"
  run p6 1800 $G --iterations 200 --set spec.n=6 --out "$R/p6"
  run p8 1800 $G --iterations 200 --set spec.n=8 --out "$R/p8"
fi
# 2. issue 14 §4 re-measured on validation once the 2-fold comparison frees its slots: the local curriculum (30 %
# of training goals near the mount against none) and layer 2's learning-rate schedule (fixed 3e-4 against rsl-rl's
# adaptive KL at 1e-3), both at the presets' sizes (1024 worlds, 300 iterations)
if [ "$PROBES" = 1 ]; then
  until grep -q "c2 rc=" "$R/status"; do sleep 5; done
  L="$M train local --device $DEV --iterations 300"
  run l_near30 1800 $L --out "$R/l_near30"
  run l_near0 1800 $L --set reach.near_goal_fraction=0.0 --out "$R/l_near0"
  G2="$M train global --local $LOCAL --device $DEV --iterations 300 --set spec.n=2"
  run g2_fixed 1800 $G2 --out "$R/g2_fixed"
  run g2_adaptive 1800 $G2 --set runner.algorithm.schedule=adaptive --set runner.algorithm.learning_rate=0.001 \
    --out "$R/g2_adaptive"
fi
wait
echo "== all done $(date +%T)" >> "$R/status"
