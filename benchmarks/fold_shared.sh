#!/usr/bin/env bash
# Issue #29's lever 4 on this machine's CPU, one run at a time: the fold-shared global policy
# (runner.actor/critic.class_name FoldSharedMLPModel) over $LOCAL (default runs/pipe_local, `modsnake pipeline`'s
# fold policy), the default preset otherwise (1024 worlds, ik_local anchor, theta = sub-goal):
#   s4      trained on 4 folds ($IT iterations), then run zero-shot on 6 and 8 folds (validation and held-out goals);
#   s8ft    fine-tuned on 8 folds from s4 (preset.init_from) for $IT8 iterations;
#   s8      trained on 8 folds from scratch for $IT8 iterations (sharing without the transfer).
# On 2 CPU cores the shared network's update costs n times the MLP's (it runs on every fold's row): 4 folds ran
# 2.4k env steps/s against the MLP's 6.8k, so 8 folds get IT8 = 50 iterations by default (compare with the MLP's
# validation at 50).
# Compare with docs/lab/layer2.md §17's MLP runs (the same fold and preset: 4 folds 95.2 %, 8 folds 54.2 % at 150
# iterations, mean of 3 seeds). Resumable: a finished run (its metrics.json) or evaluation (its JSON) is skipped.
#   bash benchmarks/fold_shared.sh            (R: output directory, default runs/fold_shared; SEED: default 0)
set -u
REPO=$(cd "$(dirname "$0")/.." && pwd)
R=${R:-$REPO/runs/fold_shared}; LOCAL=${LOCAL:-$REPO/runs/pipe_local}; IT=${IT:-150}; IT8=${IT8:-50}; SEED=${SEED:-0}
PY=${PY:-python3}; EPISODES=${EPISODES:-1000}
# A smoke run of the script: IT=1 EPISODES=16 EXTRA="--num-envs 16 --set eval_episodes=16"
EXTRA=${EXTRA:-}
mkdir -p "$R"
R=$(cd "$R" && pwd); LOCAL=$(cd "$LOCAL" && pwd)
export PYTHONUNBUFFERED=1 MODSNAKE_QUIET=1
cd /tmp  # an installed package, not the checkout's folder, is imported
M="$PY -m modsnake_warp.cli"
SHARED="--set runner.actor.class_name=FoldSharedMLPModel --set runner.critic.class_name=FoldSharedMLPModel
  --set reuse.theta_last_from=0"  # theta on every fold, on any n
train() {  # train NAME N ITERATIONS EXTRA...: layer 2 on N folds into $R/NAME unless it finished
  local name=$1 n=$2 it=$3; shift 3
  [ -f "$R/$name/metrics.json" ] && return
  # shellcheck disable=SC2086
  $M train global --local "$LOCAL" --iterations "$it" --seed "$SEED" --set spec.n="$n" $SHARED $EXTRA "$@" \
    --out "$R/$name" > "$R/$name.log" 2>&1
}
evaluate() {  # evaluate NAME N GOALS SEED: the policy of $R/NAME on N folds into $R/NAME_nN_GOALS.json
  local out="$R/$1_n$2_$3.json"
  [ -f "$out" ] && return
  $M eval --policy "$R/$1" --set spec.n="$2" --seed "$4" --episodes "$EPISODES" --json > "$out.tmp" && mv "$out.tmp" "$out"
}
S=""; [ "$SEED" = 0 ] || S="_s$SEED"  # run names carry the seed unless it is 0
train "s4$S" 4 "$IT"
for n in 6 8; do
  evaluate "s4$S" $n validation 2000003
  evaluate "s4$S" $n heldout 1000003
done
train "s8ft$S" 8 "$IT8" --set init_from="$R/s4$S"
train "s8$S" 8 "$IT8"
echo "done $(date +%T)"
