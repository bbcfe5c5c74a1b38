#!/usr/bin/env bash
# The GPU measurements of docs/benchmarks.md (issue #16), run on the device machine in the background:
#   setsid bash benchmarks/gpu/campaign.sh > /tmp/gpu/campaign.log 2>&1 &
# Expects the wheels installed in /tmp/site and the project installed there too (see ../shared/device/README.md).
# Each step writes its log and results under $R as it goes; $R/status says which steps finished and how.
# Steps run from /tmp so that the installed package (with kernels/ and train/ mapped in), not the checkout's
# modsnake_warp/ folder, is imported.
set -u
. "$(dirname "$0")/common.sh"
R=${R:-/tmp/gpu}
KEEP_STATUS=1
campaign_dir
job tests 300 python3 -m pytest -q -p no:cacheprovider -k cuda "$REPO/tests"
job bench 720 $M bench --device cuda:0 --worlds 4096 16384 65536 --envs sim local reuse flat \
  --solvers chain mujoco --seconds 2 --out "$R/bench_gpu.json"
job local 420 $M train local --device cuda:0 --num-envs 4096 --iterations 60 --set eval_every=10 --out "$R/local4096"
job global 420 $M train global --local "$R/local4096" --device cuda:0 --num-envs 4096 --iterations 60 \
  --set eval_every=10 --out "$R/global4096"
job local_chain 420 $M train local --device cuda:0 --num-envs 4096 --iterations 60 --set eval_every=10 \
  --set spec.solver=chain --out "$R/local4096_chain"
job pipeline 900 $M pipeline --device cuda:0 --out "$R/pipeline"
all_done
