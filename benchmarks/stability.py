"""Where Featherstone's explicit PD drive goes NaN: the fewest substeps that stay finite, over armature, kd and
gain profile, and the stability ratios of SnakeSpec.check_explicit_stability at that boundary.

Every configuration runs the 2x6 snake (``--worlds`` worlds) through random joint targets across the whole
target range (a new one every 0.5 s, slewed as in training) for ``--steps`` control steps; a run is stable if
every joint angle and rate stays finite and below 1e4 rad/s. The smallest stable substep count is found by
bisection over 1..``--max-substeps`` (graph capture off, so odd counts run too). For the boundary pair (largest
unstable, smallest stable) it prints the damping ratio kd*dt/I and the semi-implicit Euler ratio
(2 kd dt + ke dt^2) / I, with I = SnakeSpec.tip_inertia() (armature + the tip link about its joint).

    python benchmarks/stability.py [--armature 0.005 0.01 0.02] [--kd 4 8 16] [--profiles inertia uniform]
"""

from __future__ import annotations

import argparse
import json

import torch
import warp as wp


def stays_finite(spec, substeps: int, worlds: int, steps: int) -> bool:
    """True if ``spec`` at ``substeps`` stays finite under the random target sequence."""
    from modsnake_warp.sim import Sim

    sim = Sim(spec.replace(substeps=substeps, graph_capture=False), worlds, "cpu")
    g = torch.Generator().manual_seed(0)
    for t in range(steps):
        if t % 25 == 0:
            u = torch.rand(worlds, spec.dof, generator=g)
            sim.command.copy_(spec.target_low + (spec.target_high - spec.target_low) * u)
        sim.step()
        if t % 10 == 9 or t == steps - 1:
            q, qd = sim.joint_q, sim.joint_qd
            if not (torch.isfinite(q).all() and torch.isfinite(qd).all() and qd.abs().max() < 1e4):
                return False
    return True


def ratios(spec, substeps: int) -> dict:
    """The two stability ratios of the explicit drive at ``substeps``."""
    inertia = spec.tip_inertia()
    dt = spec.control_dt / substeps
    return {"kd_dt_over_I": round(spec.target_kd * dt / inertia, 4),
            "euler_ratio": round((2.0 * spec.target_kd * dt + spec.target_ke * dt * dt) / inertia, 4)}


def main():
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    p.add_argument("--armature", type=float, nargs="+", default=[0.005, 0.01, 0.02])
    p.add_argument("--kd", type=float, nargs="+", default=[4.0, 8.0, 16.0])
    p.add_argument("--profiles", nargs="+", default=["inertia_armature", "uniform"])
    p.add_argument("--worlds", type=int, default=8)
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--max-substeps", type=int, default=24)
    args = p.parse_args()
    wp.config.log_level = wp.LOG_WARNING
    torch.set_num_threads(1)
    from modsnake_warp import SnakeSpec

    # Measure the coarse runs instead of refusing them.
    SnakeSpec.check_explicit_stability = lambda self, *a: None  # pyright: ignore[reportAttributeAccessIssue]
    for profile in args.profiles:
        for arm in args.armature:
            for kd in args.kd:
                spec = SnakeSpec(armature=arm, target_kd=kd, gain_profile=profile, solver="featherstone")
                lo, hi = 0, args.max_substeps  # lo: unstable (0 = none found), hi: stable
                if not stays_finite(spec, hi, args.worlds, args.steps):
                    print(json.dumps({"profile": profile, "armature": arm, "kd": kd,
                                      "error": f"unstable even at {hi} substeps"}), flush=True)
                    continue
                while hi - lo > 1:
                    mid = (lo + hi) // 2
                    if stays_finite(spec, mid, args.worlds, args.steps):
                        hi = mid
                    else:
                        lo = mid
                row = {"profile": profile, "armature": arm, "kd": kd, "ke": spec.target_ke,
                       "tip_inertia": round(spec.tip_inertia(), 6), "min_stable_substeps": hi,
                       "stable": ratios(spec, hi)}
                if lo:
                    row["max_unstable_substeps"] = lo
                    row["unstable"] = ratios(spec, lo)
                print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
