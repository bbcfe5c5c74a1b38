"""Env steps to 80 / 90 % against DOF from the device runs of issue 14 (docs/gpu/scaling_h200.json).

    python benchmarks/scaling_figure.py [--runs docs/gpu/scaling_h200.json] [--out docs/gpu/scaling_h200]

The same figure and table as ``modsnake compare --scaling`` (one seed per point, so the "interval" is the point
itself), from single training runs instead of compare directories: steps to X % are read off each run's
validation curve (the first evaluation at or above X %), a run that never got there is drawn at its budget
(hollow triangle). Methods: flat PPO; reuse given the fold policy (layer 2's steps only); reuse from scratch
(layer 1's steps to the fold policy it chose, plus layer 2's).
"""

from __future__ import annotations

import argparse
import json

from modsnake_warp.compare import format_scaling_table
from modsnake_warp.figures import _style  # the methods' colours and labels of compare's figures
from modsnake_warp.stats import seed_summary

TARGETS = (0.8, 0.9)
#: (method, DOF) -> run name in the JSON: the new default (theta every control step) for reuse, the longest run
#: of each n.
REUSE = {12: "dec1/n2", 18: "dec1b/n3", 24: "dec1b/n4", 36: "dec1/n6"}
FLAT = {12: "flat_n2", 24: "flat_n4", 48: "flat_n8"}


def steps_to(history: list[dict], rate: float, offset: int = 0) -> int | None:
    """Env steps of the first evaluation at or above ``rate`` (plus ``offset``), None if none was."""
    for h in history:
        if h["success_rate"] >= rate:
            return h["env_steps"] + offset
    return None


def resolution(history: list[dict]) -> int:
    """The largest gap between evaluations [env steps]."""
    steps = [0] + [h["env_steps"] for h in history]
    return max(b - a for a, b in zip(steps, steps[1:]))


def rows_of(runs: dict) -> list[dict]:
    """Rows in the layout of compare's scaling report."""
    local = runs["local_b"]["metrics"]
    # Layer 1's cost: the steps up to the fold policy it exported (chosen on validation).
    local_steps = next(h["env_steps"] for h in local["history"] if h["iteration"] == local["selected_iteration"])
    rows = []
    for method, table, offset in (("flat", FLAT, 0), ("reuse_pretrained", REUSE, 0), ("reuse", REUSE, local_steps)):
        for dof, name in table.items():
            m = runs[name]["metrics"]
            budget = m["env_steps"] + offset
            to = {rate: steps_to(m["history"], rate, offset) for rate in TARGETS}
            rows.append({"method": method, "folds": dof // 6, "dof": dof, "budget": budget, "run": name,
                         "step_resolution": resolution(m["history"]), "seeds": 1,
                         "to_low_target": seed_summary({0: to[TARGETS[0]]}, censor_at=budget),
                         "to_target": seed_summary({0: to[TARGETS[1]]}, censor_at=budget)})
    flat_to = {r["dof"]: r["to_target"] for r in rows if r["method"] == "flat"}
    for r in rows:
        f = flat_to.get(r["dof"])
        mine = r["to_target"]
        if r["method"] == "flat" or f is None or (f["censored"] and mine["censored"]) or mine["censored"]:
            r["ratio_flat_over_this"] = None  # no flat run at this DOF, or this method never got there
        else:
            r["ratio_flat_over_this"] = {"value": f["iqm"] / mine["iqm"],
                                         "kind": "lower bound" if f["censored"] else "measured"}
    return rows


def plot(path: str, rows: list[dict]) -> None:
    """One panel per target: measured points joined per method; a run that never got there is a hollow triangle at
    its own budget, not joined (the runs' budgets differ, so lower bounds are not comparable with each other)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10.5, 4.2), dpi=120, sharey=True)
    for ax, rate, key in zip(axes, TARGETS, ("to_low_target", "to_target")):
        for m in dict.fromkeys(r["method"] for r in rows):
            color, label, ls = _style(m)
            mine = sorted((r for r in rows if r["method"] == m), key=lambda r: r["dof"])
            hit = [r for r in mine if not r[key]["censored"]]
            miss = [r for r in mine if r[key]["censored"]]
            ax.plot([r["dof"] for r in hit], [r[key]["iqm"] for r in hit], "o", ls=ls, color=color, label=label)
            ax.plot([r["dof"] for r in miss], [r["budget"] for r in miss], "^", mfc="none", color=color, ms=9)
        ax.set_yscale("log")
        ax.set_xticks(sorted({r["dof"] for r in rows}))
        ax.set_title(f"to {100 * rate:.0f} % validation success", fontsize=9)
        ax.set_xlabel("degrees of freedom (n folds x 6 joints)")
        ax.grid(alpha=0.3)
    axes[0].plot([], [], "^", mfc="none", color="k", label="never reached: drawn at the run's budget")
    axes[0].set_ylabel("environment control steps")
    axes[0].legend(fontsize=8)
    fig.suptitle("servo snake, one seed per point, 4096 worlds on one H200 (docs/lab/layer2.md §12)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main():
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    p.add_argument("--runs", default="docs/gpu/scaling_h200.json")
    p.add_argument("--out", default="docs/gpu/scaling_h200", help="writes OUT.png, OUT.md and OUT_rows.json")
    args = p.parse_args()
    with open(args.runs) as f:
        runs = json.load(f)["runs"]
    rows = rows_of(runs)
    plot(args.out + ".png", rows)
    table = format_scaling_table(rows).replace("held-out evaluations", "validation evaluations")
    with open(args.out + ".md", "w") as f:
        f.write(table + "\n")
    with open(args.out + "_rows.json", "w") as f:
        json.dump(rows, f, indent=1)
    print(table)


if __name__ == "__main__":
    main()
