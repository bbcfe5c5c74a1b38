"""Held-out success against env steps of compare runs from several directories (each with its own budget).

``modsnake compare`` draws one directory's runs, which must share a budget; this draws any finished runs' curve.json
together (method and seed read from each), e.g. a reuse run of 8M steps beside a flat PPO run of 16M:

    python benchmarks/plot_curves.py --out docs/compare_cpu_n4/success.png \\
        runs/cmp_cpu/n4_reuse/reuse/seed0/curve.json runs/cmp_cpu/n4_flat/flat/seed0/curve.json
"""

import argparse
import json
import sys
import types

from modsnake_warp.figures import plot_success


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("curves", nargs="+", help="curve.json files of finished compare runs")
    ap.add_argument("--out", required=True, help="the PNG to write")
    ap.add_argument("--target", type=float, default=0.9, help="success rate drawn as the target line")
    a = ap.parse_args(argv)
    runs = {}
    for path in a.curves:
        try:
            with open(path) as f:
                c = json.load(f)
            runs[(c["method"], c["seed"])] = c
        except (OSError, ValueError, KeyError) as e:
            print(f"curves: {path} is not a finished compare run's curve.json ({e})", file=sys.stderr)
            return 2
    one = next(iter(runs.values()))
    for field in ("folds", "eval_episodes"):
        if any(c[field] != one[field] for c in runs.values()):
            print(f"curves: the runs differ in {field}, allowed: runs of one task and goal count", file=sys.stderr)
            return 2
    methods = list(dict.fromkeys(m for m, _ in runs))
    seeds = sorted({s for _, s in runs})
    if any((m, s) not in runs for m in methods for s in seeds):
        print("curves: every method needs a run of every seed given", file=sys.stderr)
        return 2
    cfg = types.SimpleNamespace(methods=methods, seeds=seeds, budget=max(c["budget"] for c in runs.values()),
                                eval_episodes=one["eval_episodes"], eval_every=max(c["eval_every"] for c in runs.values()),
                                folds=one["folds"])
    plot_success(a.out, runs, cfg, a.target)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
