import functools
import json
import sys

import numpy as np
import torch
import warp as wp

wp.config.log_level = wp.LOG_WARNING
torch.set_num_threads(1)
import modsnake_warp.sim as simmod
from modsnake_warp import SnakeSpec
from modsnake_warp.physics import SolverChain
from modsnake_warp.sim import Sim


def run(integ, n, sub, seconds=10.0, q0=0.3):
    simmod.SolverChain = functools.partial(SolverChain, integrator=integ)
    spec = SnakeSpec(solver="chain", n=n, substeps=sub).replace(gain_profile="uniform", target_ke=1e-9, target_kd=0.0, limit_lower=-10.0, limit_upper=10.0,
                        target_margin=0.0, gravity_compensation=False, base_pose=(0, 0, 0, 0, 0, 0, 1))
    sim = Sim(spec, 1, "cpu")
    sim.reset([0], torch.full((1, spec.dof), q0))
    model = sim.model
    m = model.body_mass.numpy().astype(np.float64); inertia = model.body_inertia.numpy().astype(np.float64)
    com = model.body_com.numpy().astype(np.float64); arm = model.joint_armature.numpy().astype(np.float64)
    def energy():
        bq = sim.state_0.body_q.numpy().astype(np.float64); bqd = sim.state_0.body_qd.numpy().astype(np.float64)
        e = 0.5 * float(arm @ sim.state_0.joint_qd.numpy().astype(np.float64) ** 2)
        for b in range(len(m)):
            x, y, z, w = bq[b, 3:]
            R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                          [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                          [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
            c = R @ com[b] + bq[b, :3]; v, om = bqd[b, :3], bqd[b, 3:]
            e += 0.5 * m[b] * v @ v + 0.5 * om @ (R @ inertia[b] @ R.T) @ om + m[b] * 9.81 * c[2]
        return e
    es = [energy()]
    for _ in range(int(round(seconds * spec.control_hz))):
        sim.step(); es.append(energy())
    es = np.array(es); scale = float(m.sum()) * 9.81 * spec.dof * spec.link_length
    if not np.isfinite(es).all():
        return {"integrator": integ, "n": n, "substeps": sub, "finite": False}
    k = len(es) // 5
    return {"integrator": integ, "n": n, "substeps": sub, "dt_ms": 1e3 * spec.control_dt / sub, "finite": True,
            "trend_rel": float((es[-k:].mean() - es[:k].mean()) / scale), "max_rel": float(np.abs(es - es[0]).max() / scale),
            "final_rel": float((es[-1] - es[0]) / scale)}

for integ in sys.argv[1].split(","):
    for n in (2, 4, 8):
        for sub in (2, 4, 8):
            print(json.dumps(run(integ, n, sub)), flush=True)
