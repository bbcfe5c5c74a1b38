"""Energy drift and trajectory error of the chain solver's integrators (issue 24 probe)."""
import functools
import json
import sys

sys.path.insert(0, "/work/main/benchmarks")
import torch
import warp as wp

wp.config.log_level = wp.LOG_WARNING
torch.set_num_threads(1)
from chain_checks import energy_check
from substeps import trajectory

import modsnake_warp.sim as simmod
from modsnake_warp import SnakeSpec
from modsnake_warp.physics import SolverChain

which = sys.argv[1]
what = sys.argv[2]
simmod.SolverChain = functools.partial(SolverChain, integrator=which)
if what == "energy":
    for n in (2, 4):
        for sub in (2, 8):
            r = energy_check(SnakeSpec(solver="chain", n=n, substeps=sub))
            print(json.dumps({"integrator": which, "n": n, **r}), flush=True)
else:
    n = int(what)
    SnakeSpec.check_explicit_stability = lambda self, *a: None
    base = SnakeSpec(solver="mujoco", n=n)
    ref_q, ref_tip = torch.load(f"/tmp/integ/ref{n}.pt") if __import__("os").path.exists(f"/tmp/integ/ref{n}.pt") else (None, None)
    if ref_q is None:
        ref_q, ref_tip = trajectory(base.replace(substeps=40), 16, 200, 25)
        torch.save((ref_q, ref_tip), f"/tmp/integ/ref{n}.pt")
        q, tip = trajectory(base.replace(substeps=4), 16, 200, 25)
        dq = (q - ref_q).abs()
        print(json.dumps({"solver": "mujoco", "n": n, "substeps": 4, "max_joint_dev_rad": float(dq.max()), "rms": float(dq.pow(2).mean().sqrt()), "max_tip_mm": float(1e3 * (tip - ref_tip).norm(dim=-1).max())}), flush=True)
    for sub in (2, 4, 8):
        q, tip = trajectory(base.replace(solver="chain", substeps=sub), 16, 200, 25)
        ok = bool(torch.isfinite(q).all())
        dq = (q - ref_q).abs()
        print(json.dumps({"integrator": which, "n": n, "substeps": sub, "finite": ok, "max_joint_dev_rad": float(dq.max()), "rms": float(dq.pow(2).mean().sqrt()), "max_tip_mm": float(1e3 * (tip - ref_tip).norm(dim=-1).max())}), flush=True)
