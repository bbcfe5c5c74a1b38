"""Stage drivers behind `modsnake train`: build env + trainer from a preset, train with progress, evaluate on
held-out goals, and write the output directory (checkpoint, TorchScript policy, spec, config, metrics)."""

from __future__ import annotations

import os
import shutil
import sys
import time

import torch

from .envs import FlatEnv, LocalReachEnv, ReachConfig, ReuseConfig, ReuseEnv
from .evaluate import HELD_OUT_SEED, VALIDATION_SEED, run_episodes
from .policy_io import load_policy_dir, write_json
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


def stage_spec(stage: str, preset: dict) -> SnakeSpec:
    """The snake a stage trains on: one grounded fold for "local", the n-fold snake otherwise."""
    spec = SnakeSpec.from_dict(preset["spec"])
    return spec.fold() if stage == "local" else spec


def make_env(stage: str, spec: SnakeSpec, config: dict, num_envs: int, device: str, seed: int, local=None,
             held_out: bool = False, processes: int = 1):
    """The training (or, with ``held_out``, evaluation: no curricula) env of ``stage`` from its resolved config;
    with ``processes`` > 1 its worlds are split over that many CPU worker processes (a ProcessVecEnv)."""
    if processes > 1:
        from .envs.multiproc import EnvFactory, ProcessVecEnv

        if device != "cpu":
            raise ConfigError(f"preset.processes: got {processes} on {device}, allowed: 1 off the CPU (one process "
                              "drives a GPU)")
        if local is not None and not os.path.isdir(getattr(local, "path", "")):
            raise ConfigError("preset.processes: the worker processes load the local policy from its directory; "
                              "allowed: 1 for a local policy that has none")
        factory = EnvFactory(stage, spec.to_dict(), config, seed, local_dir=local.path if local is not None else None)
        return ProcessVecEnv(factory, num_envs, processes)
    reach = ReachConfig.from_dict(config["reach"])
    if held_out:
        reach = reach.held_out()
    if stage == "local":
        return LocalReachEnv(spec, reach, num_envs, device, seed=seed)
    if stage == "global":
        return ReuseEnv(spec, local, reach, ReuseConfig.from_dict(config["reuse"]), num_envs, device, seed=seed)
    if stage in ("flat", "a3c"):  # both baselines act on all joints of the same task
        return FlatEnv(spec, reach, num_envs, device, seed=seed)
    raise ConfigError(f"stage: got {stage!r}, allowed: ('local', 'global', 'flat', 'a3c')")


#: Seed offset of each torchrun rank's worlds (rank 0 keeps the preset's seed): distinct goal streams per rank.
RANK_SEED_STRIDE = 104_729

#: Stages whose policy acts on the whole n-fold snake: it fits only the n it was trained for.
WHOLE_SNAKE_STAGES = ("global", "flat", "a3c")


def policy_env(pol, spec: SnakeSpec, num_envs: int, device: str, seed: int, n_flag: str | None = None):
    """The env a trained policy directory ``pol`` runs in on ``spec``: its stage's task without training
    curricula, after checking that the snake fits the policy (``n_flag`` names the CLI flag that set n, if
    any). A global directory's frozen local policy is loaded from ``DIR/local``."""
    pol.check_fold_matches(spec)
    if pol.stage in WHOLE_SNAKE_STAGES and spec.n != pol.spec.n:
        prefix = f"{n_flag}: got {spec.n} -> " if n_flag else ""
        raise ConfigError(f"{prefix}policy {pol.path}: SnakeSpec.n is {spec.n} here but the policy was trained for "
                          f"n={pol.spec.n}; allowed: {pol.spec.n} (train a policy per n)")
    local = load_policy_dir(os.path.join(pol.path, "local"), device) if pol.stage == "global" else None
    return make_env(pol.stage, spec, pol.config, num_envs, device, seed, local, held_out=True)


