"""Throughput of the raw sim, the three envs and the two PPO presets; the fold kernels against torch."""

from __future__ import annotations

import time

import torch

from ..envs.config import ReuseConfig
from ..envs.stages import STAGES, build_env, random_local_policy
from ..validate import ConfigError
from .timing import rate

#: What `modsnake bench --envs` can time: the raw sim, and each stage's env that has a bench name.
ENV_KINDS = ("sim", *(e.bench_kind for e in STAGES.values() if e.bench_kind))
#: The training stage whose env each benchmarked kind is (from the stage table).
STAGE_OF = {e.bench_kind: name for name, e in STAGES.items() if e.bench_kind}


def make_bench_env(kind: str, spec, worlds: int, device: str, local=None, processes: int = 1):
    """The object ``kind`` benchmarks: a Sim (with random fixed targets) or an env with default configs; with
    ``processes`` > 1 (CPU, envs only) the env's worlds split over that many worker processes."""
    from ..sim import Sim
    from .mujoco_ref import random_targets

    if processes > 1 and kind not in STAGE_OF:
        raise ConfigError(f"bench: --processes applies to {sorted(STAGE_OF)}, not {kind!r}")
    if kind == "sim":
        sim = Sim(spec, worlds, device)
        sim.command.copy_(torch.as_tensor(random_targets(spec, worlds), dtype=sim.command.dtype))
        return sim
    if kind not in STAGE_OF:
        raise ConfigError(f"bench env: got {kind!r}, allowed: {ENV_KINDS}")
    entry = STAGES[STAGE_OF[kind]]
    stage_spec = entry.spec_of(spec)
    # every env with its default task; build_env reads "reuse" as a saved run's, so resolve the defaults here (the
    # ik_local anchor since 2026-12-17: its plan kernel runs every control step, so ReuseEnv figures measured
    # before then, with the elbow anchor, are not of today's default)
    defaults = {"reach": {}, "reuse": ReuseConfig().to_dict()}
    if processes > 1:
        from ..envs.multiproc import EnvFactory, ProcessVecEnv

        factory = EnvFactory(entry.name, stage_spec.to_dict(), defaults, 0, random_local=entry.needs_local)
        return ProcessVecEnv(factory, worlds, processes)
    if entry.needs_local:
        local = local or random_local_policy(spec, device)
    return build_env(entry.name, stage_spec, defaults, worlds, device, 0, local)


def env_rate(obj, seconds: float, sync) -> float:
    """Env control steps/s (all worlds) of a Sim's ``step()`` or an env's ``step(actions)`` with fixed random
    actions in [-1, 1] (a trained policy is not timed; ReuseEnv's frozen local policy is)."""
    if not hasattr(obj, "num_actions"):  # a Sim
        def run(count):
            for _ in range(count):
                obj.step()

        return obj.num_worlds * rate(run, seconds, sync)
    g = torch.Generator().manual_seed(0)
    act = (2 * torch.rand(obj.num_envs, obj.num_actions, generator=g) - 1).to(obj.device)

    def run(count):
        for _ in range(count):
            obj.step(act)

    return obj.num_envs * getattr(obj, "control_steps_per_step", 1) * rate(run, seconds, sync)


