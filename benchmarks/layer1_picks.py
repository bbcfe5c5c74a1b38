"""What layer 1 keeps had its runs stopped earlier: the kept iterate of each run at every length of ``--at``.

    python benchmarks/layer1_picks.py --variant TAG=SOURCE[,SOURCE...] [--variant ...] --at 150 300 [...]
        [--from-iteration 100] [--every N] [--out FILE.json]

A SOURCE is a layer-1 run's ``metrics.json`` (its validation history: what the run's own probe judged, the first
``stack_validation_episodes`` validation goals) or ``FOLD_PICK.json:RUN[:N[:HALF]]``, one run of
``benchmarks/fold_pick.py``'s report, whose iterates (from its first saved one) become a history of their one-fold
validation and their θ = 0 stack on N folds (default 8) on goal half HALF (default 0: the even episodes of its goals,
*not* the first 500 that layer 1's probe uses: its picks are fold_pick's, not the run's). A run's history is cut at
each length T (validations at iterations <= T; the PPO learning-rate schedule and everything else of an iterate do
not depend on the run's length, so the cut history is that of a run of T iterations, which also validates at T:
a T that is not a validation iteration of every SOURCE is refused), stack scores before ``--from-iteration`` are
dropped (the local preset's ``stack_validation_from``), and ``train.run_dir.kept_entry`` (the rule a run applies
online) names the iterate keep_best would hold. ``--every N`` keeps only the validations at multiples of N (a run
validated every N iterations: its ``eval_every``). Per variant and length: each run's kept iterate, its one-fold
validation and its stack, their means (the stacks' only where every run has one), and the mean of each run's best
one-fold validation so far. Validation goals only: the held-out result of an iterate that a shorter run would keep
is not on record, and picking lengths by it would spend the held-out set.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys


def read_history(source: str) -> list[dict]:
    """The validation history (dicts with iteration, success_rate and where judged stack_success_rate) of a
    SOURCE (see the module docstring)."""
    if ".json:" not in source:
        if not os.path.isfile(source):
            raise SystemExit(f"--variant: {source}: no such file (allowed: a metrics.json or FOLD_PICK.json:RUN)")
        with open(source) as f:
            return json.load(f)["history"]
    path, _, rest = source.partition(".json:")
    path += ".json"
    if not os.path.isfile(path):
        raise SystemExit(f"--variant: {path}: no such file")
    run, *opt = rest.split(":")
    folds = opt[0] if opt else "8"
    half = opt[1] if len(opt) > 1 else "0"
    if half not in ("0", "1"):
        raise SystemExit(f"--variant: {source}: HALF got {half!r}, allowed: 0 or 1")
    with open(path) as f:
        report = json.load(f)
    if run not in report.get("runs", {}):
        raise SystemExit(f"--variant: {source}: run {run!r} not in {path} (runs: {', '.join(report.get('runs', {}))})")
    judged = sorted({n for it in report["runs"][run].values() for n in it["stack"]}, key=int)
    if any(folds not in it["stack"] for it in report["runs"][run].values()):
        raise SystemExit(f"--variant: {source}: N got {folds!r}, allowed: {', '.join(judged)} (the folds judged)")
    out = []
    for it in sorted(report["runs"][run].values(), key=lambda e: e["iteration"]):
        out.append({"iteration": it["iteration"], "success_rate": it["alone"],
                    "stack_success_rate": it["stack"][folds][int(half)]})
    return out


def picks(history: list[dict], at: int, from_iteration: int, every: int | None = None) -> dict:
    """The kept entry of ``history`` cut at iteration ``at`` (only the validations at multiples of ``every`` where
    given), stack scores before ``from_iteration`` dropped, and the best one-fold validation of the cut history."""
    from modsnake_warp.train.run_dir import kept_entry

    cut = [{k: v for k, v in e.items() if not (k.startswith("stack") and e["iteration"] < from_iteration)}
           for e in history if e["iteration"] <= at and (every is None or e["iteration"] % every == 0)]
    if not cut or cut[-1]["iteration"] != at:
        raise SystemExit(f"--at {at}: not a validation iteration of this history (a run of {at} iterations validates "
                         f"at {at}; validations: {[e['iteration'] for e in history]}, --every {every})")
    kept = kept_entry(cut)
    assert kept is not None
    return {"iteration": kept["iteration"], "alone": kept["success_rate"],
            "stack": kept.get("stack_success_rate"), "best_alone": max(e["success_rate"] for e in cut)}


def _pct(x) -> str:
    return "  -  " if x is None else f"{100 * x:5.1f}"


def _row(runs: list[dict], key: str) -> str:
    return " ".join(f"{r[key]:5d}" if key == "iteration" else _pct(r[key]) for r in runs)


def main():
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    p.add_argument("--variant", action="append", required=True, metavar="TAG=SOURCE[,SOURCE...]")
    p.add_argument("--at", type=int, nargs="+", required=True, help="run lengths [iterations]")
    p.add_argument("--from-iteration", type=int, default=100, help="the local preset's stack_validation_from")
    p.add_argument("--every", type=int, default=None, help="keep the validations at multiples of N only")
    p.add_argument("--out", default=None)
    args = p.parse_args()
    report = {"command": shlex.join(["python", "benchmarks/layer1_picks.py", *sys.argv[1:]]),
              "from_iteration": args.from_iteration, "every": args.every, "variants": {}}
    for v in args.variant:
        tag, _, sources = v.partition("=")
        if not sources:
            raise SystemExit(f"--variant: got {v!r}, allowed: TAG=SOURCE[,SOURCE...]")
        histories = [read_history(s) for s in sources.split(",")]
        rows = {}
        for at in args.at:
            runs = [picks(h, at, args.from_iteration, args.every) for h in histories]

            def mean(key, runs=runs):
                vals = [r[key] for r in runs]
                return None if None in vals else round(sum(vals) / len(vals), 4)

            rows[str(at)] = {"runs": runs, "mean_alone": mean("alone"), "mean_stack": mean("stack"),
                             "mean_best_alone": mean("best_alone")}
            print(f"{tag:>8s} at {at:4d}: kept {_row(runs, 'iteration')} | alone {_row(runs, 'alone')} mean "
                  f"{_pct(rows[str(at)]['mean_alone'])} | stack {_row(runs, 'stack')} mean "
                  f"{_pct(rows[str(at)]['mean_stack'])} | best alone mean {_pct(rows[str(at)]['mean_best_alone'])}")
        report["variants"][tag] = {"sources": sources.split(","), "at": rows}
    if args.out:
        with open(args.out, "w") as f:
            json.dump(report, f, indent=1)


if __name__ == "__main__":
    main()
