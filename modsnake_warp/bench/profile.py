"""Where one env step's time goes: physics, our Warp kernels, the frozen local policy (torch), resets, and the
rest (torch bookkeeping and Python); and how many kernel launches it makes.

Each part is timed by wrapping the env's own functions with a device synchronisation on both sides (so the
profile itself costs a little time; its total is reported beside the unprofiled step time)."""

from __future__ import annotations

import contextlib
import sys
import time

import warp as wp

#: Module-level launch wrappers each env calls directly (patched in the env's module while profiling).
_ENV_LAUNCHES = ("launch_modulate_local_actions", "launch_apply_fold_actions", "launch_compute_reach_rewards",
                 "launch_compute_fold_observations", "launch_compute_global_observations")
#: Env methods that are nothing but our kernel launches.
_ENV_KERNEL_METHODS = ("_decode_theta", "_observe_local", "_observe_global", "_global_reward", "_observe")


@contextlib.contextmanager
def _count_launches(counter: dict):
    """Count wp.launch / wp.launch_tiled / wp.capture_launch calls made inside the block."""
    saved = {name: getattr(wp, name) for name in ("launch", "launch_tiled", "capture_launch")}

    def counting(name):
        def f(*a, **kw):
            counter[name] = counter.get(name, 0) + 1
            return saved[name](*a, **kw)

        return f

    for name in saved:
        setattr(wp, name, counting(name))
    try:
        yield counter
    finally:
        for name, fn in saved.items():
            setattr(wp, name, fn)


def physics_launches(sim) -> dict:
    """Kernel launches of one control step of ``sim`` run without its graph (solver substeps, target clip,
    gravity compensation, fold frames)."""
    counter: dict = {}
    with _count_launches(counter), wp.ScopedDevice(sim.device):
        sim._control_step()
    wp.synchronize_device(sim.device)
    return counter


def profile_env_step(env, steps: int, sync) -> dict:
    """Profile ``steps`` env steps (fixed random actions): mean milliseconds per env step by part, their
    fractions, launches per env step, and the unprofiled step time for comparison."""
    import torch

    g = torch.Generator().manual_seed(0)
    act = (2 * torch.rand(env.num_envs, env.num_actions, generator=g) - 1).to(env.device)
    for _ in range(3):
        env.step(act)
    sync()
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step(act)
    sync()
    plain_ms = 1e3 * (time.perf_counter() - t0) / steps

    parts = {"physics": 0.0, "our kernels": 0.0, "local policy (torch)": 0.0, "resets": 0.0}
    depth = [0]

    def timed(part, fn):
        def f(*a, **kw):
            if depth[0]:
                return fn(*a, **kw)
            depth[0] += 1
            sync()
            t = time.perf_counter()
            try:
                return fn(*a, **kw)
            finally:
                sync()
                parts[part] += time.perf_counter() - t
                depth[0] -= 1

        return f

    module = sys.modules[type(env).__module__]
    patched_module = {name: getattr(module, name) for name in _ENV_LAUNCHES if hasattr(module, name)}
    for name, fn in patched_module.items():
        setattr(module, name, timed("our kernels", fn))
    for name in _ENV_KERNEL_METHODS:
        if hasattr(env, name):
            setattr(env, name, timed("our kernels", getattr(env, name)))
    env.sim.step = timed("physics", env.sim.step)
    env._reset = timed("resets", env._reset)
    local = getattr(env, "local_policy", None)
    if local is not None:
        env.local_policy = timed("local policy (torch)", local)
    counter: dict = {}
    try:
        sync()
        t0 = time.perf_counter()
        with _count_launches(counter):
            for _ in range(steps):
                env.step(act)
        sync()
        total = time.perf_counter() - t0
    finally:
        for name, fn in patched_module.items():
            setattr(module, name, fn)
        for name in (*_ENV_KERNEL_METHODS, "_reset"):
            env.__dict__.pop(name, None)  # back to the class's method
        if local is not None:
            env.local_policy = local
        del env.sim.step
    parts["torch ops + Python (rest)"] = max(total - sum(parts.values()), 0.0)
    per_step = getattr(env, "control_steps_per_step", 1)
    return {
        "env": type(env).__name__, "worlds": env.num_envs, "control_steps_per_env_step": per_step,
        "profiled_ms_per_env_step": 1e3 * total / steps, "unprofiled_ms_per_env_step": plain_ms,
        "ms_per_env_step": {k: 1e3 * v / steps for k, v in parts.items()},
        "fraction": {k: v / total for k, v in parts.items()},
        "launches_per_env_step": {k: v / steps for k, v in counter.items()},
        "physics_launches_per_control_step_uncaptured": physics_launches(env.sim),
    }
