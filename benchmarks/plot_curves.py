"""Held-out success against env steps of compare runs from several directories (each with its own budget).

``modsnake compare`` draws one directory's runs, which must share a budget; this draws any finished runs' curve.json
together (method and seed read from each; methods may have different seeds, each drawn over its own), e.g. a
reuse run of 8M steps beside a flat PPO run of 16M:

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
            key = (c["method"], c["seed"])
        except (OSError, ValueError, KeyError) as e:
            print(f"curves: {path} is not a finished compare run's curve.json ({e})", file=sys.stderr)
            return 2
        if key in runs:  # two directories' runs of one method and seed: one would silently hide the other
            print(f"curves: {path}: {key[0]} seed {key[1]} is given twice, allowed: one run per method and seed",
                  file=sys.stderr)
            return 2
        runs[key] = c
    one = next(iter(runs.values()))
    for field in ("folds", "eval_episodes"):
        if any(c[field] != one[field] for c in runs.values()):
            print(f"curves: the runs differ in {field}, allowed: runs of one task and goal count", file=sys.stderr)
            return 2
    methods = list(dict.fromkeys(m for m, _ in runs))
    seeds = sorted({s for _, s in runs})
    seeds_of = {m: sorted(s for k, s in runs if k == m) for m in methods}  # each method's own seeds, in its label
    cfg = types.SimpleNamespace(methods=methods, seeds=seeds, seeds_of=seeds_of, budget=max(c["budget"] for c in runs.values()),
                                eval_episodes=one["eval_episodes"], eval_every=max(c["eval_every"] for c in runs.values()),
                                folds=one["folds"])
    plot_success(a.out, runs, cfg, a.target)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
