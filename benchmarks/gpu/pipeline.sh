#!/usr/bin/env bash
# README's main job on the device machine: `modsnake pipeline --device cuda:0 --seed S` for each training seed of
# $SEEDS, the first alone (its wall time is README's figure; `job` writes its start and end in $R/status, its
# metrics.json its training times), the others side by side after it (their success rates; their times share the
# GPU). First, unless WARM=0, a `--quick` run compiles Warp's CUDA kernels, so the timed runs find them cached.
# Expects the wheels and the project installed in /tmp/site (common.sh).
#   R=/tmp/pl SEEDS="0 1 2" setsid nohup bash benchmarks/gpu/pipeline.sh > /tmp/pl.log 2>&1 &
# and poll with `bash benchmarks/gpu/poll.sh /tmp/pl`.
# A smoke run on any device: DEV=cpu SEEDS="0 1" QUICK=--quick WARM=0 bash benchmarks/gpu/pipeline.sh
set -u
. "$(dirname "$0")/common.sh"
R=${R:-/tmp/pl}
DEV=${DEV:-cuda:0}; SEEDS=${SEEDS:-0 1 2}; QUICK=${QUICK:-}; WARM=${WARM:-1}
campaign_dir
read -r -a seeds <<< "$SEEDS"
p() {  # p SEED: one whole main job
  # shellcheck disable=SC2086
  job "pipe_s$1" $M pipeline --device "$DEV" --seed "$1" $QUICK --out "$R/pipe_s$1"
}
[ "$WARM" = 1 ] && job warm $M pipeline --device "$DEV" --quick --out "$R/warm"
p "${seeds[0]}"
for s in "${seeds[@]:1}"; do p "$s" & done
wait
all_done
