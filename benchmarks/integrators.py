"""The chain solver's integrators (issue #24): passive energy drift and trajectory error against fine-step MuJoCo.

For every ``--integrators`` x ``--folds`` x ``--substeps``:

- ``energy`` (benchmarks/chain_checks.py): drives off, no damping, a passive chain hanging from its mount (a
  pendulum) from 0.05 rad (near-linear, where an oscillator's step matrix decides) and 0.5 rad on every joint
  for 10 s; final, largest and secular energy change relative to weight x length;
- ``trajectory`` (benchmarks/substeps.py): ``--worlds`` worlds of the default servo snake through 4 s of random
  targets (a new one every 0.5 s, slewed as in training) against Newton's MuJoCo solver at 40 substeps (0.5 ms):
  max / RMS joint deviation [rad] and max tip deviation [mm]; MuJoCo at its default 4 substeps beside it.

    python benchmarks/integrators.py [--integrators theta midpoint euler] [--folds 2 4 8] [--substeps 2 4 8]
        [--thetas 0.55 0.6 0.65] [--out FILE]
"""

from __future__ import annotations

import argparse
import json

import torch

from modsnake_warp.bench.checks import energy_check, trajectory


def deviation(q, tip, ref_q, ref_tip) -> dict:
    """Max / RMS joint and max tip deviation of one run from the reference; None where it went non-finite."""
    if not bool(torch.isfinite(q).all()):
        return {"finite": False}
    dq = (q - ref_q).abs()
    return {"finite": True, "max_joint_dev_rad": float(dq.max()), "rms_joint_dev_rad": float(dq.pow(2).mean().sqrt()),
            "max_tip_dev_mm": float(1e3 * (tip - ref_tip).norm(dim=-1).max())}


def main():
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    p.add_argument("--integrators", nargs="+", default=["theta", "midpoint", "euler"])
    p.add_argument("--folds", type=int, nargs="+", default=[2, 4, 8])
    p.add_argument("--substeps", type=int, nargs="+", default=[2, 4, 8])
    p.add_argument("--worlds", type=int, default=16)
    p.add_argument("--thetas", type=float, nargs="+", default=None,
                   help="the theta integrator's weights to run (default: the spec's); trajectory only if given")
    p.add_argument("--out", default=None, help="also write the results as a JSON list")
    args = p.parse_args()
    from modsnake_warp import SnakeSpec
    from modsnake_warp.runtime import quiet_runtime

    quiet_runtime()
    SnakeSpec.check_explicit_stability = lambda self, *a: None  # pyright: ignore[reportAttributeAccessIssue]
    results = []

    def emit(r):
        results.append(r)
        print(json.dumps(r), flush=True)

    for n in args.folds:
        base = SnakeSpec(n=n)
        ref_q, ref_tip = trajectory(base.replace(solver="mujoco", substeps=40), args.worlds, 200, 25)
        q, tip = trajectory(base.replace(solver="mujoco", substeps=4), args.worlds, 200, 25)
        emit({"check": "trajectory", "solver": "mujoco", "n": n, "substeps": 4, **deviation(q, tip, ref_q, ref_tip)})
        for integ in args.integrators:
            thetas = (args.thetas or [base.integrator_theta]) if integ == "theta" else [base.integrator_theta]
            for t in thetas:
                for sub in args.substeps:
                    spec = base.replace(solver="chain", substeps=sub, integrator=integ, integrator_theta=t)
                    q, tip = trajectory(spec, args.worlds, 200, 25)
                    emit({"check": "trajectory", "solver": "chain", "integrator": integ, "n": n, "substeps": sub,
                          **({"theta": t} if integ == "theta" else {}), **deviation(q, tip, ref_q, ref_tip)})
                    if args.thetas is None:
                        for amplitude in (0.05, 0.5):
                            emit(energy_check(spec, amplitude=amplitude, hanging=True))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(results, f, indent=2)


if __name__ == "__main__":
    main()