def fold_kernels_vs_torch(spec, worlds: int, device: str, seconds: float, sync) -> dict:
    """Per-call time of our fold kernels (fold frames + fold observations, two launches) against the torch
    implementation on the same data, and the largest difference between their observations."""
    import warp as wp

    from ..kernels.fold_frames import launch_eval_fold_frames
    from ..kernels.observations import fold_obs_dim, launch_compute_fold_observations
    from ..sim import Sim
    from .fold_torch import fold_observations_torch
    from .mujoco_ref import random_targets

    sim = Sim(spec, worlds, device)
    sim.command.copy_(torch.as_tensor(random_targets(spec, worlds), dtype=sim.command.dtype))
    for _ in range(10):  # bent poses, moving joints
        sim.step()
    W, n, k, wd = worlds, spec.n, spec.k, sim.device
    g = torch.Generator().manual_seed(1)
    goal = (torch.rand(W, n, 3, generator=g) - 0.5).to(sim.joint_q.device)
    action = (torch.rand(W * n * k, generator=g) - 0.5).to(sim.joint_q.device)
    goal_wp, action_wp = wp.from_torch(goal.contiguous(), dtype=wp.vec3), wp.from_torch(action)
    obs = wp.zeros((W * n, fold_obs_dim(k)), dtype=float, device=wd)
    tip = wp.zeros((W, n), dtype=wp.vec3, device=wd)
    dist = wp.zeros((W, n), dtype=float, device=wd)
    s = sim.state_0

    def kernels(count):
        for _ in range(count):
            launch_eval_fold_frames(body_q=s.body_q, joint_X_p=sim.model.joint_X_p, k=k, link_length=spec.link_length,
                                    fold_base=sim.fold_base_wp, fold_tip=sim.fold_tip_wp, device=wd)
            launch_compute_fold_observations(
                fold_base=sim.fold_base_wp, fold_tip=sim.fold_tip_wp, joint_q=s.joint_q, joint_qd=s.joint_qd,
                goal_in_base=goal_wp, action=action_wp, k=k, qd_scale=0.1, err_scale=0.03, obs=obs,
                tip_in_base=tip, dist=dist, device=wd)

    body_q = wp.to_torch(s.body_q)
    mount = wp.to_torch(sim.model.joint_X_p).view(W, n * k, 7)[:, 0]
    jq, jqd = wp.to_torch(s.joint_q), wp.to_torch(s.joint_qd)
    out = {}

    def torch_impl(count):
        for _ in range(count):
            out["obs"], out["dist"] = fold_observations_torch(body_q, mount, jq, jqd, goal, action, n, k,
                                                              spec.link_length, 0.1, 0.03)

    with torch.inference_mode():
        kernel_per_s = rate(kernels, seconds, sync)
        torch_per_s = rate(torch_impl, seconds, sync)
    diff = float((wp.to_torch(obs) - out["obs"]).abs().max())
    return {"worlds": worlds, "rows": W * n, "kernel_us": 1e6 / kernel_per_s, "torch_us": 1e6 / torch_per_s,
            "torch_over_kernel": kernel_per_s / torch_per_s, "max_abs_diff": diff}


def training_rate(stage: str, device: str, iterations: int = 3, local=None) -> dict:
    """Env steps/s of ``stage``'s PPO preset ("local" or "global") including the PPO update, over
    ``iterations`` iterations after one warm-up iteration; with the collect / learn split."""
    from ..spec import SnakeSpec
    from ..train.driver import make_env, resolve_preset, stage_spec
    from ..train.ppo import PPOTrainer

    preset = resolve_preset(stage, {}, device=device)  # the device's preset (layer 1's on_device tier on a GPU)
    spec = stage_spec(stage, preset)
    config = {"reach": preset["reach"], "reuse": preset.get("reuse", {})}  # resolve_preset filled it in
    if STAGES[stage].needs_local:
        local = local or random_local_policy(SnakeSpec.from_dict(preset["spec"]), device)
    env = make_env(stage, spec, config, preset["num_envs"], device, 0, local)
    trainer = PPOTrainer(env, preset["runner"], log_dir=None, device=device)
    trainer.learn(1)
    split = {"collect_s": 0.0, "learn_s": 0.0}

    def on_iteration(_tr, info):
        split["collect_s"] += info["collect_s"]
        split["learn_s"] += info["learn_s"]

    t0 = time.perf_counter()
    trainer.learn(iterations, on_iteration)
    wall = time.perf_counter() - t0
    steps = iterations * trainer.steps_per_iteration
    return {"stage": stage, "num_envs": preset["num_envs"], "env_steps_per_s": steps / wall,
            "collect_fraction": split["collect_s"] / wall, "learn_fraction": split["learn_s"] / wall,
            "iterations": iterations}
