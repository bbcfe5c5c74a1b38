#!/usr/bin/env bash
# Issue #24's learner levers on the device machine (one GPU): layer 1 (`modsnake train local`, the local preset,
# 1024 worlds, $IT iterations) for each variant over training seeds $SEEDS, every run side by side. A variant is
# TAG or TAG=FLAGS (train's --set flags, `;` between them), e.g.
#   bash learner_levers.sh base "ep3=runner.algorithm.num_learning_epochs=3;runner.actor.hidden_dims=[128,128]"
# Each run's metrics.json holds its one-fold and 2-fold-stack validations every 25 iterations (validation goals),
# which is what the pipeline keeps its iterate by; a variant is judged there, and its CPU cost by
# benchmarks/learner_profile.py on the CPU. $MP (default true) forces the update's bfloat16 autocast, the CPU
# default's numerics (on a GPU "auto" gives float32).
# Run in the background:  setsid nohup bash benchmarks/gpu/learner_levers.sh VARIANTS > /tmp/ll.log 2>&1 &
# and poll with `bash benchmarks/gpu/poll.sh /tmp/ll`. Expects the wheels installed in /tmp/site (common.sh).
# A smoke run on any device: DEV=cpu W=16 IT=2 SEEDS=0 EPISODES=16 bash learner_levers.sh base
set -u
. "$(dirname "$0")/common.sh"
R=${R:-/tmp/ll}
DEV=${DEV:-cuda:0}
W=${W:-1024}; IT=${IT:-300}; SEEDS=${SEEDS:-0 1 2 3 4}; MP=${MP:-true}; EPISODES=${EPISODES:-1000}
[ $# -ge 1 ] || { echo "learner_levers.sh: name at least one variant, TAG or TAG=FLAGS" >&2; exit 2; }
campaign_dir
l() {  # l NAME SEED FLAGS...: one layer-1 run
  local name=$1 seed=$2; shift 2
  # shellcheck disable=SC2086
  job "$name" $M train local --device "$DEV" --num-envs "$W" --iterations "$IT" --seed "$seed" \
    --set runner.algorithm.use_mixed_precision="$MP" --set eval_episodes="$EPISODES" "$@" --out "$R/$name"
}
# every CUDA module the runs share, compiled once before they start side by side
l warm 0 --iterations 1 --set eval_episodes=16 --num-envs 16
for v in "$@"; do
  tag=${v%%=*}; flags=()
  if [[ $v == *=* ]]; then
    IFS=";" read -r -a sets <<< "${v#*=}"
    for s in "${sets[@]}"; do flags+=(--set "$s"); done
  fi
  for s in $SEEDS; do l "${tag}_s$s" "$s" "${flags[@]}" & done
done
wait
all_done