def train_stage(stage: str, out: str, *, device: str = "cpu", overrides: dict | None = None, seed=None,
                num_envs=None, iterations=None, resume: bool = False, local_dir: str | None = None,
                quiet: bool = False, curve=None) -> dict:
    """Train ``stage`` ("local": layer 1; "global": layer 2 over the frozen policy in ``local_dir``) into
    ``out``; returns the metrics also written to ``out/metrics.json``.

    With a :class:`~modsnake_warp.curves.Curve`, the policy is also judged on held-out goals at the curve's
    env-step intervals (on this stage's own task unless the curve brings its own ``evaluate``); its points and
    reward trend go into the metrics as ``curve`` and ``reward_trend``.

    Under ``torchrun`` (WORLD_SIZE > 1) every rank steps its own worlds (its own goal seed; on CUDA its own GPU,
    cuda:LOCAL_RANK) and PPO averages the gradients over ranks; only rank 0 evaluates, prints and writes."""
    from modsnake_warp.train.ppo import PPOTrainer, dist_ranks

    rank, local_rank, world = dist_ranks()
    main = rank == 0
    if world > 1 and str(device).startswith("cuda"):
        device = f"cuda:{local_rank}"  # one GPU per rank

    preset = resolve_preset(stage, overrides, seed, num_envs, iterations)
    spec = stage_spec(stage, preset)
    reach = ReachConfig.from_dict(preset["reach"])
    config = {"stage": stage, "preset": preset, "reach": reach.to_dict(), "device": device}
    local = None
    if stage == "global":
        if local_dir is None:
            raise ConfigError("--local: missing, allowed: a directory written by 'modsnake train local'")
        local = load_policy_dir(local_dir, device)
        if local.stage != "local":
            raise ConfigError(f"--local: {local_dir} holds a {local.stage!r} policy, allowed: a 'local' one")
        config["reuse"] = ReuseConfig.from_dict(preset["reuse"]).to_dict()
    say = (lambda *a: None) if quiet or not main else (lambda *a: print(*a, flush=True))
    tag = f"[{stage}]"
    ckpt = os.path.join(out, "model.pt")
    best_ckpt = os.path.join(out, "model_best.pt")
    if resume and not os.path.isfile(ckpt):
        raise ConfigError(f"--resume: no checkpoint at {ckpt}, allowed: a directory of an earlier 'modsnake train'")
    try:
        os.makedirs(out, exist_ok=True)
    except OSError as e:
        raise ConfigError(f"--out: cannot create {out} ({e.strerror})") from None

    torch.manual_seed(preset["seed"])
    t_start = time.time()
    env = make_env(stage, spec, config, preset["num_envs"], device, preset["seed"] + RANK_SEED_STRIDE * rank, local,
                   processes=preset["processes"])
    eval_env = make_env(stage, spec, config, preset["eval_episodes"], device, VALIDATION_SEED, local,
                        held_out=True) if main else None
    trainer = PPOTrainer(env, preset["runner"], log_dir=os.path.join(out, "tb") if main else None, device=device)
    if resume:
        trainer.load(ckpt)
        say(f"{tag} resumed {ckpt} at iteration {trainer.state.iteration}, {_fmt_steps(trainer.state.env_steps)} steps")
    if local is not None and main:  # the global policy directory carries its frozen local policy: self-contained
        os.makedirs(os.path.join(out, "local"), exist_ok=True)
        for name in ("policy.pt", "spec.json", "config.json", "metrics.json"):
            src = os.path.join(local_dir, name)
            if os.path.isfile(src) and os.path.abspath(src) != os.path.abspath(os.path.join(out, "local", name)):
                shutil.copyfile(src, os.path.join(out, "local", name))
        config["local_steps"] = _local_steps(local_dir)
    if main:
        write_json(os.path.join(out, "spec.json"), spec.to_dict())
        write_json(os.path.join(out, "config.json"), config)
    what = {"local": f"k={spec.k} fold", "global": f"{spec.n}x{spec.k} snake over the frozen local policy",
            "flat": f"{spec.n}x{spec.k} snake, one flat policy on all {spec.dof} joints"}[stage]
    procs = f" in {preset['processes']} processes" if preset["processes"] > 1 else ""
    solver = getattr(env, "solver_name", None) or env.sim.solver_name
    ranks = f" x {world} ranks" if world > 1 else ""
    say(f"{tag} {what}, {preset['num_envs']} worlds{procs}{ranks} on {device} ({solver}), {preset['iterations']} "
        f"iterations x {trainer.steps_per_iteration} steps; {preset['eval_episodes']} validation goals while training, "
        f"{preset['eval_episodes']} held-out at the end; writing {out}")

    start_it = trainer.state.iteration
    end_it = start_it + preset["iterations"]
    eval_every = preset["eval_every"]

    def evaluate(tr):
        policy = tr.policy()
        res = run_episodes(eval_env, lambda obs: policy(obs))
        entry = {"iteration": tr.state.iteration, "env_steps": tr.state.env_steps, "wall_s": round(tr.state.wall_s, 2),
                 "success_rate": res["success_rate"], "mean_final_distance_m": res["mean_final_distance_m"]}
        best = max((h["success_rate"] for h in tr.state.history), default=-1.0)
        tr.state.history.append(entry)
        if preset["keep_best"] and res["success_rate"] > best:
            tr.save(best_ckpt)  # PPO can collapse late (measured on layer 2): keep the best validated policy
        return res

    last_train = [None]

    def on_iteration(tr, info):
        it = info["iteration"]
        if not main:
            return
        if curve is not None:
            curve.after_iteration(tr.policy(), info, last=it == end_it)
        held = ""
        if (eval_every and it % eval_every == 0) or it == end_it:
            held = f"  validation {100 * evaluate(tr)['success_rate']:5.1f}%"
        if it % preset["runner"]["save_interval"] == 0:
            tr.save(ckpt)
        if info["train_success"] is not None:
            last_train[0] = info["train_success"]
        done = it - start_it
        rate = info["env_steps"] / max(info["wall_s"], 1e-9)
        eta = (info["wall_s"] - wall0) / done * (end_it - it)
        train = "  n/a " if last_train[0] is None else f"{100 * last_train[0]:5.1f}%"
        if held or done == 1 or it % 10 == 0:
            say(f"{tag} it {it:4d}/{end_it}  steps {_fmt_steps(info['env_steps']):>6}  train-success {train}"
                f"{held}  reward {info['mean_reward']:+.3f}  {rate / 1e3:.1f}k steps/s  ETA {_fmt_time(eta)}")

    if curve is not None and main:
        if curve.evaluate is None:
            curve_env = make_env(stage, spec, config, curve.episodes, device, HELD_OUT_SEED, local, held_out=True)
            curve.evaluate = lambda pol: run_episodes(curve_env, lambda obs: pol(obs))
        curve.start(trainer.policy(), trainer.state.wall_s)
    wall0 = trainer.state.wall_s
    try:
        trainer.learn(preset["iterations"], on_iteration)
    except KeyboardInterrupt:
        if main:
            trainer.save(ckpt)
        say(f"{tag} interrupted at iteration {trainer.state.iteration}; checkpoint saved to {ckpt} (--resume)")
        sys.exit(130)
    if hasattr(env, "close"):
        env.close()  # worker processes of a ProcessVecEnv
    st = trainer.state
    if not main:
        return {"stage": stage, "rank": rank, "world_size": world, "env_steps": st.env_steps,
                "iterations": st.iteration}
    trainer.save(ckpt)
    selected = st.iteration
    if preset["keep_best"] and os.path.isfile(best_ckpt) and st.history:
        best = max(st.history, key=lambda h: h["success_rate"])
        if best["iteration"] != st.iteration:
            trainer.load(best_ckpt)  # the exported policy is the best validated one; model.pt stays the last
            trainer.state = st
        selected = best["iteration"]
    trainer.runner.export_policy_to_jit(out, "policy.pt")
    test_env = make_env(stage, spec, config, preset["eval_episodes"], device, HELD_OUT_SEED, local, held_out=True)
    final = run_episodes(test_env, lambda obs: trainer.policy()(obs))
    s90, t90 = steps_to(st.history, 0.9)
    metrics = {
        "stage": stage,
        "success_rate": final["success_rate"],
        "mean_final_distance_m": final["mean_final_distance_m"],
        "median_final_distance_m": final["median_final_distance_m"],
        "eval_episodes": final["episodes"],
        "env_steps": st.env_steps,
        "iterations": st.iteration,
        "train_wall_s": round(st.wall_s, 2),
        "total_wall_s": round(time.time() - t_start, 2),
        "selected_iteration": selected,
        "env_steps_to_90": s90,  # first validation evaluation at >= 90 %
        "train_wall_s_to_90": t90,
        "history": st.history,
        "device": device,
        "seed": preset["seed"],
        "world_size": world,  # torchrun ranks (env_steps counts every rank's worlds)
    }
    if stage == "global":
        metrics["local_env_steps"] = config["local_steps"]
    if curve is not None:
        metrics["curve"], metrics["reward_trend"] = curve.points, curve.rewards
    write_json(os.path.join(out, "metrics.json"), metrics)
    say(f"{tag} done: held-out success {100 * final['success_rate']:.1f}% (policy of iteration {selected}) "
        f"(median final distance {1e3 * final['median_final_distance_m']:.1f} mm) after "
        f"{_fmt_steps(st.env_steps)} steps, {_fmt_time(st.wall_s)} training; policy in {out}/policy.pt")
    return metrics


