#!/usr/bin/env bash
# Issue #29's fold pick on the device machine (one GPU): the default layer 1 (`modsnake train local`, 1024 worlds,
# 300 iterations, validation every 25) for training seeds $SEEDS with every validated iterate kept
# (keep_validated), side by side; then benchmarks/fold_pick.py judges each iterate at θ = 0 on $FOLDS folds
# (validation goals) and reports which selection rule picks the iterate that serves every n.
# $MP: the update's bfloat16 autocast (default false: float32, what "auto" gives on a GPU and on CPUs without native
# bfloat16; true: the numerics of a CPU with it).
# Run in the background:  setsid nohup bash benchmarks/gpu/fold_pick.sh > /tmp/fp.log 2>&1 &
# and poll with `bash benchmarks/gpu/poll.sh /tmp/fp`. Expects the wheels installed in /tmp/site (common.sh).
# A smoke run on any device: DEV=cpu W=16 IT=2 SEEDS=0 EPISODES=16 FOLDS="2 3" bash fold_pick.sh
set -u
. "$(dirname "$0")/common.sh"
R=${R:-/tmp/fp}
DEV=${DEV:-cuda:0}
W=${W:-1024}; IT=${IT:-300}; SEEDS=${SEEDS:-0 1 2 3 4}; MP=${MP:-false}; EPISODES=${EPISODES:-1000}
FOLDS=${FOLDS:-2 3 4 6 8}; FROM=${FROM:-100}
campaign_dir
for s in $SEEDS; do
  job "s$s" $M train local --device "$DEV" --num-envs "$W" --iterations "$IT" --seed "$s" \
    --set runner.algorithm.use_mixed_precision="$MP" --set eval_episodes="$EPISODES" --set keep_validated=true \
    --out "$R/s$s" &
done
wait
runs=(); for s in $SEEDS; do runs+=("$R/s$s"); done
nf=$(wc -w <<< "$FOLDS")
# shellcheck disable=SC2086
job pick python3 "$REPO/benchmarks/fold_pick.py" --runs "${runs[@]}" --folds $FOLDS --episodes "$EPISODES" \
  --device "$DEV" --from-iteration "$FROM" --jobs "$nf" --out "$R/fold_pick.json"
all_done
