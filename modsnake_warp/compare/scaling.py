"""The DOF scaling report: env steps to 80 / 90 % against the snake's DOF, from several comparison directories
(one per ``--folds N``)."""

from __future__ import annotations

import json
import os

from ..validate import ConfigError
from .config import LOW_TARGET, METHODS, TARGET, split_method
from .report import _per_seed


# ---------------------------------------------------------------------- several snake sizes
def scaling_report(dirs, out: str, say=print) -> dict:
    """Steps to 80 % and 90 % against the snake's DOF, one line per method, from several comparison directories
    (each a ``modsnake compare --folds N`` output with its summary.json): writes OUT/scaling.json, scaling.md and
    scaling.png; a method that never reached a target within a directory's budget is marked at that budget."""
    return write_scaling(scaling_rows(dirs), out, say)


def scaling_rows(dirs) -> list[dict]:
    """One row per (method, comparison directory) of :func:`scaling_report`, read from each directory's summary.json."""
    rows = []
    for d in dirs:
        path = os.path.join(d, "summary.json")
        try:
            with open(path) as f:
                s = json.load(f)
        except OSError:
            raise ConfigError(f"--scaling: {path} missing, allowed: a 'modsnake compare' directory (rebuild its "
                              f"summary with: modsnake compare --report-only --out {d})") from None
        if "steps_to_target" not in next(iter(s["methods"].values()), {}):
            raise ConfigError(f"--scaling: {path} is an older summary, allowed: one rebuilt with "
                              f"'modsnake compare --report-only --out {d}'")
        for m, r in s["methods"].items():
            rows.append({"dir": d, "method": m, "folds": s["folds"], "dof": s["dof"], "budget": s["budget"],
                         "step_resolution": s["step_resolution"], "seeds": len(s["seeds"]),
                         "to_target": r["steps_to_target"], "to_low_target": r["steps_to_low_target"],
                         "ratio_flat_over_this": s["ratio_flat_over_reuse"].get(m)})
    return rows


def write_scaling(rows: list[dict], out: str, say=print) -> dict:
    """OUT/scaling.json, scaling.md and scaling.png of ``rows`` (:func:`scaling_rows`' form), one row per method and
    DOF, sorted by method and DOF; returns what scaling.json holds."""
    from ..figures import plot_scaling
    from ..policy_io import write_json

    if len({(r["method"], r["dof"]) for r in rows}) != len(rows):
        raise ConfigError("--scaling: two directories hold the same method at the same DOF, allowed: one "
                          "directory per snake size")
    rows = sorted(rows, key=lambda r: (METHODS.index(split_method(r["method"])[0]), r["method"], r["dof"]))
    os.makedirs(out, exist_ok=True)
    result = {"target_success_rate": TARGET, "low_target_success_rate": LOW_TARGET, "rows": rows}
    write_json(os.path.join(out, "scaling.json"), result)
    table = format_scaling_table(rows)
    with open(os.path.join(out, "scaling.md"), "w") as f:
        f.write(table + "\n")
    plot_scaling(os.path.join(out, "scaling.png"), rows, (LOW_TARGET, TARGET))
    say(table)
    say(f"[compare] wrote {out}/scaling.json, scaling.md, scaling.png")
    return result


def format_scaling_table(rows: list[dict]) -> str:
    """The DOF table: per method and DOF, steps to 80 % and 90 % (IQM [95 % CI]), seeds, budget, resolution."""
    from ..stats import format_estimate

    lines = [f"| method | DOF | seeds | budget | env steps to {round(100 * LOW_TARGET)} % | env steps to "
             f"{round(100 * TARGET)} % | per seed to {round(100 * TARGET)} % | step resolution | steps_flat / steps |",
             "|---|---:|---:|---:|---:|---:|---|---:|---:|"]
    for r in rows:
        ratio = r["ratio_flat_over_this"]
        rtxt = ("-" if not ratio else f"∞ (at {round(100 * TARGET)} % at step 0)" if ratio["value"] is None
                else f"{'≥ ' if ratio['kind'] != 'measured' else ''}{ratio['value']:.2f}")
        lines.append(f"| {r['method']} | {r['dof']} | {r['seeds']} | {r['budget'] / 1e6:.2f}M | "
                     f"{format_estimate(r['to_low_target'], 1e6, 'M')} | {format_estimate(r['to_target'], 1e6, 'M')}"
                     f" | {_per_seed(r['to_target'])} | {r['step_resolution'] / 1e6:.3f}M | {rtxt} |")
    lines.append("\nIQM [95 % bootstrap interval] over seeds; ≥: seeds that never reached the target counted at the "
                 "budget (a lower bound). Step resolution: the largest gap between held-out evaluations.")
    return "\n".join(lines)
