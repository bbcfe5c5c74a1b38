#!/usr/bin/env bash
# Written for layer 2's preset before 2026-12-21: under today's detour preset a layer-2 iteration is 12.5x that
# physics; pin the old preset's flags (listed in docs/lab/layer2.md §28, "The default") or cut the iterations.
# Issue #14 on the device machine: the fold policy, the reuse stack on n = 2..8 folds and flat PPO, on the
# default (servo) snake, plus the reuse stack on the inertia_armature variant. Run in the background:
#   setsid bash benchmarks/gpu/scaling.sh > /tmp/gpu/scaling.log 2>&1 &
# Expects the wheels and the project installed in /tmp/site (../shared/device/README.md) and, for the variant,
# a local policy of the inertia_armature snake at $VARIANT_LOCAL (default runs/local_chain of the checkout).
# Every run writes its own directory and log under $R; $R/status says which finished and how. The GPU is far
# from busy with one run of 4096 worlds, so the runs of a phase go side by side.
set -u
. "$(dirname "$0")/common.sh"
R=${R:-/tmp/gpu}
VARIANT_LOCAL=${VARIANT_LOCAL:-$REPO/runs/local_chain}
W=${W:-4096}
DEV=${DEV:-cuda:0}
# SMOKE=1: every run 2 iterations on $W worlds, 32 evaluation goals (a check of the script itself, on any device)
if [ "${SMOKE:-0}" = 1 ]; then IT_L=2; IT_F=2; IT_G=2; IT_G8=2; EV="--set eval_episodes=32 --set eval_every=1"
else IT_L=${IT_L:-500}; IT_F=${IT_F:-1000}; IT_G=${IT_G:-300}; IT_G8=${IT_G8:-400}; EV=""; fi
# LOCAL=DIR: skip phases 0-1 and run layer 2 over that fold policy (a second call after a first one's phase 1)
LOCAL=${LOCAL:-}
KEEP_STATUS=1  # a second call (LOCAL=DIR) appends to the first one's status
campaign_dir VARIANT_LOCAL LOCAL
D="--device $DEV --num-envs $W"
run() { job "$@" & }  # run NAME LIMIT CMD...: job in the background

if [ -z "$LOCAL" ]; then
# 0. compile every module once before the runs that share the kernel cache start side by side
run warm 600 bash -c "$M train local --device $DEV --num-envs 64 --iterations 1 --set eval_episodes=64 --out $R/warm_local \
  && $M train global --local $R/warm_local --device $DEV --num-envs 64 --iterations 1 --set eval_episodes=64 --out $R/warm_global \
  && $M train flat --device $DEV --num-envs 64 --iterations 1 --set eval_episodes=64 --out $R/warm_flat"
wait

# 1. the fold policy (two candidates, chosen by their best validation success), flat PPO beside them
# Budget of flat PPO: the control steps of 300 global iterations (W x 16 x 5 per iteration) = 1000 of its
# iterations (W x 24); layer 1's steps on top for reuse are counted in the report.
run local_a 900 $M train local $D --iterations $IT_L --set eval_every=20 $EV --out "$R/local_a"
run local_b 900 $M train local $D --iterations $IT_L --set eval_every=20 $EV --set 'runner.actor.hidden_dims=[256,256,128]' \
  --set 'runner.critic.hidden_dims=[256,256,128]' --out "$R/local_b"
for n in 2 4 8; do
  run flat_n$n 1800 $M train flat $D --iterations $IT_F --set eval_every=50 $EV --set spec.n=$n --out "$R/flat_n$n"
done
until grep -q "local_a rc=" "$R/status" && grep -q "local_b rc=" "$R/status"; do sleep 5; done
LOCAL=$(python3 - "$R" <<'EOF'
import json, sys, os
best = None
for name in ("local_a", "local_b"):
    p = os.path.join(sys.argv[1], name, "metrics.json")
    if os.path.exists(p):
        val = max(h["success_rate"] for h in json.load(open(p))["history"])  # validation goals only
        if best is None or val > best[0]:
            best = (val, name)
print(os.path.join(sys.argv[1], best[1]) if best else "")
EOF
)
echo "== chosen local: $LOCAL" >> "$R/status"
fi

# 2. layer 2 over the frozen fold policy on n = 2..8 folds; the same on the inertia_armature snake (n = 2..4)
for n in 2 3 4 6 8; do
  it=$IT_G; [ $n -ge 6 ] && it=$IT_G8
  run global_n$n 1800 $M train global --local "$LOCAL" $D --iterations $it --set eval_every=25 $EV --set spec.n=$n \
    --out "$R/global_n$n"
done
if [ -d "$VARIANT_LOCAL" ]; then
  for n in 2 3 4; do
    run variant_global_n$n 1800 $M train global --local "$VARIANT_LOCAL" $D --iterations $IT_G --set eval_every=25 $EV \
      --set spec.n=$n --set spec.gain_profile=inertia_armature --set spec.armature=0.01 --out "$R/variant_global_n$n"
  done
fi
wait
all_done
