"""CPU throughput of the simulated snake: env control steps per second, Newton vs plain MuJoCo.

What is measured
    For every solver (``featherstone``, ``mujoco`` = Newton's SolverMuJoCo on mujoco_warp) and every world
    count W, a :class:`modsnake_warp.Sim` of the default :class:`~modsnake_warp.SnakeSpec` is built on the CPU,
    every world gets a fixed random joint target inside the limits (seeded ``torch.Generator``), a few steps
    warm it up, and then ``Sim.step()`` (one graph-captured control step: target clip, gravity compensation,
    the solver's substeps, fold frames) is timed. The result is *env control steps/s* = W x steps / seconds.

    In the same run the same chain is stepped by plain MuJoCo (the C library) from an MJCF written here from
    the spec: capsule geoms with ``fromto`` and ``density`` (so MuJoCo derives the same masses and inertias),
    the same hinge axes, ranges and armature, ``<position>`` actuators with kp = target_ke and kv = target_kd,
    gravity on, contacts off, integrator ``implicitfast`` (what Newton's SolverMuJoCo uses), body
    ``gravcomp="1"`` in place of our feed-forward torques, and timestep = control_dt / 4, so one control step
    is 4 physics steps as on Newton's MuJoCo path. A batch of B = W worlds, each with its own fixed control,
    is timed two ways:

    - ``mujoco.rollout`` on a 2-thread pool (chained calls of ``CHUNK`` control steps each; the per-step
      state recording that rollout does is included in the time);
    - a one-thread Python loop over B ``MjData``, ``mj_step(m, d, 4)`` per world per control step.

    Each point is timed adaptively: a few steps are timed first, then a count is chosen to last ~``--seconds``.
    Torch is limited to one thread; Warp's CPU kernels run on one thread anyway.

Usage
    python benchmarks/bench_sim.py [--worlds 1 16 64 256 1024] [--solvers featherstone mujoco]
                                   [--seconds 3] [--json FILE] [--markdown]
"""

# pyright: reportAttributeAccessIssue=false
# (mujoco ships compiled modules without type stubs: every attribute of theirs reads as unknown)

from __future__ import annotations

import argparse
import datetime
import json
import platform
import shlex
import sys
import time

import numpy as np

from modsnake_warp.bench.mujoco_ref import CHUNK, PHYS_PER_CONTROL, snake_mjcf

WARMUP = 5  # untimed control steps (or rollout calls) before every measurement
PROBE = 3  # steps timed to choose the measured count
SEED = 0


def rate(run, seconds: float) -> float:
    """Units per second of ``run(count)`` (runs ``count`` units): probe ``PROBE`` units, then time ~``seconds``."""
    run(WARMUP)
    t0 = time.perf_counter()
    run(PROBE)
    per_unit = (time.perf_counter() - t0) / PROBE
    count = max(PROBE, int(seconds / max(per_unit, 1e-9)))
    t0 = time.perf_counter()
    run(count)
    return count / (time.perf_counter() - t0)


def random_targets(spec, worlds: int) -> np.ndarray:
    """[worlds, dof] joint targets drawn uniformly inside the spec's target range (seeded)."""
    import torch

    g = torch.Generator().manual_seed(SEED)
    u = torch.rand(worlds, spec.dof, generator=g, dtype=torch.float64)
    return (spec.target_low + (spec.target_high - spec.target_low) * u).numpy()


# ---------------------------------------------------------------------------------------------- Newton
def bench_newton(spec, solver: str, worlds: int, targets: np.ndarray, seconds: float) -> float:
    """Env control steps/s of ``Sim.step()`` for ``worlds`` worlds with ``solver`` on the CPU."""
    import torch
    import warp as wp

    from modsnake_warp.sim import Sim

    sim = Sim(spec.replace(solver=solver), worlds, device="cpu")
    sim.command.copy_(torch.from_numpy(targets).to(sim.command.dtype))

    def run(count):
        for _ in range(count):
            sim.step()
        wp.synchronize_device("cpu")

    steps_per_s = worlds * rate(run, seconds)
    if not torch.isfinite(sim.joint_q).all():
        print(f"warning: {solver} W={worlds}: non-finite joint_q after the run", file=sys.stderr)
    return steps_per_s


