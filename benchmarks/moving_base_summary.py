"""Summarise the moving-base campaign (benchmarks/gpu/moving_base.sh, docs/lab/layer2.md §16) into one JSON and a
markdown table: per fold policy its one-fold held-out success, theta = 0 on 3 / 4 / 6 folds (validation goals)
and layer 2's held-out success on 2 / 3 / 4 / 6 folds.

    python benchmarks/moving_base_summary.py docs/gpu/moving_base_h200 --out docs/gpu/moving_base_h200/summary.json
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import re


def _json(path: str):
    with open(path) as f:
        return json.load(f)


def _theta0(log: str) -> float:
    """The success rate a fold_settling.py log printed (its JSON is the log's last object)."""
    text = open(log).read()
    return float(_json_from(text)["success_rate"])


def _json_from(text: str) -> dict:
    return json.loads(text[text.index("{"):text.rindex("}") + 1])


def collect(root: str) -> dict:
    """{fold policy name: {...}} from every part directory under ``root``."""
    folds: dict[str, dict] = {}
    for metrics in sorted(glob.glob(os.path.join(root, "part*", "*", "metrics.json"))):
        run_dir = os.path.dirname(metrics)
        name, part = os.path.basename(run_dir), os.path.basename(os.path.dirname(run_dir))
        m, cfg = _json(metrics), _json(os.path.join(run_dir, "config.json"))
        if m["stage"] == "local":
            f = folds.setdefault(name, {})
            f.update(part=part, seed=m["seed"], base_motion=cfg["reach"].get("base_motion", 0.0),
                     start="fine-tune of ref" if name.startswith("ft_") else "scratch", iterations=m["iterations"],
                     selected_iteration=m["selected_iteration"], fold_held_out=m["success_rate"],
                     fold_median_mm=round(1e3 * m["median_final_distance_m"], 2))
            continue
        hit = re.fullmatch(r"g(\d)_(.+?)(_300)?", name)
        if not hit:
            continue
        n, fold, longer = int(hit.group(1)), hit.group(2), bool(hit.group(3))
        best = max(m["history"], key=lambda h: h["success_rate"])
        key = f"layer2_n{n}" + ("_300" if longer else "")
        folds.setdefault(fold, {})[key] = {
            "held_out": m["success_rate"], "iterations": m["iterations"], "env_steps": m["env_steps"],
            "selected_iteration": m["selected_iteration"], "best_validation": best["success_rate"],
            "validation": [h["success_rate"] for h in m["history"]], "part": part,
        }
    for log in sorted(glob.glob(os.path.join(root, "part*", "t0_*_n*.log"))):
        hit = re.fullmatch(r"t0_(.+)_n(\d)\.log", os.path.basename(log))
        if hit:
            folds.setdefault(hit.group(1), {})[f"theta0_n{hit.group(2)}"] = _theta0(log)
    folds.setdefault("ref", {}).update(start="runs/gpu_local_servo (500 it, grounded)", seed=0, base_motion=0.0,
                                       fold_held_out=0.993, selected_iteration=340)
    return folds


def table(folds: dict) -> str:
    """Markdown rows, grounded first, then by base motion and seed."""
    def pct(v):
        return "–" if v is None else f"{100 * v:.1f}"
    rows = ["| fold policy | seed | base motion [rad] | one fold (held-out) | θ = 0: 3 / 4 / 6 folds (validation) | "
            "layer 2, 4 folds, 150 it: best validation | held-out | 300 it: held-out |",
            "|---|---:|---:|---:|---|---:|---:|---:|"]
    order = sorted(folds, key=lambda k: (folds[k].get("base_motion", 0.0), folds[k].get("start", ""), folds[k].get("seed", 0)))
    for k in order:
        f = folds[k]
        t0 = " / ".join(pct(f.get(f"theta0_n{n}")) for n in (3, 4, 6))
        g4, g4l = f.get("layer2_n4", {}), f.get("layer2_n4_300", {})
        rows.append(f"| {k} ({f.get('start', '')}) | {f.get('seed')} | {f.get('base_motion')} | {pct(f.get('fold_held_out'))} % "
                    f"| {t0} % | {pct(g4.get('best_validation'))} % | {pct(g4.get('held_out'))} % "
                    f"| {pct(g4l.get('held_out')) + ' %' if g4l else '–'} |")
    return "\n".join(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root", help="the campaign's directory (parts part1..partN)")
    ap.add_argument("--out", help="write the JSON here")
    a = ap.parse_args()
    folds = collect(a.root)
    if a.out:
        with open(a.out, "w") as f:
            json.dump(folds, f, indent=1, sort_keys=True)
    print(table(folds))


if __name__ == "__main__":
    main()
