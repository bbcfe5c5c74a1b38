#!/usr/bin/env bash
# Issue #29's scaling table over one frozen fold on the device machine (one GPU): the default layer 2 (`modsnake
# train global`, the global preset as it stands: 1024 worlds, its iterations, validation every 10, held-out at the
# kept iterate) over $LOCAL on n = $FOLDS folds, layer-2 seeds $SEEDS, every run side by side.
# Run in the background:  setsid nohup bash benchmarks/gpu/stack_table.sh > /tmp/st.log 2>&1 &
# and poll with `bash benchmarks/gpu/poll.sh /tmp/st`. Expects the wheels installed in /tmp/site (common.sh), and
# $LOCAL carried to the machine (runs/ is git-ignored: name it in the call's carry).
# A smoke run on any device: DEV=cpu W=16 FOLDS=2 SEEDS=0 EXTRA="--iterations 1 --set eval_episodes=16"
set -u
. "$(dirname "$0")/common.sh"
R=${R:-/tmp/st}
DEV=${DEV:-cuda:0}
W=${W:-1024}; FOLDS=${FOLDS:-2 3 4 6 8}; SEEDS=${SEEDS:-0 1 2}; EXTRA=${EXTRA:-}
LOCAL=${LOCAL:-$REPO/runs/bf16/local}
[ -f "$LOCAL/policy.pt" ] || { echo "stack_table.sh: LOCAL: no policy.pt in $LOCAL" >&2; exit 2; }
campaign_dir LOCAL
g() {  # g NAME N SEED FLAGS...: one default layer 2
  local name=$1 n=$2 seed=$3; shift 3
  # shellcheck disable=SC2086
  job "$name" $M train global --local "$LOCAL" --device "$DEV" --num-envs "$W" --seed "$seed" --set spec.n="$n" \
    $EXTRA "$@" --out "$R/$name"
}
# every CUDA module the runs share, compiled once before they start side by side
g warm 2 0 --iterations 1 --set eval_episodes=16 --num-envs 16
for n in $FOLDS; do
  for s in $SEEDS; do g "n${n}_s$s" "$n" "$s" & done
done
wait
all_done