# ---------------------------------------------------------------------------------------------- plain MuJoCo
def bench_plain_mujoco(spec, worlds: int, targets: np.ndarray, seconds: float) -> dict:
    """Env control steps/s of plain MuJoCo: ``rollout`` on 2 threads and a 1-thread ``mj_step`` loop."""
    import mujoco
    import mujoco.rollout

    m = mujoco.MjModel.from_xml_string(snake_mjcf(spec))
    full = mujoco.mjtState.mjSTATE_FULLPHYSICS
    d0 = mujoco.MjData(m)  # q = 0, at rest: the same start as Sim
    mujoco.mj_forward(m, d0)
    state0 = np.empty(mujoco.mj_stateSize(m, full))
    mujoco.mj_getState(m, d0, state0, full)

    # rollout, 2 threads: fixed control per world, chained calls of CHUNK control steps.
    nstep = PHYS_PER_CONTROL * CHUNK
    control = np.ascontiguousarray(np.repeat(targets[:, None, :], nstep, axis=1))  # [B, nstep, nu]
    init = np.tile(state0, (worlds, 1))
    out = np.empty((worlds, nstep, state0.size))
    with mujoco.rollout.Rollout(nthread=2) as pool:
        datas = [mujoco.MjData(m) for _ in range(2)]

        def run_rollout(count):
            for _ in range(count):
                pool.rollout(m, datas, init, control, nstep=nstep, state=out)
                init[:] = out[:, -1]

        rollout2 = worlds * CHUNK * rate(run_rollout, seconds)

    # one thread, plain mj_step loop over the batch.
    batch = [mujoco.MjData(m) for _ in range(worlds)]
    for d, u in zip(batch, targets):
        d.ctrl[:] = u

    def run_loop(count):
        for _ in range(count):
            for d in batch:
                mujoco.mj_step(m, d, PHYS_PER_CONTROL)

    loop1 = worlds * rate(run_loop, seconds)
    return {"rollout_2threads": rollout2, "mj_step_1thread": loop1}


# ---------------------------------------------------------------------------------------------- report
def metadata(args) -> dict:
    import mujoco
    import newton
    import torch
    import warp as wp

    from modsnake_warp.bench.timing import cpu_name

    cpu = cpu_name()
    return {
        "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "cpu": cpu,
        "python": platform.python_version(),
        "versions": {"warp": wp.__version__, "newton": newton.__version__, "mujoco": mujoco.__version__,
                     "torch": torch.__version__},
        "command": shlex.join([sys.executable, *sys.argv]),
        "seconds_per_point": args.seconds,
        "plain_mujoco_physics_steps_per_control_step": PHYS_PER_CONTROL,
    }


def print_table(rows: list[dict], solvers: list[str], markdown: bool) -> None:
    label = {"featherstone": "featherstone", "mujoco": "mujoco(newton)"}
    head = ["worlds", *(f"{label[s]} steps/s" for s in solvers), "plain MuJoCo rollout 2 thr",
            "plain mj_step 1 thr", *(f"{label[s]} / plain" for s in solvers)]
    body = []
    for r in rows:
        plain = r["plain"]["rollout_2threads"]
        body.append([str(r["worlds"]), *(f"{r[s]:,.0f}" for s in solvers), f"{plain:,.0f}",
                     f"{r['plain']['mj_step_1thread']:,.0f}", *(f"{r[s] / plain:.3f}" for s in solvers)])
    if markdown:
        print("| " + " | ".join(head) + " |")
        print("|" + "|".join("---:" for _ in head) + "|")
        for b in body:
            print("| " + " | ".join(b) + " |")
    else:
        w = [max(len(h), *(len(b[i]) for b in body)) for i, h in enumerate(head)]
        print("  ".join(h.rjust(w[i]) for i, h in enumerate(head)))
        for b in body:
            print("  ".join(c.rjust(w[i]) for i, c in enumerate(b)))


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    p.add_argument("--worlds", type=int, nargs="+", default=[1, 16, 64, 256, 1024])
    p.add_argument("--solvers", nargs="+", choices=["featherstone", "mujoco"], default=["featherstone", "mujoco"])
    p.add_argument("--seconds", type=float, default=3.0, help="timed seconds per measurement (default 3)")
    p.add_argument("--json", metavar="FILE", help="write raw numbers and metadata to FILE")
    # The snake of the documented table (docs §1); Featherstone goes NaN on the servo snake of 2+ folds.
    p.add_argument("--snake", choices=["inertia_armature", "servo"], default="inertia_armature")
    p.add_argument("--markdown", action="store_true", help="print the table as markdown")
    args = p.parse_args(argv)

    import torch
    import warp as wp

    from modsnake_warp.spec import SnakeSpec

    torch.set_num_threads(1)
    wp.config.quiet = True  # Warp < 1.19; ignored by 1.19, where log_level replaces it
    wp.config.log_level = getattr(wp, "LOG_WARNING", 30)
    spec = SnakeSpec.variant(args.snake)
    rows = []
    for worlds in args.worlds:
        targets = random_targets(spec, worlds)
        row = {"worlds": worlds}
        for solver in args.solvers:
            print(f"[bench] {solver} W={worlds} ...", file=sys.stderr, flush=True)
            row[solver] = bench_newton(spec, solver, worlds, targets, args.seconds)
        print(f"[bench] plain MuJoCo W={worlds} ...", file=sys.stderr, flush=True)
        row["plain"] = bench_plain_mujoco(spec, worlds, targets, args.seconds)
        rows.append(row)

    print_table(rows, args.solvers, args.markdown)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"meta": metadata(args), "spec": spec.to_dict(), "unit": "env control steps / s",
                       "results": rows}, f, indent=2)
        print(f"[bench] wrote {args.json}", file=sys.stderr)


if __name__ == "__main__":
    main()
