#!/usr/bin/env bash
# Issue #14 §3 on the device machine: `modsnake compare --folds N --num-envs 4096` for n = 2, 4 (three seeds) and
# 8 (one seed): reuse from scratch (layer 1 for $L1 iterations of 4096 worlds, then layer 2, all in the budget),
# reuse over a trained fold policy (layer 2 only) and flat PPO, on the GPU. A3C is not run here (its Hogwild
# workers are CPU processes).
# Run in the background:
#   setsid bash benchmarks/gpu/compare.sh > /tmp/cmp/compare.log 2>&1 &
# Expects the wheels and the project installed in /tmp/site (../shared/device/README.md) and the trained fold
# policy at $LOCAL (default runs/gpu_local_servo of the checkout). $R/status says what finished and how. Poll
# with `bash benchmarks/gpu/poll.sh $R` in every call: it packs the results so far into $OUT (a machine was lost
# once with every run but two finished and nothing brought back: docs/gpu/compare_h100_lost_lease.txt).
# Measured on an H100 host (16 cores): 4 layer-2 runs of 4096 worlds side by side ran 142k steps/s each; 21
# compare processes of the CPU presets' 1024 worlds ran 8k each (CPU-bound launches): about 12 processes at once.
# This script as it stands (16 processes of 4096 worlds): 37-47k steps/s each, ~670k/s in all, 17 minutes after a
# 1-minute warm-up (docs/lab/comparison.md §15, docs/gpu/compare_h100_s5/).
set -u
. "$(dirname "$0")/common.sh"
R=${R:-/tmp/cmp}
LOCAL=${LOCAL:-$REPO/runs/gpu_local_servo}
DEV=${DEV:-cuda:0}
W=${W:-4096}  # worlds of every PPO run
B2=${B2:-15000000}; B4=${B4:-35000000}; B8=${B8:-30000000}  # env-step budgets per method and seed
# layer-1 iterations of reuse from scratch: 60 of 4096 worlds = 5.9M steps, where the 500-iteration fold policy
# that reuse_pretrained reuses was at 98.4 % on validation goals (runs/gpu_local_servo/metrics.json)
L1=${L1:-60}
campaign_dir LOCAL
C="--device $DEV --num-envs $W --methods reuse:$L1 reuse_pretrained flat --local $LOCAL"

# 0. a smoke comparison compiles every CUDA module the runs share, once, before they start side by side
job warm 900 $M compare --quick --device $DEV --methods reuse reuse_pretrained flat --local $LOCAL --out "$R/warm" &
wait

# 1. the comparisons (each child logs under its --out/logs): 16 processes at once (the host has 16 cores)
job c4 1800 $M compare --folds 4 --budget "$B4" --eval-every 2000000 $C --seeds 0 1 2 --jobs 9 --out "$R/c4" &
job c8 1800 $M compare --folds 8 --budget "$B8" --eval-every 2000000 $C --seeds 0 --jobs 3 --out "$R/c8" &
job c2 1800 $M compare --folds 2 --budget "$B2" $C --seeds 0 1 2 --jobs 4 --out "$R/c2" &
wait
all_done
