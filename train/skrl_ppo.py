"""skrl's PPO on our tasks through Gymnasium: the flat and reuse tasks as ``SnakeVectorEnv`` (modsnake_warp.envs.gym),
wrapped by skrl's own Gymnasium wrapper, trained by skrl's ``PPO`` agent and ``SequentialTrainer``; the
deterministic policy is then judged on held-out goals with the same episodes and success rule as every other
method (needs the ``ecosystem`` extra).

The settings mirror our rsl-rl presets where skrl has the same knob (rollouts per update, epochs, mini-batches,
learning rate with a KL-adaptive schedule, entropy, clip, GAE, observation normalisation, ELU MLPs of the
preset's widths, initial action std), so the comparison is of two implementations of one algorithm on one task.
"""

from __future__ import annotations

import logging
import math
import os
import time
import warnings

import torch
import torch.nn as nn

from modsnake_warp.validate import ConfigError


def _mlp(inp: int, hidden, out: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for h in hidden:
        layers += [nn.Linear(inp, h), nn.ELU()]
        inp = h
    layers.append(nn.Linear(inp, out))
    return nn.Sequential(*layers)


def _models(observation_space, action_space, device, hidden, init_std: float, value_space=None):
    """skrl's Gaussian policy and deterministic value model, ELU MLPs of ``hidden``; the value reads the
    observation, or with ``value_space`` the state (MAPPO's centralized critic, train/skrl_mappo.py)."""
    from skrl.models.torch import DeterministicMixin, GaussianMixin, Model

    n_obs, n_act = observation_space.shape[0], action_space.shape[0]
    n_val = n_obs if value_space is None else value_space.shape[0]
    key = "observations" if value_space is None else "states"

    class Policy(GaussianMixin, Model):
        def __init__(self):
            Model.__init__(self, observation_space=observation_space, action_space=action_space, device=device)
            GaussianMixin.__init__(self, clip_actions=False, clip_log_std=True, min_log_std=-20.0, max_log_std=2.0)
            self.net = _mlp(n_obs, hidden, n_act)
            self.log_std_parameter = nn.Parameter(torch.full((n_act,), math.log(init_std)))

        def compute(self, inputs, role=""):
            return self.net(inputs["observations"]), {"log_std": self.log_std_parameter}

    class Value(DeterministicMixin, Model):
        def __init__(self):
            Model.__init__(self, observation_space=observation_space, state_space=value_space,
                           action_space=action_space, device=device)
            DeterministicMixin.__init__(self, clip_actions=False)
            self.net = _mlp(n_val, hidden, 1)

        def compute(self, inputs, role=""):
            return self.net(inputs[key]), {}

    return Policy().to(device), Value().to(device)


def rollout_updates(env_steps: int, rollouts: int, num_envs: int, control_steps: int = 1) -> int:
    """How many whole rollouts of all worlds fit ``env_steps`` control steps, each env step being ``control_steps``
    of them (layer 2's decimation; one-line error when not even one rollout fits)."""
    updates = env_steps // (rollouts * num_envs * control_steps)
    if updates < 1:
        raise ConfigError(f"env_steps: got {env_steps}, allowed: at least one rollout of all worlds "
                          f"({rollouts * num_envs * control_steps} steps)")
    return updates


def ppo_settings(alg: dict, rollouts: int, *, scheduler_kwargs, preprocessor_kwargs) -> dict:
    """The rsl-rl preset's ``algorithm`` dict as the keyword arguments of skrl's PPO / MAPPO / IPPO config (the
    scheduler's and preprocessor's kwargs as the agent type wants them: one dict, or one per agent)."""
    from skrl.resources.preprocessors.torch import RunningStandardScaler
    from skrl.resources.schedulers.torch import KLAdaptiveLR

    return dict(
        rollouts=rollouts, learning_epochs=alg["num_learning_epochs"], mini_batches=alg["num_mini_batches"],
        discount_factor=alg["gamma"], gae_lambda=alg["lam"], learning_rate=alg["learning_rate"],
        learning_rate_scheduler=KLAdaptiveLR if alg["schedule"] == "adaptive" else None,
        learning_rate_scheduler_kwargs=scheduler_kwargs,
        observation_preprocessor=RunningStandardScaler, observation_preprocessor_kwargs=preprocessor_kwargs,
        grad_norm_clip=alg["max_grad_norm"], ratio_clip=alg["clip_param"], value_clip=alg["clip_param"],
        entropy_loss_scale=alg["entropy_coef"], value_loss_scale=alg["value_loss_coef"],
        time_limit_bootstrap=True,  # our episodes end by time-out (truncation), as rsl-rl bootstraps them
    )


def no_experiment_files(cfg, out: str) -> None:
    """skrl's experiment directory under ``out``, with its TensorBoard writes and checkpoints off."""
    cfg.experiment.directory = os.path.join(out, "skrl")
    cfg.experiment.write_interval = 0
    cfg.experiment.checkpoint_interval = 0


def sequential_trainer(env, agent, *, updates: int, rollouts: int, curve, quiet: bool):
    """skrl's SequentialTrainer and the steps of one ``train()`` call: one rollout and update per call when a curve
    is judged between them (skrl's agents count their rollout steps themselves, so the updates fall where one long
    call would put them), all of them otherwise."""
    from skrl.trainers.torch import SequentialTrainer

    chunk = rollouts if curve is not None else updates * rollouts
    trainer = SequentialTrainer(env=env, agents=agent, cfg={"timesteps": chunk, "headless": True,
                                                             "disable_progressbar": quiet,
                                                             "close_environment_at_exit": False})
    return trainer, chunk


def train_and_judge(trainer, chunk: int, *, updates: int, rollouts: int, num_envs: int, act, curve,
                    build_test_env, eval_episodes: int, control_steps: int = 1) -> tuple[float, dict]:
    """Run ``trainer`` for ``updates`` rollouts (judging ``act`` on ``curve``'s held-out env at its intervals), then
    judge ``act`` on ``eval_episodes`` held-out goals; returns (training wall [s], the held-out result).
    ``build_test_env(episodes)`` builds the task's held-out env; the curve counts ``control_steps`` simulator
    control steps per env step of each world."""
    from modsnake_warp.evaluate import run_episodes

    test_env = build_test_env(eval_episodes)
    if curve is not None:
        curve_env = build_test_env(curve.episodes)
        curve.evaluate = lambda pol: run_episodes(curve_env, pol)
        curve.start(act)
    t0, done = time.time(), 0
    with warnings.catch_warnings():  # skrl's wrapper re-wraps our torch tensors with torch.tensor (a copy, noted)
        warnings.filterwarnings("ignore", message="To copy construct from a tensor")
        while done < updates * rollouts:
            trainer.train()
            done += chunk
            if curve is not None:
                info = {"env_steps": done * num_envs * control_steps, "wall_s": time.time() - t0, "task_reward": None}
                curve.after_iteration(act, info, last=done >= updates * rollouts)
    wall = time.time() - t0
    return wall, run_episodes(test_env, act)


def held_out_fields(final: dict) -> dict:
    """The metrics.json fields of a held-out result of :func:`~modsnake_warp.evaluate.run_episodes`."""
    return {"success_rate": final["success_rate"], "mean_final_distance_m": final["mean_final_distance_m"],
            "median_final_distance_m": final["median_final_distance_m"], "eval_episodes": final["episodes"]}


def save_run(out: str, saved: dict, metrics: dict) -> dict:
    """Write ``saved`` as policy.pt and ``metrics`` as metrics.json into ``out``; returns the metrics."""
    from modsnake_warp.policy_io import write_json

    os.makedirs(out, exist_ok=True)
    torch.save(saved, os.path.join(out, "policy.pt"))
    write_json(os.path.join(out, "metrics.json"), metrics)
    return metrics


def train_skrl_ppo(stage: str, out: str, *, num_envs: int | None = None, env_steps: int = 1_000_000, seed: int = 0,
                   device: str = "cpu", local: str | None = None, spec: dict | None = None, reach: dict | None = None,
                   reuse: dict | None = None, eval_episodes: int = 1000, quiet: bool = False, curve=None) -> dict:
    """Train skrl's PPO on ``stage`` ("flat" or "global") for ``env_steps`` env steps (rounded down to whole
    rollouts of all worlds) into ``out`` (metrics.json, the actor as policy.pt state dict); returns the metrics.
    ``spec`` / ``reach`` / ``reuse`` and ``local`` as for the Gymnasium ids; the other settings are the stage's
    rsl-rl preset's. With a :class:`~modsnake_warp.curves.Curve` the deterministic policy is judged on held-out
    goals at its env-step intervals (training runs one rollout and update at a time), as `compare` needs."""
    import skrl
    from skrl.agents.torch.ppo import PPO, PPO_CFG
    from skrl.envs.wrappers.torch import wrap_env
    from skrl.memories.torch import RandomMemory

    from modsnake_warp.envs.gym import SnakeVectorEnv, build_task_env
    from modsnake_warp.evaluate import HELD_OUT_SEED

    from .presets import load_preset, with_fold_tiers

    if stage not in ("flat", "global"):
        raise ConfigError(f"stage: got {stage!r}, allowed: ('flat', 'global') (skrl trains the n-fold tasks)")
    preset = with_fold_tiers(load_preset(stage), {"spec": dict(spec or {})})  # the preset of this n (from_folds)
    runner, alg = preset["runner"], preset["runner"]["algorithm"]
    num_envs = num_envs or preset["num_envs"]
    task = {"spec": spec, "reach": reach, "reuse": reuse, "local": local, "device": device}
    task = {k: v for k, v in task.items() if v is not None}
    if quiet:  # skrl logs every wrapper and trainer event at INFO
        skrl.logger.setLevel(logging.WARNING)
    skrl.config.torch.key = seed
    torch.manual_seed(seed)
    vec = SnakeVectorEnv(stage, num_envs, torch_arrays=True, seed=seed, **task)
    env = wrap_env(vec, wrapper="gymnasium")
    rollouts = runner["num_steps_per_env"]
    # env steps are simulator control steps, as for every method: a global step holds theta for the decimation's
    per = int(getattr(vec.env, "control_steps_per_step", 1))
    updates = rollout_updates(env_steps, rollouts, num_envs, per)
    actor = runner["actor"]
    policy, value = _models(env.observation_space, env.action_space, env.device, actor["hidden_dims"],
                            actor["distribution_cfg"]["init_std"])
    memory = RandomMemory(memory_size=rollouts, num_envs=num_envs, device=env.device)
    adaptive = alg["schedule"] == "adaptive"
    cfg = PPO_CFG(**ppo_settings(
        alg, rollouts, scheduler_kwargs={"kl_threshold": alg["desired_kl"]} if adaptive else {},
        preprocessor_kwargs={"size": env.observation_space, "device": env.device}))
    no_experiment_files(cfg, out)
    agent = PPO(models={"policy": policy, "value": value}, memory=memory, observation_space=env.observation_space,
                action_space=env.action_space, device=env.device, cfg=cfg)
    trainer, chunk = sequential_trainer(env, agent, updates=updates, rollouts=rollouts, curve=curve, quiet=quiet)
    # the running normaliser the policy was trained behind (skrl's private attribute; an identity function when
    # no preprocessor is configured)
    scaler = getattr(agent, "_observation_preprocessor", None)
    scaler = scaler if isinstance(scaler, nn.Module) else None

    @torch.inference_mode()
    def act(obs):
        x = obs["policy"]
        return policy.net(scaler(x) if scaler is not None else x)

    wall, final = train_and_judge(
        trainer, chunk, updates=updates, rollouts=rollouts, num_envs=num_envs, act=act, curve=curve,
        eval_episodes=eval_episodes, control_steps=per,
        build_test_env=lambda episodes: build_task_env(stage, episodes, seed=HELD_OUT_SEED, held_out=True, **task))
    saved = {"policy": policy.state_dict(), "preprocessor": scaler.state_dict() if scaler is not None else None}
    return save_run(out, saved, {
        "stage": stage, "trainer": f"skrl {skrl.__version__} PPO", **held_out_fields(final),
        "env_steps": updates * rollouts * num_envs * per, "num_envs": num_envs, "train_wall_s": round(wall, 2), "seed": seed,
        "device": device, "task": {k: v for k, v in task.items() if k != "device"}})
