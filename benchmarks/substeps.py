"""Accuracy of fewer physics substeps: joint and tip trajectories against the same solver at a fine dt.

Every configuration runs the default 2x6 snake (W worlds) through the same sequence of random joint targets
(a new target inside the limits every ``--hold`` control steps, slewed as in training) for ``--steps`` control
steps from rest, and is compared with a reference run at ``--ref-substeps`` substeps of the same solver, or of
``--ref-solver`` (for example the chain solver against Newton's MuJoCo solver at a fine step):
max and RMS joint-angle deviation [rad], max tip-position deviation [mm], and whether the run stayed finite.
The spec's explicit-stability check is bypassed for the coarse Featherstone runs (that is what is measured).

    python benchmarks/substeps.py [--solver featherstone] [--substeps 10 8 6 4] [--ref-substeps 40] [--ref-solver mujoco]
"""

from __future__ import annotations

import argparse
import json

import torch
import warp as wp

from modsnake_warp.bench.checks import trajectory  # shared with benchmarks/integrators.py


def main():
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    p.add_argument("--solver", default="featherstone", choices=["featherstone", "mujoco", "chain"])
    p.add_argument("--ref-solver", default=None, choices=["featherstone", "mujoco", "chain"],
                   help="solver of the fine reference run (default: --solver)")
    p.add_argument("--substeps", type=int, nargs="+", default=[10, 8, 6, 4])
    p.add_argument("--ref-substeps", type=int, default=40)
    p.add_argument("--worlds", type=int, default=32)
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--hold", type=int, default=25, help="control steps per random target (default 25 = 0.5 s)")
    p.add_argument("--folds", type=int, default=2, help="n of the snake (default 2)")
    p.add_argument("--gain-profile", default="servo", help="SnakeSpec.gain_profile (default servo)")
    p.add_argument("--armature", type=float, default=0.05, help="SnakeSpec.armature (default 0.05)")
    args = p.parse_args()
    wp.config.log_level = wp.LOG_WARNING
    torch.set_num_threads(1)
    from modsnake_warp import SnakeSpec

    SnakeSpec.check_explicit_stability = lambda self, *a: None  # pyright: ignore[reportAttributeAccessIssue]  measure the coarse runs instead of refusing them
    base = SnakeSpec(solver=args.solver, n=args.folds, gain_profile=args.gain_profile, armature=args.armature)
    ref_solver = args.ref_solver or args.solver
    ref_spec = base.replace(solver=ref_solver, substeps=args.ref_substeps)
    ref_q, ref_tip = trajectory(ref_spec, args.worlds, args.steps, args.hold)
    for sub in args.substeps:
        spec = base.replace(substeps=sub)
        try:
            q, tip = trajectory(spec, args.worlds, args.steps, args.hold)
            finite = bool(torch.isfinite(q).all())
        except Exception as e:  # a refused or diverged configuration is a result here
            print(json.dumps({"solver": args.solver, "substeps": sub, "error": f"{type(e).__name__}: {e}"}))
            continue
        dq = (q - ref_q).abs()
        print(json.dumps({
            "solver": args.solver, "substeps": sub, "dt_ms": round(1e3 * spec.control_dt / sub, 3),
            "reference_solver": ref_solver, "reference_substeps": args.ref_substeps, "finite": finite,
            "max_joint_dev_rad": float(dq.max()) if finite else None,
            "rms_joint_dev_rad": float(dq.pow(2).mean().sqrt()) if finite else None,
            "max_tip_dev_mm": float(1e3 * (tip - ref_tip).norm(dim=-1).max()) if finite else None,
        }), flush=True)


if __name__ == "__main__":
    main()
