"""Stage drivers behind `modsnake train`: build env + trainer from a preset, train with progress, evaluate on
held-out goals, and write the output directory (checkpoint, TorchScript policy, spec, config, metrics)."""

from __future__ import annotations

import os
import sys
import time

import torch

from .envs import LocalReachEnv, ReachConfig
from .evaluate import HELD_OUT_SEED, run_episodes
from .policy_io import write_json
from .spec import SnakeSpec
from .validate import ConfigError


def _fmt_time(s: float) -> str:
    s = int(round(s))
    return f"{s // 60}m{s % 60:02d}s" if s >= 60 else f"{s}s"


def _fmt_steps(n: int) -> str:
    return f"{n / 1e6:.2f}M" if n >= 1e6 else f"{n / 1e3:.0f}k"


def resolve_preset(stage: str, overrides: dict | None, seed=None, num_envs=None, iterations=None) -> dict:
    """The stage's preset with ``overrides`` and the CLI's flags applied, validated."""
    from modsnake_warp.train.presets import check_counts, load_preset, merge

    preset = merge(load_preset(stage), overrides or {})
    for key, value in (("seed", seed), ("num_envs", num_envs), ("iterations", iterations)):
        if value is not None:
            preset[key] = value
    check_counts(preset)
    return preset


def steps_to(history: list, rate: float):
    """First evaluation in ``history`` at or above ``rate``: its (env_steps, wall_s), or (None, None)."""
    for h in history:
        if h["success_rate"] >= rate:
            return h["env_steps"], h["wall_s"]
    return None, None


def train_local(out: str, *, device: str = "cpu", overrides: dict | None = None, seed=None, num_envs=None,
                iterations=None, resume: bool = False, quiet: bool = False) -> dict:
    """Train layer 1 (one grounded fold) into ``out``; returns the metrics written to ``out/metrics.json``."""
    from modsnake_warp.train.ppo import PPOTrainer

    preset = resolve_preset("local", overrides, seed, num_envs, iterations)
    spec = SnakeSpec.from_dict({**preset["spec"], "n": 1})
    reach = ReachConfig.from_dict(preset["reach"])
    say = (lambda *a: None) if quiet else (lambda *a: print(*a, flush=True))
    ckpt = os.path.join(out, "model.pt")
    if resume and not os.path.isfile(ckpt):
        raise ConfigError(f"--resume: no checkpoint at {ckpt}, allowed: a directory of an earlier 'modsnake train'")
    try:
        os.makedirs(out, exist_ok=True)
    except OSError as e:
        raise ConfigError(f"--out: cannot create {out} ({e.strerror})") from None

    torch.manual_seed(preset["seed"])
    t_start = time.time()
    env = LocalReachEnv(spec, reach, preset["num_envs"], device, seed=preset["seed"])
    eval_env = LocalReachEnv(spec, reach, preset["eval_episodes"], device, seed=HELD_OUT_SEED)
    trainer = PPOTrainer(env, preset["runner"], log_dir=os.path.join(out, "tb"), device=device)
    if resume:
        trainer.load(ckpt)
        say(f"[local] resumed {ckpt} at iteration {trainer.state.iteration}, {_fmt_steps(trainer.state.env_steps)} steps")
    config = {"stage": "local", "preset": preset, "reach": reach.to_dict(), "device": device}
    write_json(os.path.join(out, "spec.json"), spec.to_dict())
    write_json(os.path.join(out, "config.json"), config)
    say(f"[local] k={spec.k} fold, {preset['num_envs']} worlds on {device} ({env.sim.solver_name}), "
        f"{preset['iterations']} iterations x {trainer.steps_per_iteration} steps; held-out: "
        f"{preset['eval_episodes']} goals; writing {out}")

    start_it = trainer.state.iteration
    end_it = start_it + preset["iterations"]
    eval_every = preset["eval_every"]

    def evaluate(tr):
        policy = tr.policy()
        res = run_episodes(eval_env, lambda obs: policy(obs))
        entry = {"iteration": tr.state.iteration, "env_steps": tr.state.env_steps, "wall_s": round(tr.state.wall_s, 2),
                 "success_rate": res["success_rate"], "mean_final_distance_m": res["mean_final_distance_m"]}
        tr.state.history.append(entry)
        return res

    def on_iteration(tr, info):
        it = info["iteration"]
        held = ""
        if (eval_every and it % eval_every == 0) or it == end_it:
            held = f"  held-out {100 * evaluate(tr)['success_rate']:5.1f}%"
        if it % preset["runner"]["save_interval"] == 0:
            tr.save(ckpt)
        done = it - start_it
        rate = info["env_steps"] / max(info["wall_s"], 1e-9)
        eta = (info["wall_s"] - wall0) / done * (end_it - it)
        train = "  n/a " if info["train_success"] is None else f"{100 * info['train_success']:5.1f}%"
        if held or done == 1 or it % 10 == 0:
            say(f"[local] it {it:4d}/{end_it}  steps {_fmt_steps(info['env_steps']):>6}  train-success {train}"
                f"{held}  reward {info['mean_reward']:+.3f}  {rate / 1e3:.1f}k steps/s  ETA {_fmt_time(eta)}")

    wall0 = trainer.state.wall_s
    try:
        trainer.learn(preset["iterations"], on_iteration)
    except KeyboardInterrupt:
        trainer.save(ckpt)
        say(f"[local] interrupted at iteration {trainer.state.iteration}; checkpoint saved to {ckpt} (--resume)")
        sys.exit(130)
    trainer.save(ckpt)
    trainer.runner.export_policy_to_jit(out, "policy.pt")
    final = run_episodes(eval_env, lambda obs: trainer.policy()(obs))
    st = trainer.state
    s90, t90 = steps_to(st.history, 0.9)
    metrics = {
        "stage": "local",
        "success_rate": final["success_rate"],
        "mean_final_distance_m": final["mean_final_distance_m"],
        "median_final_distance_m": final["median_final_distance_m"],
        "eval_episodes": final["episodes"],
        "env_steps": st.env_steps,
        "iterations": st.iteration,
        "train_wall_s": round(st.wall_s, 2),
        "total_wall_s": round(time.time() - t_start, 2),
        "env_steps_to_90": s90,
        "train_wall_s_to_90": t90,
        "history": st.history,
        "device": device,
        "seed": preset["seed"],
    }
    write_json(os.path.join(out, "metrics.json"), metrics)
    say(f"[local] done: held-out success {100 * final['success_rate']:.1f}% "
        f"(median final distance {1e3 * final['median_final_distance_m']:.1f} mm) after "
        f"{_fmt_steps(st.env_steps)} steps, {_fmt_time(st.wall_s)} training; policy in {out}/policy.pt")
    return metrics
