"""The raw sim on several CPU processes at once: each steps its share of the worlds over one common window.

Warp runs each CPU kernel on one thread, so a Sim uses one core; plain MuJoCo's ``rollout`` uses every core. To
compare the two on equal hardware, ``split_sim_run`` spawns one process per core (Warp and Newton do not survive
a fork), each with a Sim of its slice of the worlds and that slice's rows of the same random targets; the
processes start their timed window together (a barrier) and the rate is all their steps over the longest
window. With ``steps`` instead of ``seconds`` every process runs that many control steps and sends its final
joint angles back, so the split can be checked against one Sim of all the worlds.
"""

from __future__ import annotations

import queue as queue_mod
import time
import traceback

import numpy as np

from ..validate import ConfigError

START_TIMEOUT_S = 600.0  # a worker's build + Warp compile (cold: ~40 s a module on this CPU)


def _worker(rank: int, spec_dict: dict, targets: np.ndarray, seconds: float | None, steps: int | None,
            barrier, queue) -> None:
    try:
        import torch

        from ..runtime import quiet_runtime
        from ..sim import Sim
        from ..spec import SnakeSpec
        from .timing import WARMUP

        quiet_runtime()
        spec = SnakeSpec.from_dict(spec_dict)
        sim = Sim(spec, targets.shape[0], "cpu")
        sim.command.copy_(torch.as_tensor(targets, dtype=sim.command.dtype))
        if seconds is not None:
            for _ in range(WARMUP):  # graph capture and caches before the window
                sim.step()
        barrier.wait(timeout=START_TIMEOUT_S)
        t0 = time.perf_counter()
        count = 0
        if steps is not None:
            for _ in range(steps):
                sim.step()
            count = steps
        else:
            window = float(seconds or 0.0)
            while time.perf_counter() - t0 < window:
                sim.step()
                count += 1
        elapsed = time.perf_counter() - t0
        q = sim.joint_q.detach().cpu().numpy().copy() if steps is not None else None
        queue.put((rank, None, count, elapsed, q))
    except Exception:  # noqa: BLE001 - the parent reports it in one line and stops the others
        queue.put((rank, traceback.format_exc().strip().splitlines()[-1], 0, 0.0, None))
        barrier.abort()


def split_sim_run(spec, worlds: int, processes: int, *, seconds: float | None = None, steps: int | None = None,
                  seed: int = 0) -> dict:
    """Step ``worlds`` worlds of ``spec`` (CPU) split over ``processes`` spawned processes, all at once, with fixed
    random targets (``random_targets(spec, worlds, seed)``, each process its rows). Give ``seconds`` (a timed
    window) or ``steps`` (a fixed count). Returns ``control_steps_per_s`` (env control steps/s of all worlds:
    their steps over the longest window), ``processes``, ``worlds`` and, with ``steps``, ``joint_q`` [worlds, D]
    after them."""
    import torch.multiprocessing as mp

    from ..envs.multiproc import split_worlds
    from .mujoco_ref import random_targets

    if (seconds is None) == (steps is None):
        raise ValueError("split_sim_run: give one of seconds or steps")
    if not 1 <= processes <= worlds:
        raise ConfigError(f"--processes: got {processes} for {worlds} worlds, allowed: 1..{worlds}")
    targets = random_targets(spec, worlds, seed)
    slices = split_worlds(worlds, processes)
    ctx = mp.get_context("spawn")
    barrier, queue = ctx.Barrier(processes), ctx.Queue()
    procs = []
    for rank, (first, count) in enumerate(slices):
        p = ctx.Process(target=_worker, args=(rank, spec.to_dict(), targets[first:first + count], seconds, steps,
                                              barrier, queue), daemon=True)
        p.start()
        procs.append(p)
    results = {}
    deadline = time.monotonic() + START_TIMEOUT_S + (seconds or 0) + 60
    try:
        while len(results) < processes:
            try:
                rank, err, count, elapsed, q = queue.get(timeout=1.0)
            except queue_mod.Empty:
                dead = [r for r, p in enumerate(procs) if r not in results and p.exitcode is not None]
                if dead:  # its result may still be in the pipe: one last wait before calling it lost
                    try:
                        rank, err, count, elapsed, q = queue.get(timeout=5.0)
                    except queue_mod.Empty:
                        raise RuntimeError(f"split_sim_run: worker {dead[0]} exited with code "
                                           f"{procs[dead[0]].exitcode} before it reported") from None
                elif time.monotonic() > deadline:
                    raise RuntimeError("split_sim_run: the workers did not report in time") from None
                else:
                    continue
            if err is not None:
                raise RuntimeError(f"split_sim_run: worker {rank} failed: {err}")
            results[rank] = (count, elapsed, q)
    finally:
        for p in procs:
            p.join(timeout=10)
            if p.is_alive():
                p.terminate()
    total = sum(results[r][0] * slices[r][1] for r in range(processes))
    out = {"worlds": worlds, "processes": processes,
           "control_steps_per_s": total / max(results[r][1] for r in range(processes))}
    if steps is not None:
        out["joint_q"] = np.concatenate([results[r][2] for r in range(processes)], axis=0)
    return out
