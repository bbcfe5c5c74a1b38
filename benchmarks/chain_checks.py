"""Robustness and energy of the chain solver (issue #13), one JSON line per check.

- ``episodes``: ``--episodes`` random-target episodes of 2 s on the default snake of ``--folds`` folds (a new
  uniform target inside the limits every 0.5 s, slewed as in training; every episode starts from a uniform random
  pose):
  whether any world went non-finite, the largest joint excursion past a limit [rad].
- ``full_speed``: targets jumping between the two extremes every 0.1 s with the slew limit lifted
  (``max_target_rate`` 1000 rad/s): the largest excursion past a limit [rad], chain and Newton's MuJoCo solver.
- ``energy``: drives off, no damping, gravity on, limits far away (a passive 12-link pendulum from 0.3 rad
  on every joint) for 10 s: total energy drift relative to the swing's energy scale (weight x length), final,
  largest and secular (last fifth's mean against the first's), for the chain solver and, beside it, Newton's
  MuJoCo solver at the same steps (benchmarks/integrators.py runs it for each integrator).

    python benchmarks/chain_checks.py [--episodes 10000] [--worlds 1000] [--substeps 2] [--folds 2] [--out FILE]
"""

from __future__ import annotations

import argparse
import json

import torch

from modsnake_warp.bench.checks import energy_check  # shared with benchmarks/integrators.py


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
    return {"check": "episodes", "n": spec.n, "substeps": sim.substeps, "integrator": spec.integrator,
            "episodes": done, "seconds_each": 2.0, "finite": finite, "max_past_limit_rad": over}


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
    return {"check": "full_speed", "n": spec.n, "solver": sim.solver_name, "substeps": sim.substeps, "steps": steps,
            "finite": finite, "max_past_limit_rad": over, "max_target_rate": spec.max_target_rate}




def main():
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    p.add_argument("--episodes", type=int, default=10000)
    p.add_argument("--worlds", type=int, default=1000)
    p.add_argument("--substeps", type=int, default=None, help="chain substeps (default: the spec's)")
    p.add_argument("--folds", type=int, default=2, help="folds of the snake of the full-speed and episode checks")
    p.add_argument("--out", default=None, help="also write the results as a JSON list")
    args = p.parse_args()
    from modsnake_warp import SnakeSpec
    from modsnake_warp.runtime import quiet_runtime

    quiet_runtime()

    spec = SnakeSpec(n=args.folds, solver="chain", substeps=args.substeps)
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
