"""Gymnasium interface of the reach tasks: registered ids, a batched ``gymnasium.vector.VectorEnv`` over the Warp
worlds, and a one-world ``gymnasium.Env`` view (needs the ``ecosystem`` extra: ``pip install -e '.[ecosystem]'``).

    import gymnasium as gym
    import modsnake_warp.envs.gym as snake_gym

    gym.register_envs(snake_gym)  # the ids below (importing the module registers them too)
    envs = gym.make_vec("ModSnake-Reach-Flat-v0", num_envs=1024, vectorization_mode="vector_entry_point",
                        spec={"n": 4})
    env = gym.make("ModSnake-Reach-Reuse-v0", local="runs/pipeline/local")  # one world

Ids: ``ModSnake-Reach-Fold-v0`` (layer 1: one grounded fold), ``ModSnake-Reach-Reuse-v0`` (layer 2: theta over
the frozen fold policy in ``local``, a `modsnake train local` directory) and ``ModSnake-Reach-Flat-v0`` (one
policy on all joints). Their kwargs are the CLI's preset sections: ``spec`` (SnakeSpec fields), ``reach``
(ReachConfig), ``reuse`` (ReuseConfig), merged over the stage's preset exactly as ``--set`` does; ``held_out``
drops the training curricula (the evaluation task); ``device`` "cpu" or "cuda:N"; ``seed`` the goal stream.

Semantics: an episode lasts ``reach.episode_seconds(n)`` and ends *truncated* (a time-out: success is judged then, within
``reach.success_threshold`` of the goal); a world whose physics went non-finite ends *terminated* (a failure).
The vector env resets ended worlds in the same step (``AutoresetMode.SAME_STEP``): the observation returned is
the new episode's first, the ended one's last is in ``infos["final_obs"]`` and its ``success`` /
``final_distance`` in ``infos["final_info"]``. Arrays are NumPy (float32 observations, float64 rewards, bool
flags) unless ``torch_arrays=True``: then torch tensors on the env's device, no host copy. ``reset(seed=S)``
restarts every world at episode 0 of goal stream S (the same goals every time); ``reset()`` moves every world on
to its next episode.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

#: Registered id -> stage (modsnake_warp.envs.stages.STAGES).
IDS = {"ModSnake-Reach-Fold-v0": "local", "ModSnake-Reach-Reuse-v0": "global", "ModSnake-Reach-Flat-v0": "flat"}


def build_task_env(stage: str, num_envs: int, *, spec: dict | None = None, reach: dict | None = None,
                   reuse: dict | None = None, local: str | None = None, device: str = "cpu", seed: int = 0,
                   held_out: bool = False):
    """The rsl-rl ``VecEnv`` of ``stage`` with ``num_envs`` worlds, its preset's task with ``spec`` / ``reach`` /
    ``reuse`` merged over it (as ``--set`` does), checked as `modsnake train` checks it (ConfigError naming the
    field). The global stage needs ``local``, a trained fold policy directory."""
    from ..device import resolve_device
    from ..policy_io import load_policy_dir
    from ..train.driver import resolve_preset, stage_spec
    from ..validate import MAX_SEED, ConfigError, int_in_range
    from .config import ReachConfig
    from .stages import build_env

    if stage not in IDS.values():
        raise ConfigError(f"stage: got {stage!r}, allowed: {tuple(IDS.values())}")
    int_in_range("num_envs", num_envs, 1, 1 << 20)
    int_in_range("seed", seed, 0, MAX_SEED)
    device = resolve_device(device)
    overrides: dict = {"spec": dict(spec or {}), "reach": dict(reach or {})}
    if reuse:
        if stage != "global":
            raise ConfigError(f"reuse: only for ModSnake-Reach-Reuse-v0 (stage 'global'), got it for {stage!r}")
        overrides["reuse"] = dict(reuse)
    preset = resolve_preset(stage, overrides)
    spec_ = stage_spec(stage, preset)
    config = {"stage": stage, "reach": ReachConfig.from_dict(preset["reach"]).to_dict()}
    pol = None
    if stage == "global":
        if local is None:
            raise ConfigError("local: missing, allowed: a directory written by 'modsnake train local' (the frozen "
                              "fold policy layer 2 reuses)")
        pol = load_policy_dir(local, device, flag="local")
        if pol.stage != "local":
            raise ConfigError(f"local: {local} holds a {pol.stage!r} policy, allowed: a 'local' one")
        config["reuse"] = preset["reuse"]
    elif local is not None:
        raise ConfigError(f"local: only for ModSnake-Reach-Reuse-v0, got it for stage {stage!r}")
    return build_env(stage, spec_, config, num_envs, device, seed, pol, held_out=held_out)


def _action_bound(env) -> float:
    """What the env clips an action to: theta in [-1, 1] for layer 2, ``reach.action_clip`` otherwise."""
    return 1.0 if hasattr(env, "reuse") else float(env.cfg.action_clip)


class SnakeVectorEnv(VectorEnv):
    """``num_envs`` Warp worlds of one reach task as a Gymnasium vector env (see the module docstring)."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, stage: str = "local", num_envs: int = 1, *, torch_arrays: bool = False, **task: Any):
        self.env = build_task_env(stage, num_envs, **task)
        self.stage, self.num_envs, self.torch_arrays = stage, num_envs, torch_arrays
        bound = _action_bound(self.env)
        self.single_observation_space = gym.spaces.Box(-np.inf, np.inf, (self.env.obs_dim,), np.float32)
        self.single_action_space = gym.spaces.Box(-bound, bound, (self.env.num_actions,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.max_episode_steps = int(self.env.max_episode_length)
        self._started = False

    def _out(self, x: torch.Tensor, dtype=None):
        if self.torch_arrays:
            return x
        a = x.detach().cpu().numpy()
        return a if dtype is None else a.astype(dtype)

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        """Seed S: every world at episode 0 of goal stream S; None: every world on to its next episode (the
        first reset after construction starts the constructor's stream). A list of seeds is not supported (the
        worlds share one stream, each world its own part of it)."""
        super().reset(seed=seed if isinstance(seed, int) else None)
        if isinstance(seed, (list, tuple)):
            raise ValueError("SnakeVectorEnv.reset: seed must be one int (the worlds' shared goal stream) or None")
        if seed is not None:
            self.env.seed = int(seed)
        obs = self.env.restart() if seed is not None or not self._started else self.env.new_episodes()
        self._started = True
        return self._out(obs["policy"]), {}

    def step(self, actions):
        """One control step of every world (one global step for layer 2) -> obs, rewards, terminations,
        truncations, infos."""
        a = torch.as_tensor(np.asarray(actions) if not isinstance(actions, torch.Tensor) else actions,
                            dtype=torch.float32, device=self.env.device)
        obs, rew, done, extras = self.env.step(a.view(self.num_envs, -1))
        trunc = extras["time_outs"].bool()
        term = done.bool() & ~trunc
        infos: dict = {}
        if bool(done.any()):
            ended = done.bool()
            final_dist = torch.full((self.num_envs,), float("nan"), dtype=torch.float64, device=done.device)
            final_dist[ended] = self.env.last_final_dist.double().to(done.device)
            success = trunc & (final_dist < self.env.cfg.success_threshold)
            infos["final_obs"] = self._out(self.env.final_obs)
            infos["_final_obs"] = self._out(ended)
            infos["final_info"] = {"success": self._out(success), "_success": self._out(ended),
                                   "final_distance": self._out(final_dist), "_final_distance": self._out(ended)}
            infos["_final_info"] = self._out(ended)
        return (self._out(obs["policy"]), self._out(rew, np.float64), self._out(term), self._out(trunc), infos)

    def close_extras(self, **kwargs):
        if hasattr(self.env, "close"):
            self.env.close()


class SnakeEnv(gym.Env):
    """One world of a reach task as a ``gymnasium.Env`` (Gymnasium's env checker, single-env libraries). The
    episode that ends hands back its own last observation; the next ``reset()`` continues the goal stream."""

    metadata = {"render_modes": []}

    def __init__(self, stage: str = "local", **task: Any):
        self.vec = SnakeVectorEnv(stage, 1, **task)
        self.observation_space = self.vec.single_observation_space
        self.action_space = self.vec.single_action_space
        self._pending: Any = None  # the next episode's first obs (array or tensor), after an episode ended

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is None and self._pending is not None:  # the world already started its next episode
            obs, self._pending = self._pending, None
            return obs, {}
        self._pending = None
        obs, _ = self.vec.reset(seed=seed)
        return obs[0], {}

    def step(self, action):
        obs, rew, term, trunc, infos = self.vec.step(np.asarray(action, dtype=np.float32)[None])
        info: dict = {}
        if term[0] or trunc[0]:
            self._pending = obs[0]
            fin = infos["final_info"]
            info = {"success": bool(fin["success"][0]), "final_distance": float(fin["final_distance"][0])}
            obs = infos["final_obs"]
        return obs[0], float(rew[0]), bool(term[0]), bool(trunc[0]), info

    def close(self):
        self.vec.close()


def _make_single(stage: str, **kwargs) -> SnakeEnv:
    return SnakeEnv(stage, **kwargs)


def _make_vector(stage: str, num_envs: int = 1, **kwargs) -> SnakeVectorEnv:
    return SnakeVectorEnv(stage, num_envs, **kwargs)


for _id, _stage in IDS.items():
    if _id not in gym.registry:
        gym.register(id=_id, entry_point=_make_single, vector_entry_point=_make_vector, kwargs={"stage": _stage},
                     disable_env_checker=True)  # checked by tests/test_gym.py; the passive checker copies obs
