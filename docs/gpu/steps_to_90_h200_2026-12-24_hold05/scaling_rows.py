"""Steps to 80 / 90 % against DOF at 12-48 DOF, layer 1 of 150 iterations inside a 6M budget (docs/lab/comparison.md
§37): the rows of `modsnake compare --scaling` over this campaign's reuse comparisons (12 / 24 / 36 DOF, one H200, the 0.5 s hold)
and the flat PPO comparisons of 2026-12-21 (30M at 4096 worlds), plus the 48-DOF reuse row of §36, whose five seeds
were run on two machines (n8_combined.json: seeds 0 / 4 whole on an H200, seeds 1-3 layer 1's curve on an H100, the
layer-2 end lost; every seed's crossing or miss is inside what was measured). The row is summarised with the same
estimator as compare's report (modsnake_warp.stats.seed_summary, censored at the budget).
    python docs/gpu/steps_to_90_h200_2026-12-24_hold05/scaling_rows.py   (from the repository root)"""
import json
import os

from modsnake_warp.compare.config import LOW_TARGET, TARGET
from modsnake_warp.compare.report import first_crossing, step_resolution
from modsnake_warp.compare.scaling import scaling_rows, write_scaling
from modsnake_warp.stats import seed_summary

HERE = os.path.dirname(os.path.abspath(__file__))
GPU = os.path.dirname(HERE)
dirs = [os.path.join(HERE, f"n{n}_reuse") for n in (2, 4, 6)]
dirs += [os.path.join(GPU, "steps_to_90_h200_2026-12-21", "n2_flat")]
dirs += [os.path.join(GPU, "steps_to_90_h100_2026-12-21", f"n{n}_flat") for n in (4, 6, 8)]

n8 = json.load(open(os.path.join(GPU, "steps_to_90_l1_150_2026-12-24", "n8_combined.json")))
points = {s: [{"env_steps": e, "success_rate": r} for e, r in v["points"]] for s, v in n8["per_seed"].items()}
row = {"dir": "steps_to_90_l1_150_2026-12-24/n8_combined.json", "method": "reuse:150", "folds": 8, "dof": 48,
       "budget": n8["budget"], "step_resolution": max(step_resolution(p) for p in points.values()), "seeds": len(points),
       "to_target": seed_summary({s: first_crossing(p, TARGET, n8["budget"]) for s, p in points.items()},
                                 censor_at=n8["budget"]),
       "to_low_target": seed_summary({s: first_crossing(p, LOW_TARGET, n8["budget"]) for s, p in points.items()},
                                     censor_at=n8["budget"]),
       "ratio_flat_over_this": None}
write_scaling(scaling_rows(dirs) + [row], HERE)