def _local_steps(local_dir: str):
    """Env steps the local policy took to train (they count in the reuse method's budget), if recorded."""
    import json

    try:
        with open(os.path.join(local_dir, "metrics.json")) as f:
            return json.load(f).get("env_steps")
    except (OSError, ValueError):
        return None


def train_local(out: str, **kwargs) -> dict:
    """Train layer 1 (one grounded fold) into ``out`` (see :func:`train_stage`)."""
    return train_stage("local", out, **kwargs)


def train_global(out: str, local_dir: str, **kwargs) -> dict:
    """Train layer 2 over the frozen local policy in ``local_dir`` into ``out`` (see :func:`train_stage`)."""
    return train_stage("global", out, local_dir=local_dir, **kwargs)


def train_a3c_stage(out: str, *, device: str = "cpu", overrides: dict | None = None, seed=None,
                    quiet: bool = False, curve=None) -> dict:
    """Train the A3C baseline (asynchronous workers on CPU) into ``out``: TorchScript actor, spec, config,
    metrics with the held-out success of the deterministic actor.

    With a :class:`~modsnake_warp.curves.Curve`, the shared actor is copied at the curve's env-step intervals
    while the workers run and each copy is judged on held-out goals afterwards (judging it during the run would
    take the workers' cores)."""
    import copy
    import dataclasses

    from modsnake_warp.train.a3c import A3CConfig, ActorCritic, train_a3c
    from modsnake_warp.train.presets import load_preset, merge
    from modsnake_warp.validate import from_dict as build

    if device != "cpu":
        raise ConfigError(f"--device: got {device!r}, allowed: 'cpu' (A3C workers share CPU tensors)")
    preset = merge(load_preset("a3c"), overrides or {})
    if seed is not None:
        preset["seed"] = seed
    cfg = build(A3CConfig, {**preset["a3c"], "seed": preset["seed"]}, "A3CConfig")
    spec = SnakeSpec.from_dict(preset["spec"])
    reach = ReachConfig.from_dict(preset["reach"])
    say = (lambda *a: None) if quiet else (lambda *a: print(*a, flush=True))
    try:
        os.makedirs(out, exist_ok=True)
    except OSError as e:
        raise ConfigError(f"--out: cannot create {out} ({e.strerror})") from None
    from .kernels.observations import global_obs_dim

    obs_dim, act_dim = global_obs_dim(spec.n, spec.k, spec.k), spec.dof  # FlatEnv's sizes, without building one
    say(f"[a3c] {spec.n}x{spec.k} snake, {cfg.workers} workers x {cfg.worlds_per_worker} worlds, "
        f"{cfg.total_env_steps} env steps; writing {out}")
    t0 = time.time()
    snapshots = []  # (env steps, wall s, actor state)
    progress = {"next_line": 0}

    def on_progress(model, env_steps, mean_reward):
        if curve is not None:
            if env_steps == 0 or curve.due(env_steps):
                snapshots.append((env_steps, time.time() - t0, copy.deepcopy(model.actor.state_dict())))
                curve.mark(env_steps)
            curve.add_reward(env_steps, mean_reward)
        if env_steps >= progress["next_line"]:
            progress["next_line"] += max(cfg.total_env_steps // 20, 1)
            rate = env_steps / max(time.time() - t0, 1e-9)
            rew = "" if mean_reward is None else f"  reward {mean_reward:+.3f}"
            say(f"[a3c] steps {_fmt_steps(env_steps):>6}/{_fmt_steps(cfg.total_env_steps)}{rew}  "
                f"{rate / 1e3:.1f}k steps/s")

    shared, updates, steps, adam_steps = train_a3c(cfg, spec.to_dict(), reach.to_dict(), obs_dim, act_dim,
                                                   on_progress=on_progress)
    wall = time.time() - t0
    actor = shared.actor.eval()
    if curve is not None:
        snapshots.append((steps, wall, copy.deepcopy(actor.state_dict())))
        judge = ActorCritic(obs_dim, act_dim, cfg.hidden, cfg.init_std).actor.eval()
        curve_env = FlatEnv(spec, reach.held_out(), curve.episodes, seed=HELD_OUT_SEED)
        for env_steps, at, state in snapshots:
            judge.load_state_dict(state)
            with torch.no_grad():
                res = run_episodes(curve_env, lambda obs: judge(obs["policy"]))
            curve.record(env_steps, res, at)
        rates = " ".join(f"{100 * p['success_rate']:.0f}%" for p in curve.points)
        say(f"[a3c] judged {len(snapshots)} snapshots on {curve.episodes} held-out goals: {rates}")
    traced = torch.jit.trace(actor, torch.zeros(1, obs_dim))
    traced.save(os.path.join(out, "policy.pt"))
    test_env = FlatEnv(spec, reach.held_out(), preset["eval_episodes"], seed=HELD_OUT_SEED)
    with torch.no_grad():
        final = run_episodes(test_env, lambda obs: actor(obs["policy"]))
    config = {"stage": "a3c", "preset": preset, "reach": reach.to_dict(), "a3c": dataclasses.asdict(cfg),
              "device": device}
    write_json(os.path.join(out, "spec.json"), spec.to_dict())
    write_json(os.path.join(out, "config.json"), config)
    metrics = {"stage": "a3c", "success_rate": final["success_rate"],
               "mean_final_distance_m": final["mean_final_distance_m"], "eval_episodes": final["episodes"],
               "env_steps": steps, "train_wall_s": round(wall, 2), "updates_per_worker": updates,
               "shared_adam_steps": adam_steps, "seed": preset["seed"]}
    if curve is not None:
        metrics["curve"], metrics["reward_trend"] = curve.points, curve.rewards
    write_json(os.path.join(out, "metrics.json"), metrics)
    say(f"[a3c] done: held-out success {100 * final['success_rate']:.1f}% after {_fmt_steps(steps)} steps, "
        f"{_fmt_time(wall)}; updates per worker {updates}; policy in {out}/policy.pt")
    return metrics
