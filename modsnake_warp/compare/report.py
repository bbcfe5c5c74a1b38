"""Curves and summaries of a comparison directory: budget-clipped curves, steps to 80 / 90 %, per-seed values
with IQM and bootstrap interval, the flat / reuse ratio, the CSV files, the table and the two figures."""

from __future__ import annotations

import csv
import glob
import json
import os

from ..validate import ConfigError
from .config import (
    CURVE_COLUMNS,
    LOW_TARGET,
    METHODS,
    REWARD_COLUMNS,
    RUN_FIELDS,
    TARGET,
    CompareConfig,
    _fields_of,
    _recorded,
    run_dir,
    snake_of,
    split_method,
)


# ---------------------------------------------------------------------- report
def within_budget(points: list[dict], budget: int) -> list[dict]:
    """The points at or below ``budget`` env steps: nothing past the budget is ever counted."""
    return [p for p in points if p["env_steps"] <= budget]


def first_crossing(points: list[dict], rate: float = TARGET, budget: int | None = None):
    """Env steps of the first point at or above ``rate`` (within ``budget`` if given), or None."""
    for p in points if budget is None else within_budget(points, budget):
        if p["success_rate"] >= rate:
            return p["env_steps"]
    return None


def step_resolution(points: list[dict]) -> int:
    """The largest gap between consecutive evaluations of a curve [env steps]: a first crossing at step s lies
    somewhere in (s - gap, s]."""
    steps = sorted(p["env_steps"] for p in points)
    return max((b - a for a, b in zip(steps, steps[1:])), default=0)


def _order(methods) -> list[str]:
    return sorted(methods, key=lambda m: (METHODS.index(split_method(m)[0]), m))


def discover(out: str, methods=None, seeds=None) -> CompareConfig:
    """The comparison a directory holds, read from its runs' curve.json files (``--report-only``); ``methods``
    and ``seeds``, if given, pick a subset. Runs made with different budgets, intervals or snakes are refused."""
    found = {}
    for path in sorted(glob.glob(os.path.join(out, "*", "seed*", "curve.json"))):
        try:
            with open(path) as f:
                r = json.load(f)
            found[(r["method"], int(r["seed"]))] = r
        except (OSError, ValueError, KeyError, TypeError):
            raise ConfigError(f"--report-only: {path} is not a comparison run's curve.json, allowed: files written "
                              "by 'modsnake compare'") from None
    if not found:
        raise ConfigError(f"--out: {out} holds no runs (no METHOD/seedS/curve.json), allowed: a directory written "
                          "by 'modsnake compare'")
    if methods:
        found = {k: r for k, r in found.items() if k[0] in methods}
    if seeds:
        found = {k: r for k, r in found.items() if k[1] in seeds}
    if not found:
        raise ConfigError(f"--methods/--seeds: none of {out}'s runs match, allowed: a method and seed it holds")
    # The comparison's fields from a run that uses them (ik ignores the budget, A3C the worlds).
    first = next((r for (m, _), r in found.items() if "budget" in _fields_of(m)), next(iter(found.values())))
    for field in RUN_FIELDS:
        values = sorted({json.dumps(_recorded(r, field)) for (m, _), r in found.items()
                         if field in _fields_of(m)})
        if len(values) > 1:
            raise ConfigError(f"--report-only: the runs in {out} differ in {field} ({', '.join(values)}), allowed: "
                              "one comparison per directory (or pick runs with --methods / --seeds)")
    ms = _order({m for m, _ in found})
    ss = sorted({s for _, s in found})
    missing = [f"{m} seed {s}" for m in ms for s in ss if (m, s) not in found]
    if missing:
        raise ConfigError(f"--report-only: {out} lacks {', '.join(missing)}, allowed: finish those runs or pick the "
                          "complete ones with --methods / --seeds")
    local_dir = next((r.get("local_dir") for r in found.values() if r.get("local_dir")), None)
    return CompareConfig(budget=first["budget"], eval_every=first["eval_every"], eval_episodes=first["eval_episodes"],
                         seeds=tuple(ss), methods=tuple(ms), quick=bool(first.get("quick")),
                         folds=_recorded(first, "folds"), local_dir=local_dir if "reuse_pretrained" in ms else None,
                         num_envs=next((_recorded(r, "num_envs") for (m, _), r in found.items()
                                        if "num_envs" in _fields_of(m)), None))


