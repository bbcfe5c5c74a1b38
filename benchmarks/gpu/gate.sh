#!/usr/bin/env bash
# Layer 1's one-fold gate (the local preset's stack_validation_alone_within, $GATE) downstream, on the device machine
# (one GPU): the default layer 1 (`modsnake train local`, its 8-fold probe) with the gate for training seeds $SEEDS with every
# validated iterate kept, side by side; then, for each seed whose gated pick differs from the ungated one (both
# replayed from its validation history with train.run_dir.kept_entry), the default layer 2 on $FOLDS folds over
# each of the two picks (layer-2 seed 0), side by side: which fold serves the stacks better, on validation goals (each
# layer 2's history) and held-out ones (its metrics).
# Since 2026-12-24 the default layer 1 on a GPU is 4096 worlds x 150 iterations (the local preset's on_device tier);
# the figures of 2026-12-23 were 1024 x 300: add `--set on_device=null` to the train command to repeat them.
# Run in the background:  setsid nohup bash benchmarks/gpu/gate.sh > /tmp/gate.log 2>&1 &
# and poll with `bash benchmarks/gpu/poll.sh /tmp/gate`. Expects the wheels installed in /tmp/site (common.sh).
# A smoke run on any device: DEV=cpu SEEDS=0 EXTRA1="--num-envs 16 --iterations 2 --set eval_every=1
#   --set eval_episodes=16" EXTRA2="--num-envs 16 --iterations 1 --set eval_episodes=16" FORCE=1 bash gate.sh
# (FORCE=1: run layer 2 over both picks even where they agree, so the smoke run exercises it).
set -u
. "$(dirname "$0")/common.sh"
R=${R:-/tmp/gate}
DEV=${DEV:-cuda:0}
SEEDS=${SEEDS:-0 1 2 3 4}; FOLDS=${FOLDS:-2 8}; GATE=${GATE:-0.01}; EXTRA1=${EXTRA1:-}; EXTRA2=${EXTRA2:-}; FORCE=${FORCE:-0}
campaign_dir
for s in $SEEDS; do
  # shellcheck disable=SC2086
  job "s$s" $M train local --device "$DEV" --seed "$s" --set keep_validated=true \
    --set stack_validation_alone_within="$GATE" $EXTRA1 --out "$R/s$s" &
done
wait
# the two picks of each seed: "SEED GATED UNGATED" per line
python3 - "$R" $SEEDS > "$R/picks.txt" <<'EOF'
import json, sys
from modsnake_warp.train.run_dir import kept_entry
R = sys.argv[1]
for s in sys.argv[2:]:
    m = json.load(open(f"{R}/s{s}/metrics.json"))
    within = json.load(open(f"{R}/s{s}/config.json"))["preset"].get("stack_validation_alone_within")
    gated, ungated = kept_entry(m["history"], within), kept_entry(m["history"], None)
    assert gated["iteration"] == m["selected_iteration"], (s, gated["iteration"], m["selected_iteration"])
    print(s, gated["iteration"], ungated["iteration"])
EOF
cat "$R/picks.txt" >> "$R/status"
while read -r s gated ungated; do
  [ "$gated" = "$ungated" ] && [ "$FORCE" != 1 ] && continue
  for it in $(printf '%s\n' "$gated" "$ungated" | sort -u); do
    local_dir=$(printf '%s/s%s/checkpoints/it_%05d' "$R" "$s" "$it")
    for n in $FOLDS; do
      # shellcheck disable=SC2086
      job "l2_s${s}_it${it}_n$n" $M train global --local "$local_dir" --device "$DEV" --seed 0 --set spec.n="$n" \
        $EXTRA2 --out "$R/l2_s${s}_it${it}_n$n" &
    done
  done
done < "$R/picks.txt"
wait
all_done
