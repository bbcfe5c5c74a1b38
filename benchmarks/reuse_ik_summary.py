"""Collect layer-2 runs (metrics.json of `modsnake train global`) into one JSON: held-out success, the chosen
iteration, the validation history, the command's settings; and per (folds, iterations) the seeds' held-out
success with its IQM and 95 % bootstrap interval (modsnake_warp.stats; with 3 seeds the IQM is the mean and the
interval spans min..max).

    python benchmarks/reuse_ik_summary.py RUN_DIR... --out docs/reuse_ik/layer2_cpu.json
"""

from __future__ import annotations

import argparse
import json
import os


def summarize(run: str) -> dict:
    """One run directory -> its record (the fields a table cell needs); ``DIR@FILE`` reads DIR/FILE instead of
    DIR/metrics.json (a copy kept before a --resume overwrote it)."""
    run, _, name = run.partition("@")
    with open(os.path.join(run, name or "metrics.json")) as f:
        m = json.load(f)
    with open(os.path.join(run, "config.json")) as f:
        c = json.load(f)
    with open(os.path.join(run, "spec.json")) as f:
        spec = json.load(f)
    pre = c["preset"]
    return {
        "run": os.path.basename(os.path.normpath(run)) + (f"@{name}" if name else ""), "folds": spec["n"], "seed": m["seed"],
        "num_envs": pre["num_envs"], "processes": pre.get("processes"), "iterations": m["iterations"],
        "env_steps": m["env_steps"], "reuse": c.get("reuse"), "held_out_success": m["success_rate"],
        "median_final_distance_m": m["median_final_distance_m"], "selected_iteration": m["selected_iteration"],
        "validation": [[h["iteration"], h["success_rate"]] for h in m["history"]],
        "train_wall_s": m["train_wall_s"], "device": m["device"],
    }


def main():
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    p.add_argument("runs", nargs="+")
    p.add_argument("--out", required=True)
    p.add_argument("--extra", action="append", default=[], metavar="JSON",
                   help="a record of a run whose metrics.json was overwritten (by a --resume), e.g. its held-out "
                        "success at 150 iterations read from its log: keys run, folds, seed, iterations, "
                        "held_out_success, source")
    a = p.parse_args()
    from modsnake_warp.stats import seed_summary

    rows = [summarize(r) for r in a.runs] + [json.loads(x) for x in a.extra]
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["folds"], r["iterations"]), {})[r["seed"]] = r["held_out_success"]
    table = [{"folds": n, "iterations": it, **seed_summary(per_seed)} for (n, it), per_seed in sorted(groups.items())]
    os.makedirs(os.path.dirname(a.out) or ".", exist_ok=True)
    with open(a.out, "w") as f:
        json.dump({"runs": rows, "table": table}, f, indent=1)
    for r in rows:
        best = max((v for _, v in r.get("validation", [])), default=float("nan"))
        print(f"{r['run']}: {r['folds']} folds seed {r['seed']}: held-out {100 * r['held_out_success']:.1f} % "
              f"(iteration {r.get('selected_iteration')}), best validation {100 * best:.1f} %")
    for t in table:
        print(f"{t['folds']} folds, {t['iterations']} it: {json.dumps(t)}")


if __name__ == "__main__":
    main()
