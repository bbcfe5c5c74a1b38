"""A multi-agent baseline from skrl (issue #27): one agent per fold acting on that fold's k joints, all agents
sharing one policy (and one value) network, trained by skrl's MAPPO (a centralized critic on the whole chain's
observation) or IPPO (each agent's critic on its own observation), on the flat task; judged on held-out goals
like every other method (needs the ``ecosystem`` extra).

Agent i sees its own row of the flat observation (train/fold_shared.py's :func:`fold_features`: the common goal
and last-tip terms, its tip and the goal in its base frame, its q, qd and previous action, the tip below it, its
place in the chain); the team reward is the task's reward, given to every agent. Sharing is by handing the same
model objects to every agent: skrl keeps one optimizer and one observation normalizer per agent, so one update
is n agents' updates of the shared weights in turn (n Adam optimizers over the same parameters), each on its own
agent's data. The PPO settings are the flat preset's, as in train/skrl_ppo.py.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import time

import torch

from modsnake_warp.validate import ConfigError

from .fold_shared import fold_feature_dim, fold_features
from .skrl_ppo import _models

#: The multi-agent algorithms of skrl this baseline runs.
ALGORITHMS = ("mappo", "ippo")


def agent_names(n: int) -> list[str]:
    """skrl agent ids of the folds, base first."""
    return [f"fold_{i}" for i in range(n)]


def _fold_agents_env(env):
    """``env`` (a FlatEnv, rsl-rl VecEnv) as an skrl multi-agent env: per-agent observations [W, F], actions [W, k],
    the team reward, truncation at the time-out; state() is the whole observation row for every agent."""
    import gymnasium as gym
    import numpy as np
    from skrl.envs.wrappers.torch import MultiAgentEnvWrapper

    n, k = env.spec.n, env.spec.k
    names = agent_names(n)
    bound = float(env.cfg.action_clip)
    obs_space = gym.spaces.Box(-np.inf, np.inf, (fold_feature_dim(k, k),), np.float32)
    act_space = gym.spaces.Box(-bound, bound, (k,), np.float32)
    state_space = gym.spaces.Box(-np.inf, np.inf, (env.obs_dim,), np.float32)

    class FoldAgents(MultiAgentEnvWrapper):
        @property
        def possible_agents(self) -> list[str]:
            return names

        @property
        def agents(self) -> list[str]:
            return names

        @property
        def observation_spaces(self) -> dict:
            return {a: obs_space for a in names}

        @property
        def action_spaces(self) -> dict:
            return {a: act_space for a in names}

        @property
        def state_spaces(self) -> dict:
            return {a: state_space for a in names}

        def __init__(self):
            super().__init__(env)
            self._obs = None

        @property
        def num_envs(self) -> int:
            return env.num_envs

        @property
        def num_agents(self) -> int:
            return n

        @property
        def max_num_agents(self) -> int:
            return n

        def _split(self, x: torch.Tensor) -> dict:
            rows = fold_features(x, k, k)
            return {a: rows[:, i] for i, a in enumerate(names)}

        def reset(self):
            # skrl's trainer resets at every train() call; the worlds reset themselves at their time-outs, so
            # only the first call starts episodes (as skrl's own vectorized Gymnasium wrapper does).
            if self._obs is None:
                self._obs = env.get_observations()["policy"]
            return self._split(self._obs), {}

        def step(self, actions: dict):
            a = torch.cat([actions[name] for name in names], dim=1)
            obs, rew, done, extras = env.step(a)
            self._obs = obs["policy"]
            trunc = extras["time_outs"].bool().view(-1, 1)
            term = done.bool().view(-1, 1) & ~trunc
            r = rew.view(-1, 1)
            return (self._split(self._obs), {a: r for a in names}, {a: term for a in names},
                    {a: trunc for a in names}, {})

        def state(self):
            return {a: self._obs for a in names}

        def render(self, *args, **kwargs):
            return None

        def close(self) -> None:
            pass

    return FoldAgents()


def train_skrl_mappo(out: str, *, algorithm: str = "mappo", num_envs: int | None = None, env_steps: int = 1_000_000,
                     seed: int = 0, device: str = "cpu", spec: dict | None = None, reach: dict | None = None,
                     eval_episodes: int = 1000, quiet: bool = False, curve=None) -> dict:
    """Train skrl's ``algorithm`` ("mappo" or "ippo") with one shared-parameter agent per fold on the flat task for
    ``env_steps`` env steps (whole rollouts of all worlds) into ``out`` (metrics.json, policy.pt with the shared
    policy and each agent's normalizer); returns the metrics. ``curve`` as in train/skrl_ppo.py."""
    import skrl
    from skrl.memories.torch import RandomMemory
    from skrl.resources.preprocessors.torch import RunningStandardScaler
    from skrl.resources.schedulers.torch import KLAdaptiveLR
    from skrl.trainers.torch import SequentialTrainer

    from modsnake_warp.envs.gym import build_task_env
    from modsnake_warp.evaluate import HELD_OUT_SEED, run_episodes
    from modsnake_warp.policy_io import write_json

    from .presets import load_preset

    if algorithm not in ALGORITHMS:
        raise ConfigError(f"algorithm: got {algorithm!r}, allowed: {ALGORITHMS}")
    if algorithm == "mappo":
        from skrl.multi_agents.torch.mappo import MAPPO as Agent
        from skrl.multi_agents.torch.mappo import MAPPO_CFG as Cfg
    else:
        from skrl.multi_agents.torch.ippo import IPPO as Agent
        from skrl.multi_agents.torch.ippo import IPPO_CFG as Cfg
    preset = load_preset("flat")
    runner, alg = preset["runner"], preset["runner"]["algorithm"]
    num_envs = num_envs or preset["num_envs"]
    task = {key: v for key, v in (("spec", spec), ("reach", reach)) if v is not None}
    if quiet:
        skrl.logger.setLevel(logging.WARNING)
    skrl.config.torch.key = seed
    torch.manual_seed(seed)
    flat = build_task_env("flat", num_envs, seed=seed, device=device, **task)
    env = _fold_agents_env(flat)
    rollouts = runner["num_steps_per_env"]
    updates = env_steps // (rollouts * num_envs)
    if updates < 1:
        raise ConfigError(f"env_steps: got {env_steps}, allowed: at least one rollout of all worlds "
                          f"({rollouts * num_envs} steps)")
    names = env.possible_agents
    any_agent = names[0]
    obs_space, act_space = env.observation_spaces[any_agent], env.action_spaces[any_agent]
    state_space = env.state_spaces[any_agent]
    actor = runner["actor"]
    # one policy and one value object for every agent: the shared parameters
    policy, value = _models(obs_space, act_space, env.device, actor["hidden_dims"],
                            actor["distribution_cfg"]["init_std"], value_space=state_space if algorithm == "mappo" else None)
    adaptive = alg["schedule"] == "adaptive"

    def per_agent(kwargs: dict) -> dict:
        return {a: dict(kwargs) for a in names}

    cfg = Cfg(
        rollouts=rollouts, learning_epochs=alg["num_learning_epochs"], mini_batches=alg["num_mini_batches"],
        discount_factor=alg["gamma"], gae_lambda=alg["lam"], learning_rate=alg["learning_rate"],
        learning_rate_scheduler=KLAdaptiveLR if adaptive else None,
        # kwargs per agent: skrl's expand() reads a dict whose keys are not the agents' ids as one for every agent,
        # except an empty one, which it refuses
        learning_rate_scheduler_kwargs=per_agent({"kl_threshold": alg["desired_kl"]} if adaptive else {}),
        observation_preprocessor=RunningStandardScaler,
        observation_preprocessor_kwargs=per_agent({"size": obs_space, "device": env.device}),
        grad_norm_clip=alg["max_grad_norm"], ratio_clip=alg["clip_param"], value_clip=alg["clip_param"],
        entropy_loss_scale=alg["entropy_coef"], value_loss_scale=alg["value_loss_coef"], time_limit_bootstrap=True,
    )
    if algorithm == "mappo":
        cfg.state_preprocessor = RunningStandardScaler
        cfg.state_preprocessor_kwargs = per_agent({"size": state_space, "device": env.device})
    for field in dataclasses.fields(cfg):  # skrl 2.1's expand() refuses its own empty-dict defaults
        if getattr(cfg, field.name) == {}:
            setattr(cfg, field.name, per_agent({}))
    cfg.experiment.directory = os.path.join(out, "skrl")
    cfg.experiment.write_interval = 0
    cfg.experiment.checkpoint_interval = 0
    memories = {a: RandomMemory(memory_size=rollouts, num_envs=num_envs, device=env.device) for a in names}
    spaces = {"observation_spaces": env.observation_spaces, "action_spaces": env.action_spaces,
              "state_spaces": env.state_spaces}  # IPPO stores the states too (its critic does not read them)
    agent = Agent(possible_agents=names, models={a: {"policy": policy, "value": value} for a in names},
                  memories=memories, device=env.device, cfg=cfg, **spaces)
    chunk = rollouts if curve is not None else updates * rollouts
    trainer = SequentialTrainer(env=env, agents=agent, cfg={"timesteps": chunk, "headless": True,
                                                             "disable_progressbar": quiet,
                                                             "close_environment_at_exit": False})
    scalers = agent._observation_preprocessor  # skrl's private per-agent normalizers (modules, as configured)
    k = flat.spec.k

    @torch.inference_mode()
    def act(obs):
        rows = fold_features(obs["policy"], k, k)
        return torch.cat([policy.net(scalers[a](rows[:, i])) for i, a in enumerate(names)], dim=1)

    test_env = build_task_env("flat", eval_episodes, seed=HELD_OUT_SEED, held_out=True, device=device, **task)
    if curve is not None:
        curve_env = build_task_env("flat", curve.episodes, seed=HELD_OUT_SEED, held_out=True, device=device, **task)
        curve.evaluate = lambda pol: run_episodes(curve_env, pol)
        curve.start(act)
    t0, done = time.time(), 0
    while done < updates * rollouts:
        trainer.train()
        done += chunk
        if curve is not None:
            info = {"env_steps": done * num_envs, "wall_s": time.time() - t0, "task_reward": None}
            curve.after_iteration(act, info, last=done >= updates * rollouts)
    wall = time.time() - t0
    final = run_episodes(test_env, act)
    os.makedirs(out, exist_ok=True)
    torch.save({"policy": policy.state_dict(), "preprocessors": {a: scalers[a].state_dict() for a in names}},
               os.path.join(out, "policy.pt"))
    metrics = {"stage": "flat", "trainer": f"skrl {skrl.__version__} {algorithm.upper()}, one agent per fold, "
               "shared parameters", "success_rate": final["success_rate"],
               "mean_final_distance_m": final["mean_final_distance_m"],
               "median_final_distance_m": final["median_final_distance_m"], "eval_episodes": final["episodes"],
               "env_steps": updates * rollouts * num_envs, "num_envs": num_envs, "agents": len(names),
               "train_wall_s": round(wall, 2), "seed": seed, "device": device, "task": task}
    write_json(os.path.join(out, "metrics.json"), metrics)
    return metrics
