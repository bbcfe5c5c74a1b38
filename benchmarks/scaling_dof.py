"""How the physics cost grows with the snake: raw Sim control steps/s for n folds (DOF 6n) per solver.

For every n in ``--folds`` and every solver (the chain solver, Newton's Featherstone and MuJoCo solvers, each
at its default substeps) one Sim of ``--worlds`` worlds holds random targets; on the CPU plain MuJoCo's
``mujoco.rollout`` on one thread and on all cores is measured on the same chain in the same run (the ratio a CPU
user compares with). Writes one JSON (``--out``) and a log-log plot of steps/s against DOF (``--plot``).

    python benchmarks/scaling_dof.py [--folds 2 4 8] [--worlds 1024] [--device cpu] [--out F.json] [--plot F.png]
"""

from __future__ import annotations

import argparse
import json
import os


def sim_rate(spec, worlds: int, device: str, seconds: float) -> float:
    """Control steps/s of the raw Sim holding random targets: `modsnake bench`'s sim point."""
    from modsnake_warp.bench.envs import env_rate, make_bench_env
    from modsnake_warp.bench.timing import device_sync

    return env_rate(make_bench_env("sim", spec, worlds, device), seconds, device_sync(device))


def main():
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    p.add_argument("--folds", type=int, nargs="+", default=[2, 4, 8])
    p.add_argument("--worlds", type=int, default=1024)
    p.add_argument("--solvers", nargs="+", default=["chain", "featherstone", "mujoco"])
    p.add_argument("--device", default="cpu")
    # The snake of the documented table (docs §9); Featherstone goes NaN on the servo snake of 2+ folds.
    p.add_argument("--snake", choices=["inertia_armature", "servo"], default="inertia_armature")
    p.add_argument("--seconds", type=float, default=2.0)
    p.add_argument("--out", default=None)
    p.add_argument("--plot", default=None)
    args = p.parse_args()
    from modsnake_warp import SnakeSpec
    from modsnake_warp.runtime import quiet_runtime

    quiet_runtime()
    from modsnake_warp.bench.timing import metadata

    res = {"meta": metadata(args.device), "worlds": args.worlds, "unit": "control steps / s (all worlds)", "rows": []}
    for n in args.folds:
        spec = SnakeSpec.variant(args.snake, n=n)
        row = {"n": n, "dof": spec.dof}
        for solver in args.solvers:
            row[solver] = sim_rate(spec.replace(solver=solver), args.worlds, args.device, args.seconds)
        if args.device == "cpu":
            from modsnake_warp.bench.mujoco_ref import rollout_rate

            row["plain_mujoco_1thread"] = rollout_rate(spec, args.worlds, args.seconds, threads=1)
            row["plain_mujoco_all"] = rollout_rate(spec, args.worlds, args.seconds)
            row["cores"] = os.cpu_count()
        res["rows"].append(row)
        print(json.dumps(row), flush=True)
        if args.out:
            with open(args.out, "w") as f:
                json.dump(res, f, indent=2)
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 4))
        dof = [r["dof"] for r in res["rows"]]
        names = list(args.solvers) + (["plain_mujoco_1thread", "plain_mujoco_all"] if args.device == "cpu" else [])
        for name in names:
            ax.plot(dof, [r[name] for r in res["rows"]], "o-", label=name.replace("_", " "))
        ax.set_xscale("log", base=2)
        ax.set_yscale("log")
        ax.set_xticks(dof, [str(d) for d in dof])
        ax.set_xlabel("degrees of freedom (6 per fold)")
        ax.set_ylabel("control steps / s")
        ax.set_title(f"physics cost vs snake size, {args.worlds} worlds, {args.device}")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)


if __name__ == "__main__":
    main()