def _load_runs(out: str, cfg: CompareConfig) -> dict:
    runs = {}
    for m in cfg.methods:
        for s in cfg.seeds:
            path = os.path.join(run_dir(out, m, s), "curve.json")
            if not os.path.isfile(path):
                raise ConfigError(f"compare: {path} missing, allowed: run the comparison first")
            with open(path) as f:
                r = json.load(f)
            r["points"] = within_budget(r["points"], cfg.budget)
            r["rewards"] = within_budget(r["rewards"], cfg.budget)
            runs[(m, s)] = r
    return runs


def summarize(runs: dict, cfg: CompareConfig) -> dict:
    """summary.json's content from the runs' (budget-clipped) curves: per method and seed, steps to the two
    targets, best and final success; over seeds, their IQM and 95 % bootstrap interval (:mod:`.stats`)."""
    from ..stats import seed_summary

    spec = snake_of(cfg)
    resolution = max(step_resolution(r["points"]) for r in runs.values())
    summary = {"budget": cfg.budget, "eval_every": cfg.eval_every, "eval_episodes": cfg.eval_episodes,
               "seeds": list(cfg.seeds), "folds": cfg.folds, "k": spec.k, "dof": spec.dof,
               "target_success_rate": TARGET, "low_target_success_rate": LOW_TARGET,
               "step_resolution": resolution,
               "steps_to_note": ("env steps of the first held-out evaluation at or above the target, within the "
                                 "budget; the crossing lies up to step_resolution steps before it. Over seeds: "
                                 "interquartile mean and 95 % percentile-bootstrap interval; a seed that never "
                                 "reached the target is counted at the budget, making them lower bounds."),
               "methods": {}}
    for m in cfg.methods:
        pts = {s: runs[(m, s)]["points"] for s in cfg.seeds}
        to90 = {s: first_crossing(pts[s], TARGET) for s in cfg.seeds}
        to80 = {s: first_crossing(pts[s], LOW_TARGET) for s in cfg.seeds}
        summary["methods"][m] = {
            "steps_to_target": seed_summary(to90, censor_at=cfg.budget),
            "steps_to_low_target": seed_summary(to80, censor_at=cfg.budget),
            "seeds_reaching_target": sum(v is not None for v in to90.values()),
            "seeds_reaching_low_target": sum(v is not None for v in to80.values()),
            "final_success_rate": seed_summary({s: runs[(m, s)]["final_success_rate"] for s in cfg.seeds}),
            "best_success_rate": seed_summary({s: max(p["success_rate"] for p in pts[s]) for s in cfg.seeds}),
            "env_steps_per_seed": {s: runs[(m, s)]["env_steps"] for s in cfg.seeds},
            "step_resolution": max(step_resolution(pts[s]) for s in cfg.seeds),
        }
    summary["ratio_flat_over_reuse"] = {m: _ratio(summary, cfg.budget, m) for m in cfg.methods
                                        if m.startswith("reuse")}
    return summary


def report(out: str, cfg: CompareConfig, say=print) -> dict:
    """Write curves.csv, rewards.csv, summary.json and the two figures from the runs' curve.json files."""
    from ..figures import plot_rewards, plot_success
    from ..policy_io import write_json

    runs = _load_runs(out, cfg)
    _write_csv(os.path.join(out, "curves.csv"), CURVE_COLUMNS,
               [{"method": m, "seed": s, **p} for (m, s), r in runs.items() for p in r["points"]])
    _write_csv(os.path.join(out, "rewards.csv"), REWARD_COLUMNS,
               [{"method": m, "seed": s, **p} for (m, s), r in runs.items() for p in r["rewards"]])
    summary = summarize(runs, cfg)
    write_json(os.path.join(out, "summary.json"), summary)
    # Every run's own record (final success, steps, layer-1 choice, wall time) beside the summary, so that
    # checking in a comparison's report directory checks in the metrics of every run it reports.
    write_json(os.path.join(out, "runs.json"), {m: {s: {k: v for k, v in runs[(m, s)].items()
                                                       if k not in ("points", "rewards")} for s in cfg.seeds}
                                                for m in cfg.methods})
    plot_success(os.path.join(out, "success.png"), runs, cfg, TARGET, summary["step_resolution"])
    plot_rewards(os.path.join(out, "reward.png"), runs, cfg)
    say(format_table(summary))
    say(f"[compare] wrote {out}/curves.csv, rewards.csv, summary.json, runs.json, success.png, reward.png")
    return summary


