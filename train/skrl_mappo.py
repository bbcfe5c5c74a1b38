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

import torch

from modsnake_warp.validate import ConfigError

from .fold_shared import fold_feature_dim, fold_features
from .skrl_ppo import (
    _models,
    held_out_fields,
    no_experiment_files,
    ppo_settings,
    rollout_updates,
    save_run,
    sequential_trainer,
    train_and_judge,
)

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

    from modsnake_warp.envs.gym import build_task_env
    from modsnake_warp.evaluate import HELD_OUT_SEED

    from .presets import load_preset

    if algorithm not in ALGORITHMS:
        raise ConfigError(f"algorithm: got {algorithm!r}, allowed: {ALGORITHMS}")
    if algorithm == "mappo":
        from skrl.multi_agents.torch.mappo import MAPPO as Agent
    else:
        from skrl.multi_agents.torch.ippo import IPPO as Agent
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
    updates = rollout_updates(env_steps, rollouts, num_envs)
    names = env.possible_agents
    any_agent = names[0]
    obs_space, act_space = env.observation_spaces[any_agent], env.action_spaces[any_agent]
    state_space = env.state_spaces[any_agent]
    actor = runner["actor"]
    # one policy and one value object for every agent: the shared parameters
    policy, value = _models(obs_space, act_space, env.device, actor["hidden_dims"],
                            actor["distribution_cfg"]["init_std"], value_space=state_space if algorithm == "mappo" else None)
    cfg = _multi_agent_cfg(algorithm, alg, rollouts, names, obs_space, state_space, env.device)
    no_experiment_files(cfg, out)
    memories = {a: RandomMemory(memory_size=rollouts, num_envs=num_envs, device=env.device) for a in names}
    spaces = {"observation_spaces": env.observation_spaces, "action_spaces": env.action_spaces,
              "state_spaces": env.state_spaces}  # IPPO stores the states too (its critic does not read them)
    agent = Agent(possible_agents=names, models={a: {"policy": policy, "value": value} for a in names},
                  memories=memories, device=env.device, cfg=cfg, **spaces)
    trainer, chunk = sequential_trainer(env, agent, updates=updates, rollouts=rollouts, curve=curve, quiet=quiet)
    scalers = agent._observation_preprocessor  # skrl's private per-agent normalizers (modules, as configured)
    k = flat.spec.k

    @torch.inference_mode()
    def act(obs):
        rows = fold_features(obs["policy"], k, k)
        return torch.cat([policy.net(scalers[a](rows[:, i])) for i, a in enumerate(names)], dim=1)

    wall, final = train_and_judge(
        trainer, chunk, updates=updates, rollouts=rollouts, num_envs=num_envs, act=act, curve=curve,
        eval_episodes=eval_episodes, build_test_env=lambda episodes: build_task_env(
            "flat", episodes, seed=HELD_OUT_SEED, held_out=True, device=device, **task))
    saved = {"policy": policy.state_dict(), "preprocessors": {a: scalers[a].state_dict() for a in names}}
    return save_run(out, saved, {
        "stage": "flat", "trainer": f"skrl {skrl.__version__} {algorithm.upper()}, one agent per fold, shared parameters",
        **held_out_fields(final), "env_steps": updates * rollouts * num_envs, "num_envs": num_envs,
        "agents": len(names), "train_wall_s": round(wall, 2), "seed": seed, "device": device, "task": task})


def _multi_agent_cfg(algorithm: str, alg: dict, rollouts: int, names: list[str], obs_space, state_space, device):
    """skrl's MAPPO / IPPO config from the flat preset's ``algorithm`` dict, every per-agent kwarg given per agent;
    MAPPO's centralized critic reads the normalized state."""
    from skrl.resources.preprocessors.torch import RunningStandardScaler

    if algorithm == "mappo":
        from skrl.multi_agents.torch.mappo import MAPPO_CFG as Cfg
    else:
        from skrl.multi_agents.torch.ippo import IPPO_CFG as Cfg

    def per_agent(kwargs: dict) -> dict:
        return {a: dict(kwargs) for a in names}

    adaptive = alg["schedule"] == "adaptive"
    # kwargs per agent: skrl's expand() reads a dict whose keys are not the agents' ids as one for every agent,
    # except an empty one, which it refuses
    cfg = Cfg(**ppo_settings(alg, rollouts,
                             scheduler_kwargs=per_agent({"kl_threshold": alg["desired_kl"]} if adaptive else {}),
                             preprocessor_kwargs=per_agent({"size": obs_space, "device": device})))
    if algorithm == "mappo":
        cfg.state_preprocessor = RunningStandardScaler
        cfg.state_preprocessor_kwargs = per_agent({"size": state_space, "device": device})
    for field in dataclasses.fields(cfg):  # skrl 2.1's expand() refuses its own empty-dict defaults
        if getattr(cfg, field.name) == {}:
            setattr(cfg, field.name, per_agent({}))
    return cfg
