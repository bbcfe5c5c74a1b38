#!/usr/bin/env bash
# The GPU measurements of docs/benchmarks.md (issue #16), run on the device machine in the background:
#   setsid bash benchmarks/gpu/campaign.sh > /tmp/gpu/campaign.log 2>&1 &
# Expects the wheels installed in /tmp/site and the project installed there too (see ../shared/device/README.md).
# Each step writes its log and results under $R as it goes; $R/status says which steps finished and how.
# Steps run from /tmp so that the installed package (with kernels/ and train/ mapped in), not the checkout's
# modsnake_warp/ folder, is imported.
set -u
REPO=$(cd "$(dirname "$0")/../.." && pwd)
R=${R:-/tmp/gpu}
mkdir -p "$R"
export PYTHONPATH=/tmp/site PYTHONUNBUFFERED=1 MODSNAKE_QUIET=1
cd /tmp
step() {
  local name=$1 limit=$2; shift 2
  echo "== $name start $(date +%T)" >> "$R/status"
  timeout "$limit" "$@" > "$R/$name.log" 2>&1
  echo "== $name rc=$? end $(date +%T)" >> "$R/status"
}
M="python3 -m modsnake_warp.cli"
step tests 300 python3 -m pytest -q -p no:cacheprovider -k cuda "$REPO/tests"
step bench 720 $M bench --device cuda:0 --worlds 4096 16384 65536 --envs sim local reuse flat \
  --solvers chain mujoco --seconds 2 --out "$R/bench_gpu.json"
step local 420 $M train local --device cuda:0 --num-envs 4096 --iterations 60 --set eval_every=10 --out "$R/local4096"
step global 420 $M train global --local "$R/local4096" --device cuda:0 --num-envs 4096 --iterations 60 \
  --set eval_every=10 --out "$R/global4096"
step local_chain 420 $M train local --device cuda:0 --num-envs 4096 --iterations 60 --set eval_every=10 \
  --set spec.solver=chain --out "$R/local4096_chain"
step pipeline 900 $M pipeline --device cuda:0 --out "$R/pipeline"
echo "== all done $(date +%T)" >> "$R/status"
