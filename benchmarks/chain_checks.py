"""Robustness and energy of the chain solver (issue #13), one JSON line per check.

- ``episodes``: ``--episodes`` random-target episodes of 2 s on the default 2x6 snake (a new uniform target
  inside the limits every 0.5 s, slewed as in training; every episode starts from a uniform random pose):
  whether any world went non-finite, the largest joint excursion past a limit [rad].
- ``full_speed``: targets jumping between the two extremes every 0.1 s with the slew limit lifted
  (``max_target_rate`` 1000 rad/s): the largest excursion past a limit [rad], chain and Newton's MuJoCo solver.
- ``energy``: drives off, no damping, gravity on, limits far away (a passive 12-link pendulum from 0.3 rad
  on every joint) for 10 s: total energy drift relative to the swing's energy scale (weight x length), final,
  largest and secular (last fifth's mean against the first's), for the chain solver and, beside it, Newton's
  MuJoCo solver at the same steps (benchmarks/integrators.py runs it for each integrator).

    python benchmarks/chain_checks.py [--episodes 10000] [--worlds 1000] [--substeps 2] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np
import torch


def episodes_check(spec, worlds: int, episodes: int, seed: int = 0) -> dict:
    from modsnake_warp.sim import Sim

    sim = Sim(spec, worlds, "cpu")
    g = torch.Generator().manual_seed(seed)
    steps = int(round(2.0 * spec.control_hz))
    hold = int(round(0.5 * spec.control_hz))
    lo, hi = spec.target_low, spec.target_high
    finite, over, done = True, 0.0, 0
    while done < episodes:
        q0 = lo + (hi - lo) * torch.rand(worlds, spec.dof, generator=g)
        sim.reset(torch.arange(worlds), q0)
        for t in range(steps):
            if t % hold == 0:
                sim.command.copy_(lo + (hi - lo) * torch.rand(worlds, spec.dof, generator=g))
            sim.step()
        q = sim.joint_q
        finite = finite and bool(torch.isfinite(q).all())
        over = max(over, float((q.abs() - spec.limit_upper).clamp(min=0).max()))
        done += worlds
    return {"check": "episodes", "episodes": done, "seconds_each": 2.0, "finite": finite,
            "max_past_limit_rad": over}


def full_speed_check(spec, worlds: int, steps: int = 500) -> dict:
    from modsnake_warp.sim import Sim

    spec = spec.replace(max_target_rate=1000.0)
    sim = Sim(spec, worlds, "cpu")
    g = torch.Generator().manual_seed(1)
    over, finite = 0.0, True
    for t in range(steps):
        if t % 5 == 0:
            sim.command.copy_(torch.where(torch.rand(worlds, spec.dof, generator=g) < 0.5, -10.0, 10.0))
        sim.step()
        over = max(over, float((sim.joint_q.abs() - spec.limit_upper).clamp(min=0).max()))
        finite = finite and bool(torch.isfinite(sim.joint_q).all())
    return {"check": "full_speed", "solver": sim.solver_name, "substeps": sim.substeps, "steps": steps,
            "finite": finite, "max_past_limit_rad": over, "max_target_rate": spec.max_target_rate}


def energy_check(spec, seconds: float = 10.0, amplitude: float = 0.3, hanging: bool = False) -> dict:
    """Energy from the body frames the solver writes: kinetic 1/2 (m v.v + w.I w) + armature, potential m g z.
    Any solver (``spec.solver``), so the chain solver's drift can be set beside MuJoCo's at the same step. The arm
    stands up from its mount (a falling, whipping inverted chain) unless ``hanging`` (mounted upside down: a
    pendulum, which at a small ``amplitude`` is a near-linear oscillator)."""
    from modsnake_warp.sim import Sim

    spec = spec.replace(gain_profile="uniform", target_ke=1e-9, target_kd=0.0, limit_lower=-10.0, limit_upper=10.0,
                        target_margin=0.0, gravity_compensation=False,
                        base_pose=(0, 0, 0, 1, 0, 0, 0) if hanging else (0, 0, 0, 0, 0, 0, 1))
    sim = Sim(spec, 1, "cpu")
    sim.reset([0], torch.full((1, spec.dof), amplitude))
    model = sim.model
    m = model.body_mass.numpy().astype(np.float64)
    inertia = model.body_inertia.numpy().astype(np.float64)
    com = model.body_com.numpy().astype(np.float64)
    arm = model.joint_armature.numpy().astype(np.float64)

    def energy():
        bq = sim.state_0.body_q.numpy().astype(np.float64)
        bqd = sim.state_0.body_qd.numpy().astype(np.float64)
        e = 0.5 * float(arm @ sim.state_0.joint_qd.numpy().astype(np.float64) ** 2)
        for b in range(len(m)):
            x, y, z, w = bq[b, 3:]
            R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                          [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                          [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
            c = R @ com[b] + bq[b, :3]
            v, om = bqd[b, :3], bqd[b, 3:]
            e += 0.5 * m[b] * v @ v + 0.5 * om @ (R @ inertia[b] @ R.T) @ om + m[b] * 9.81 * c[2]
        return e

    e0 = energy()
    series, finite = [e0], True
    for _ in range(int(round(seconds * spec.control_hz))):
        sim.step()
        e = energy()
        finite = finite and math.isfinite(e)
        if not finite:
            break
        series.append(e)
    scale = float(m.sum()) * 9.81 * spec.dof * spec.link_length
    es = np.array(series)
    fifth = max(len(es) // 5, 1)
    return {"check": "energy", "solver": sim.solver_name, "integrator": spec.integrator, "n": spec.n,
            "amplitude_rad": amplitude, "hanging": hanging, "seconds": seconds, "substeps": sim.substeps, "dt_ms": 1e3 * sim.sim_dt, "finite": finite,
            "final_drift_rel": (es[-1] - e0) / scale if finite else None,
            "max_drift_rel": float(np.abs(es - e0).max()) / scale if finite else None,
            # the secular part: last fifth's mean minus the first fifth's (an oscillation alone gives ~0)
            "trend_rel": float(es[-fifth:].mean() - es[:fifth].mean()) / scale if finite else None,
            "scale_J": scale}


def main():
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    p.add_argument("--episodes", type=int, default=10000)
    p.add_argument("--worlds", type=int, default=1000)
    p.add_argument("--substeps", type=int, default=None, help="chain substeps (default: the spec's)")
    p.add_argument("--out", default=None, help="also write the results as a JSON list")
    args = p.parse_args()
    from modsnake_warp import SnakeSpec
    from modsnake_warp.runtime import quiet_runtime

    quiet_runtime()

    spec = SnakeSpec(solver="chain", substeps=args.substeps)
    results = []
    checks = [lambda s=s, sub=sub: energy_check(SnakeSpec(solver=s, substeps=sub))
              for s, sub in (("chain", None), ("chain", 4), ("chain", 10), ("mujoco", 4), ("mujoco", 10))]
    checks += [lambda: full_speed_check(spec, 64), lambda: full_speed_check(spec.replace(solver="mujoco", substeps=None), 64),
               lambda: episodes_check(spec, args.worlds, args.episodes)]
    for fn in checks:
        r = fn()
        results.append(r)
        print(json.dumps(r), flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(results, f, indent=2)


if __name__ == "__main__":
    main()
