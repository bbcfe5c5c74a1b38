"""Physics checks the benchmark scripts share (benchmarks/substeps.py, chain_checks.py, integrators.py): a snake's
trajectory under a fixed random target sequence, and a passive chain's energy."""

from __future__ import annotations

import math

import numpy as np
import torch


def trajectory(spec, worlds: int, steps: int, hold: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(joint_q [steps, W, D], last tip position [steps, W, 3]) of ``spec`` under the fixed target sequence."""
    from modsnake_warp.sim import Sim

    sim = Sim(spec, worlds, "cpu")
    g = torch.Generator().manual_seed(0)
    qs, tips = [], []
    for t in range(steps):
        if t % hold == 0:
            u = torch.rand(worlds, spec.dof, generator=g, dtype=torch.float64)
            sim.command.copy_((spec.target_low + (spec.target_high - spec.target_low) * u).to(sim.command.dtype))
        sim.step()
        qs.append(sim.joint_q.clone())
        tips.append(sim.fold_tip[:, -1, :3].clone())
    return torch.stack(qs), torch.stack(tips)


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
