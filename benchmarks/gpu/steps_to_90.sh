#!/usr/bin/env bash
# Issue #29's steps-to-90 % against DOF on the device machine: for each n in $FOLDS, `modsnake compare --folds n`
# of reuse from scratch (layer 1 for $L1 iterations, then layer 2, all inside $BR env steps) and of flat PPO
# ($BF env steps, 3x reuse's by default, as the issue asks), seeds $SEEDS, $W worlds, every run side by side.
# Held-out curves every $ER (reuse) / $EF (flat) env steps. A3C is not run here (its workers are CPU processes).
# Run in the background:  setsid nohup bash benchmarks/gpu/steps_to_90.sh > /tmp/s90.log 2>&1 &
# and poll with `bash benchmarks/gpu/poll.sh /tmp/s90` (it packs the results so far into $OUT).
# Expects the wheels and the project installed in /tmp/site (../shared/device/README.md).
# L2W: worlds of reuse's layer 2 alone (`compare --layer2-envs`; empty: $W). FLAT_FOLDS: the n that flat PPO runs on
# (default $FOLDS; empty: none, e.g. when the flat runs of an earlier campaign with the same settings stand).
# FOLDS empty (FOLDS= ): no reuse runs, e.g. flat PPO alone: FOLDS= FLAT_FOLDS=3 bash benchmarks/gpu/steps_to_90.sh
# SV: layer 1's --stack-validation (empty or "n": compare's default, each comparison's own folds; a number: that many).
# A smoke run on any device: DEV=cpu W=16 FOLDS=2 SEEDS=0 L1=2 BR=8000 BF=8000 ER=2000 EF=2000 QUICK=--quick
set -u
. "$(dirname "$0")/common.sh"
R=${R:-/tmp/s90}
DEV=${DEV:-cuda:0}
W=${W:-4096}; FOLDS=${FOLDS-4 6 8}; SEEDS=${SEEDS:-0 1 2}
# 60 layer-1 iterations of 4096 worlds = 5.9M steps (benchmarks/gpu/compare.sh: 98.4 % validation there)
L1=${L1:-60}; BR=${BR:-10000000}; BF=${BF:-30000000}; ER=${ER:-1000000}; EF=${EF:-2000000}
QUICK=${QUICK:-}; L2W=${L2W:-}; SV=${SV:-}; FLAT_FOLDS=${FLAT_FOLDS-$FOLDS}
campaign_dir
nseeds=$(echo $SEEDS | wc -w)
# every CUDA module the runs share, compiled once before they start side by side
# shellcheck disable=SC2086
job warm $M compare --quick --device "$DEV" --methods reuse flat --out "$R/warm"
for n in $FOLDS; do
  sv=$SV; [ "$sv" = n ] && sv=$n
  # shellcheck disable=SC2086
  job "reuse_n$n" $M compare --folds "$n" --methods "reuse:$L1" --budget "$BR" --eval-every "$ER" --seeds $SEEDS \
    --jobs "$nseeds" --device "$DEV" --num-envs "$W" ${L2W:+--layer2-envs "$L2W"} ${sv:+--stack-validation "$sv"} $QUICK --out "$R/n${n}_reuse" &
done
for n in $FLAT_FOLDS; do
  # shellcheck disable=SC2086
  job "flat_n$n" $M compare --folds "$n" --methods flat --budget "$BF" --eval-every "$EF" --seeds $SEEDS \
    --jobs "$nseeds" --device "$DEV" --num-envs "$W" $QUICK --out "$R/n${n}_flat" &
done
wait
all_done
