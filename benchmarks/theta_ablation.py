"""θ ablation: evaluate global policies trained with different θ modes on the same validation goals.

    python benchmarks/theta_ablation.py DIR [DIR ...] [--episodes 1000] [--markdown] [--goals validation|held-out]

Each DIR is a `modsnake train global` output; the table shows its θ mode, anchor, training env steps, success
and mean final distance, all on the same goal stream: the validation goals by default (choosing the θ mode is
a design choice); `--goals held-out` only for the final number of the mode already chosen.
"""

from __future__ import annotations

import argparse
import json

from modsnake_warp.evaluate import add_goals_flag, goal_seed


def build_parser() -> argparse.ArgumentParser:
    """The script's flags (a function so tests can check its defaults)."""
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    p.add_argument("dirs", nargs="+")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--markdown", action="store_true")
    add_goals_flag(p)
    return p


def main():
    args = build_parser().parse_args()
    from modsnake_warp.evaluate import evaluate_policy_dir
    from modsnake_warp.runtime import setup_runtime

    device = setup_runtime("cpu")
    rows = []
    for d in args.dirs:
        cfg = json.load(open(f"{d}/config.json"))
        metrics = json.load(open(f"{d}/metrics.json"))
        res = evaluate_policy_dir(d, args.episodes, goal_seed(args.goals), device)
        rows.append({"dir": d, "theta": cfg["reuse"]["theta"], "anchor": cfg["reuse"]["anchor"],
                     "n": cfg["preset"]["spec"].get("n", 2), "env_steps": metrics["env_steps"],
                     "goals": args.goals, "success_rate": res["success_rate"],
                     "mean_final_distance_m": res["mean_final_distance_m"]})
    if args.markdown:
        print(f"| θ | anchor | n | global env steps | {args.goals} success | mean final distance |")
        print("|---|---|---:|---:|---:|---:|")
        for r in rows:
            print(f"| {r['theta']} | {r['anchor']} | {r['n']} | {r['env_steps'] / 1e6:.2f}M | "
                  f"{100 * r['success_rate']:.1f} % | {1e3 * r['mean_final_distance_m']:.1f} mm |")
    else:
        print(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
