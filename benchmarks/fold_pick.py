"""Which validated iterate of a layer-1 run serves every snake: θ = 0 of each saved iterate on n = 2..8 folds.

    python benchmarks/fold_pick.py --runs RUN [RUN ...] [--folds 2 3 4 6 8] [--episodes 1000] [--device cpu]
                                   [--goals validation] [--from-iteration I] [--jobs J] --out FILE.json

Each RUN is a layer-1 run trained with ``--set keep_validated=true`` (its ``checkpoints/it_NNNNN/`` policy
directories). Every iterate is judged at θ = 0 (the default global preset's anchors, taper and episode: layer 1's
``stack_validation`` probe) on every n of ``--folds``, on the same ``--episodes`` goals of the ``--goals`` stream.
The report then asks which *selection rule* picks the iterate that does best on every n: the fold alone (its
one-fold validation), the stack of one n, or the mean over all n. Choosing and judging on the same goals would
flatter each rule on its own n, so the goals are split in two halves (even / odd episodes): a rule picks on one
half and is judged on the other, both ways round (cross-fitting), averaged.

Resumable: FILE.json keeps every (run, iterate, n) judged so far and a rerun judges only the missing ones.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import sys
import time

from modsnake_warp.evaluate import add_goals_flag, goal_seed
from modsnake_warp.policy_io import load_policy_dir, read_object, write_json


def build_parser() -> argparse.ArgumentParser:
    """The script's flags (a function so tests can check its defaults)."""
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    p.add_argument("--runs", nargs="+", required=True, help="layer-1 run directories with checkpoints/it_NNNNN/")
    p.add_argument("--folds", type=int, nargs="+", default=[2, 3, 4, 6, 8])
    p.add_argument("--episodes", type=int, default=1000, help="goals per judgement (split in halves; default 1000)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--from-iteration", type=int, default=0, help="judge only the iterates from this one on")
    p.add_argument("--jobs", type=int, default=1,
                   help="processes judging the n's side by side (Warp's CPU kernels use one core each; default 1)")
    p.add_argument("--out", required=True, help="the JSON of every judgement and the report (resumable)")
    add_goals_flag(p)
    return p


def iterates(run: str) -> list[str]:
    """The validated iterates' policy directories of layer-1 run ``run``, in iteration order."""
    found = sorted(glob.glob(os.path.join(run, "checkpoints", "it_*")))
    if not found:
        raise SystemExit(f"fold_pick.py: --runs: {run} has no checkpoints/it_*/, allowed: a layer-1 run trained "
                         "with --set keep_validated=true")
    return found


#: The gated rules' one-fold tolerance: the local preset's stack_validation_alone_within.
GATE = 0.01


def halves(final: list, threshold: float) -> tuple[float, float]:
    """Success rates of the even and the odd episodes of ``final`` (final distances [m])."""
    hit = [d < threshold for d in final]
    return sum(hit[0::2]) / len(hit[0::2]), sum(hit[1::2]) / len(hit[1::2])


def rule_scores(points: list[dict], folds: list[int]) -> dict:
    """Per selection rule, the mean over both half-splits of the picked iterate's success on the *other* half, per n.

    ``points``: one run's judged iterates, each ``{"iteration", "alone": [even, odd], "stack": {n: [even, odd]}}``.
    A rule scores an iterate on one half: ``alone`` (the one-fold validation, whole: it is other goals than the
    stacks'), ``n=N`` (that stack), ``mean`` (the mean over every n); ties go to the earlier iterate. ``n=N gated``:
    the stack of N among the iterates as good alone as the best so far (within :data:`GATE`), online as layer 1
    keeps it (the local preset's ``stack_validation_alone_within``: train.run_dir.kept_entry over ``points``)."""
    from modsnake_warp.train.run_dir import kept_entry

    rules = {"alone": lambda p, h: p["alone"], **{f"n={n}": (lambda p, h, n=n: p["stack"][str(n)][h]) for n in folds},
             "mean": lambda p, h: sum(p["stack"][str(n)][h] for n in folds) / len(folds)}
    gated = {f"n={n} gated": (lambda p, h, n=n: p["stack"][str(n)][h]) for n in folds}

    def pick(name, score, half):
        if name not in gated:
            return max(points, key=lambda p: (score(p, half), -p["iteration"]))
        hist = [{"iteration": p["iteration"], "success_rate": p["alone"], "stack_success_rate": score(p, half),
                 "point": p} for p in points]
        kept = kept_entry(hist, GATE)
        assert kept is not None  # points is never empty
        return kept["point"]

    out = {}
    for name, score in {**rules, **gated}.items():
        per_n, picks = {str(n): 0.0 for n in folds}, []
        for pick_half in (0, 1):
            best = pick(name, score, pick_half)
            picks.append(best["iteration"])
            for n in folds:
                per_n[str(n)] += best["stack"][str(n)][1 - pick_half] / 2
        out[name] = {"picked_iterations": picks, "judged": per_n,
                     "judged_mean": sum(per_n.values()) / len(folds), "judged_min": min(per_n.values())}
    return out


def split_folds(folds: list[int], jobs: int) -> list[list[int]]:
    """``folds`` in at most ``jobs`` groups of about equal cost (a θ = 0 judgement costs ~n²: n folds, 2 s each)."""
    groups: list[list[int]] = [[] for _ in range(min(jobs, len(folds)))]
    for n in sorted(folds, reverse=True):
        min(groups, key=lambda g: sum(m * m for m in g)).append(n)
    return [sorted(g) for g in groups]


