#!/usr/bin/env bash
# Issue #29 on the device machine (one GPU): the detour layer 2 of docs §27 (θ on every fold, held 1 s, acting in the
# first 3/4 of each episode) over $PIPE, the CPU pipeline's seed-0 fold policy, on n = $FOLDS folds, layer-2 seeds
# $SEEDS, $IT iterations of $W worlds (1024: the CPU runs' size, so that the figures compare), validation every 10,
# held-out at the kept iterate. Beside it, for n in $LFOLDS, seeds $VSEEDS (default 0) with the variant flags $VSET
# (default a third of the learning rate: do long stacks keep their early gain?), tagged $VTAG. θ on the last fold
# only over three seeds (docs §29): VSET="--set reuse.theta_folds=1" VTAG=last LFOLDS="2 3 4 6 8" VSEEDS="0 1 2".
# Run in the background:  setsid nohup bash benchmarks/gpu/detour.sh > /tmp/dt.log 2>&1 &
# and poll with `bash benchmarks/gpu/poll.sh /tmp/dt`. Expects the wheels installed in /tmp/site (compare.sh), and
# $PIPE carried to the machine (runs/ is git-ignored: name it in the call's carry).
# A smoke run on any device: DEV=cpu W=16 FOLDS=2 SEEDS=0 LFOLDS=2 IT=1 EPISODES=16
set -u
. "$(dirname "$0")/common.sh"
R=${R:-/tmp/dt}
DEV=${DEV:-cuda:0}
W=${W:-1024}; IT=${IT:-60}; EPISODES=${EPISODES:-1000}
FOLDS=${FOLDS-2 3 4 6 8}; SEEDS=${SEEDS:-0 1 2}; LFOLDS=${LFOLDS-4 6 8}  # FOLDS= (empty): the variant alone
VSET=${VSET:---set runner.algorithm.learning_rate=0.0001}; VTAG=${VTAG:-lr1e-4}; VSEEDS=${VSEEDS:-0}
PIPE=${PIPE:-$REPO/runs/sv/s0_stack}
[ -f "$PIPE/policy.pt" ] || { echo "detour.sh: PIPE: no policy.pt in $PIPE" >&2; exit 2; }
campaign_dir PIPE
DETOUR="--set reuse.theta_folds=0 --set reuse.theta_last_from=0 --set reuse.theta_until=0.75 --set reuse.decimation=50
  --set runner.num_steps_per_env=4 --set runner.actor.distribution_cfg.init_std=0.3"
g() {  # g NAME N SEED FLAGS...: one detour layer 2
  local name=$1 n=$2 seed=$3; shift 3
  # shellcheck disable=SC2086
  job "$name" $M train global --local "$PIPE" --device "$DEV" --num-envs "$W" --iterations "$IT" --seed "$seed" \
    --set spec.n="$n" --set eval_every=10 --set eval_episodes="$EPISODES" $DETOUR "$@" --out "$R/$name"
}
# every CUDA module the runs share, compiled once before they start side by side
g warm 2 0 --iterations 1 --set eval_episodes=16 --num-envs 16
for n in $FOLDS; do
  for s in $SEEDS; do g "n${n}_s$s" "$n" "$s" & done
done
for n in $LFOLDS; do
  for s in $VSEEDS; do  # shellcheck disable=SC2086
    g "n${n}_s${s}_$VTAG" "$n" "$s" $VSET &
  done
done
wait
all_done