def _ratio(summary: dict, budget: int, reuse_key: str = "reuse") -> dict | None:
    """steps_flat / steps_reuse to the target (IQMs over seeds); a lower bound when flat PPO did not reach it on
    every seed (those seeds count at the budget); None when the reuse method did not; value None (unbounded) when
    the reuse method was at the target at step 0."""
    ms = summary["methods"]
    if reuse_key not in ms or "flat" not in ms:
        return None
    reuse, flat = ms[reuse_key]["steps_to_target"], ms["flat"]["steps_to_target"]
    if reuse["iqm"] is None or reuse["censored"] or flat["iqm"] is None:
        return None
    if reuse["iqm"] == 0:  # at the target from its first evaluation (a trained local policy at theta = 0)
        return {"value": None, "kind": f"unbounded (the IQM of {reuse_key}'s steps to the target is 0: at the "
                                       "target from its first evaluation)"}
    if flat["censored"]:
        return {"value": flat["iqm"] / reuse["iqm"],
                "kind": f"lower bound (flat PPO did not reach the target on {flat['censored']} of {flat['n']} seeds "
                        f"within {budget} steps)"}
    return {"value": flat["iqm"] / reuse["iqm"], "kind": "measured"}


def _unit(steps: float) -> tuple[float, str]:
    """(scale, unit) to print step counts of this size: millions, or thousands for smoke-test budgets."""
    return (1e6, "M") if steps >= 1e6 else (1e3, "k")


def _per_seed(s: dict, scale: float = 1e6, unit: str = "M") -> str:
    return " / ".join("never" if v is None else f"{v / scale:.2f}{unit}" for v in s["per_seed"].values())


def format_table(summary: dict) -> str:
    """The steps-to-target table as Markdown, with the step resolution and the statistics it uses."""
    from ..stats import format_estimate

    pct = round(100 * summary["target_success_rate"])
    low = round(100 * summary["low_target_success_rate"])
    n = len(summary["seeds"])
    sc, u = _unit(summary["budget"])
    lines = [f"| method | seeds at {low} % | env steps to {low} % | seeds at {pct} % | env steps to {pct} % | "
             f"per seed to {pct} % | final held-out success | best held-out success |",
             "|---|---:|---:|---:|---:|---|---:|---:|"]
    for m, r in summary["methods"].items():
        lines.append(f"| {m} | {r['seeds_reaching_low_target']}/{n} | "
                     f"{format_estimate(r['steps_to_low_target'], sc, u)} | {r['seeds_reaching_target']}/{n} | "
                     f"{format_estimate(r['steps_to_target'], sc, u)} | {_per_seed(r['steps_to_target'], sc, u)} | "
                     f"{format_estimate(r['final_success_rate'], 0.01, ' %', 1)} | "
                     f"{format_estimate(r['best_success_rate'], 0.01, ' %', 1)} |")
    lines.append(f"\n{summary.get('folds', 2)} folds ({summary.get('dof', '?')} DOF), budget "
                 f"{summary['budget'] / sc:.2f}{u} env steps per method and seed, {n} seed{'s' * (n != 1)}. Env steps "
                 f"to X %: the first held-out evaluation at or above X % within the budget; evaluations every "
                 f"{summary['eval_every'] / sc:.2f}{u} steps, so each is known to within "
                 f"{summary['step_resolution'] / sc:.3f}{u} steps (the curves' step resolution). Cells: interquartile "
                 "mean [95 % bootstrap interval] over seeds (with fewer than 4 seeds the IQM is the mean); "
                 "≥: a lower bound, seeds that never reached X counted at the budget.")
    for m, ratio in summary.get("ratio_flat_over_reuse", {}).items():
        if ratio and ratio["value"] is None:
            lines.append(f"\nsteps_flat / steps_{m} to {pct} %: {ratio['kind']}")
        elif ratio:
            lines.append(f"\nsteps_flat / steps_{m} to {pct} % (IQMs) = {ratio['value']:.2f} ({ratio['kind']})")
        else:
            lines.append(f"\nsteps_flat / steps_{m}: not defined ({m} did not reach {pct} % on every seed, or no "
                         "flat run)")
    return "\n".join(lines)


def _write_csv(path: str, columns, rows) -> None:
    tmp = f"{path}.tmp"
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    os.replace(tmp, path)