def merge_runs(into: dict, runs: dict) -> None:
    """Judgements ``runs`` (a campaign JSON's "runs") added to ``into`` (another one's), per run and iterate."""
    for run, recs in runs.items():
        for name, rec in recs.items():
            mine = into.setdefault(run, {}).setdefault(name, {})
            for key, value in rec.items():
                mine[key] = {**mine.get(key, {}), **value} if isinstance(value, dict) else value


def run_parts(args, argv: list) -> dict:
    """Judge the n's in ``--jobs`` child processes (each its own part JSON beside --out); their merged runs."""
    import subprocess

    procs, parts = [], []
    for i, group in enumerate(split_folds(args.folds, args.jobs)):
        part = f"{args.out}.part{i}"
        cmd = [sys.executable, __file__, "--runs", *args.runs, "--folds", *map(str, group), "--episodes",
               str(args.episodes), "--device", args.device, "--goals", args.goals, "--from-iteration",
               str(args.from_iteration), "--out", part]
        procs.append(subprocess.Popen(cmd))
        parts.append(part)
    if any(p.wait() for p in procs):
        raise SystemExit("fold_pick.py: a judging process failed (its output above)")
    runs: dict = {}
    for part in parts:
        merge_runs(runs, json.load(open(part))["runs"])
    return runs


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    import torch

    from modsnake_warp.runtime import setup_runtime
    from modsnake_warp.train.driver import stack_probe

    torch.set_num_threads(1)
    args.device = setup_runtime(args.device)
    data = {"episodes": args.episodes, "goals": args.goals, "folds": args.folds, "device": args.device, "runs": {}}
    if os.path.isfile(args.out):
        old = json.load(open(args.out))
        if (old.get("episodes"), old.get("goals")) != (args.episodes, args.goals):  # judgements are per n
            raise SystemExit(f"fold_pick.py: --out: {args.out} holds judgements of other goals (--episodes / --goals "
                             f"{old.get('episodes')} / {old.get('goals')}), allowed: its own")
        data["runs"] = old["runs"]
    if args.jobs > 1:
        merge_runs(data["runs"], run_parts(args, argv))
        write_json(args.out, data)
    dirs = {run: [d for d in iterates(run) if int(os.path.basename(d)[3:]) >= args.from_iteration]
            for run in args.runs}
    first = load_policy_dir(dirs[args.runs[0]][0], args.device, "--runs")
    loaded: dict = {}  # it_dir -> (policy, metrics.json), each read once for every n that judges it

    def load(it_dir: str):
        if it_dir not in loaded:
            pol = load_policy_dir(it_dir, args.device, "--runs")
            pol.check_fold_matches(first.spec)
            loaded[it_dir] = pol, read_object(os.path.join(it_dir, "metrics.json"), "metrics.json")
        return loaded[it_dir]

    for n in args.folds:  # one probe per n (building its worlds is the slow part), every iterate judged on it
        probe = None
        for run, its in dirs.items():
            for it_dir in its:
                rec = data["runs"].setdefault(run, {}).setdefault(os.path.basename(it_dir), {})
                if str(n) in rec.get("stack", {}):
                    continue
                pol, meta = load(it_dir)
                if probe is None:
                    probe = stack_probe(first.spec, first.reach, n, args.episodes, args.device, goal_seed(args.goals))
                t0 = time.time()
                res = probe.judge(pol.policy)
                rec["iteration"] = meta["iteration"]
                rec["env_steps"] = meta["env_steps"]
                rec["alone"] = meta["validation"]["success_rate"]
                rec.setdefault("stack", {})[str(n)] = list(halves(res["final_distance_m"], res["success_threshold_m"]))
                rec.setdefault("stack_success_rate", {})[str(n)] = res["success_rate"]
                print(f"{run} {os.path.basename(it_dir)} n={n}: {100 * res['success_rate']:.1f}% "
                      f"({time.time() - t0:.0f} s)", flush=True)
                write_json(args.out, data)
    data["report"] = {}
    for run, recs in data["runs"].items():
        points = sorted((p for p in recs.values() if p.get("iteration", -1) >= args.from_iteration
                         and all(str(n) in p.get("stack", {}) for n in args.folds)), key=lambda p: p["iteration"])
        data["report"][run] = rule_scores(points, args.folds)
    rules = list(next(iter(data["report"].values())))
    mean = {r: {str(n): sum(rep[r]["judged"][str(n)] for rep in data["report"].values()) / len(data["report"])
                for n in args.folds} for r in rules}
    data["report_mean_over_runs"] = mean
    write_json(args.out, data)
    print("rule      " + "  ".join(f"n={n:<4}" for n in args.folds) + "  mean    min   (picked on one half, judged "
          f"on the other; mean over {len(data['report'])} runs)")
    for r in rules:
        vals = [mean[r][str(n)] for n in args.folds]
        print(f"{r:<9} " + "  ".join(f"{100 * v:5.1f}%" for v in vals)
              + f"  {100 * sum(vals) / len(vals):5.1f}%  {100 * min(vals):5.1f}%")
    return 0


if __name__ == "__main__":
    sys.exit(main())
