"""How a trained policy misses: success per band of goal distance and how far the misses end from the goal.

    python benchmarks/miss_distances.py --policy DIR [--policy DIR2 ...] [--episodes 1000]
                                        [--goals validation|held-out] [--out FILE.json]

For each policy directory (a local or global `modsnake train` output) one episode per goal on the chosen goal
stream (validation by default: this is a design tool), then: the success rate, success per band of goal distance
from the mount, the quartiles (and 10 / 90 %) of the final distance of the missed episodes, and the share of
misses within twice the success threshold (near misses rather than failures to reach).
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from modsnake_warp.evaluate import add_goals_flag, goal_seed


def miss_summary(final_distance_m, threshold_m: float) -> dict:
    """Success rate and the spread of the missed episodes' final distances [m] (``final_distance_m`` per episode;
    inf: a diverged episode, a miss counted apart from the quantiles)."""
    d = np.asarray(final_distance_m, dtype=float)
    miss = d[~(d < threshold_m)]  # inf (a diverged episode) is a miss
    finite = miss[np.isfinite(miss)]
    out = {"episodes": int(d.size), "success_rate": float((d < threshold_m).mean()), "misses": int(miss.size),
           "diverged": int(miss.size - finite.size)}
    if finite.size:  # quantiles of the misses that ended somewhere; near misses out of every miss
        q = np.quantile(finite, [0.1, 0.25, 0.5, 0.75, 0.9])
        out["miss_distance_quantiles_m"] = {k: float(v) for k, v in zip(("10", "25", "50", "75", "90"), q)}
        out["misses_within_twice_threshold"] = float((miss < 2 * threshold_m).mean())
    return out


def build_parser() -> argparse.ArgumentParser:
    """The script's flags (a function so tests can check its defaults)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policy", action="append", required=True, help="a policy directory (repeatable)")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--device", default="cpu")
    p.add_argument("--out", default=None, help="write the results as JSON here")
    add_goals_flag(p)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from modsnake_warp.evaluate import evaluate_policy_dir
    from modsnake_warp.runtime import setup_runtime

    args.device = setup_runtime(args.device)  # quiet Warp: stdout is the JSON

    seed = goal_seed(args.goals)
    res = {"goals": args.goals, "goal_seed": seed, "policies": {}}
    for path in args.policy:
        r = evaluate_policy_dir(path, args.episodes, seed, args.device)
        threshold = r["success_threshold_m"]  # the task the policy was trained on
        res["policies"][path] = {**miss_summary(r["final_distance_m"], threshold), "success_threshold_m": threshold,
                                 "success_by_goal_distance": r["success_by_goal_distance"]}
    text = json.dumps(res, indent=1)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
