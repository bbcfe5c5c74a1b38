"""SnakeReachBase: what the n-fold reach envs (layer 2 and the flat baseline) share."""

from __future__ import annotations

import torch
import warp as wp
from rsl_rl.env import VecEnv

from ..kernels.observations import global_obs_dim, launch_compute_global_observations
from ..kernels.rewards import launch_compute_reach_rewards
from ..sim import Sim
from ..spec import SnakeSpec
from .config import ReachConfig
from .episodes import ReachEpisodes, start_episodes
from .local_reach import AXIS_CODE

#: The replayed-miss generator's seed is the env's plus this (its own stream, apart from the goals' kernel seeds).
REPLAY_SEED_OFFSET = 7_000_003


class SnakeReachBase(ReachEpisodes, VecEnv):
    """Shared part of the n-fold reach envs: the sim, goals at reachable tips, resets, the global observation
    and the global reward (last tip to goal). Subclasses define the action.

    ``policy_action`` [num_envs, n * action_per_fold] holds the policy's last action, clipped, per fold: it is the
    global observation's action slot and what the action-rate reward term compares (theta for
    :class:`~modsnake_warp.envs.ReuseEnv`, joint-target actions for :class:`~modsnake_warp.envs.FlatEnv`)."""

    def __init__(self, spec: SnakeSpec, task: ReachConfig, num_envs: int, device: str, seed: int,
                 action_per_fold: int):
        self.spec, self.cfg, self.seed = spec, task, int(seed)
        self.sim = Sim(spec, num_envs, device)
        self.num_envs = num_envs
        self.device = self.sim.joint_q.device
        W, n, k, D = num_envs, spec.n, spec.k, spec.dof
        wd = self.sim.device
        self._per_fold = action_per_fold
        self.obs_dim = global_obs_dim(n, k, action_per_fold, task.observe_phase)
        self._axes = wp.array([AXIS_CODE[spec.axis_of(j % k)] for j in range(D)], dtype=wp.int32, device=wd)
        self._policy_action = wp.zeros(W * n * action_per_fold, dtype=float, device=wd)
        self._prev_policy_action = wp.zeros_like(self._policy_action)
        self._action = wp.zeros(W * D, dtype=float, device=wd)
        self._prev_action = wp.zeros_like(self._action)
        self._goal_mount = wp.zeros((W, 1), dtype=wp.vec3, device=wd)
        self._obs = wp.zeros((W, self.obs_dim), dtype=float, device=wd)
        self._alloc_episode_buffers()
        self.obs = wp.to_torch(self._obs)
        self.policy_action = wp.to_torch(self._policy_action).view(W, n * action_per_fold)
        # ReachConfig.replay_missed: the goals (mount and world frame) of the last W missed episodes, a ring buffer
        self._missed = torch.zeros(W, 2, 3, device=self.device)
        self._missed_count = 0
        self._replay_rng = torch.Generator(device="cpu").manual_seed(self.seed + REPLAY_SEED_OFFSET)

    def goal_in_mount(self) -> torch.Tensor:
        """Global goals in the mount (fold 0's base) frame [num_envs, 3]."""
        return wp.to_torch(self._goal_mount).view(self.num_envs, 3)

    # ------------------------------------------------------------------ internals
    def _observe_global(self) -> None:
        s = self.sim
        launch_compute_global_observations(
            fold_base=s.fold_base_wp, fold_tip=s.fold_tip_wp, joint_q=s.joint_q_wp, joint_qd=s.joint_qd_wp,
            goal_world=self._goal_world, theta=self._policy_action, qd_scale=self.cfg.qd_scale,
            err_scale=self.cfg.err_scale, obs=self._obs, dist=self._dist, device=s.device,
        )

    def _global_reward(self, roll_action: bool = True) -> None:
        # ReuseEnv holds theta over `decimation` control steps and rolls the previous action once per global step
        # itself: rolled here, every control step after the first would see a zero rate (the weight / decimation).
        c = self.cfg
        launch_compute_reach_rewards(
            dist=self._dist, action=self._policy_action, k=self.spec.n * self._per_fold, w_distance=c.w_distance,
            w_proximity=c.w_proximity, proximity_scale=c.proximity_scale, w_progress=c.w_progress,
            w_action_rate=c.w_action_rate, prev_dist=self._prev_dist, prev_action=self._prev_policy_action,
            reward=self._reward, terms=self._terms, roll_action=roll_action, device=self.sim.device,
        )

    def _reset(self, mask: torch.Tensor) -> None:
        replay = self.cfg.replay_missed > 0
        if replay:
            self._keep_missed(mask)
        start_episodes(self, mask, self._goal_mount)
        if replay:
            self._replay_missed(mask)
        self.policy_action[mask] = 0.0
        wp.to_torch(self._prev_policy_action).view(self.num_envs, -1)[mask] = 0.0
        self._on_reset(mask)
        self._observe_global()
        self.prev_dist[mask] = self.dist[mask]
        self.episode_length_buf[mask] = 0
        self._observe_time()

    def _observe_time(self) -> None:
        # ReachConfig.observe_phase: the last column, every world's elapsed share of its episode (1 at its end)
        if self.cfg.observe_phase:
            torch.div(self.episode_length_buf, self.max_episode_length, out=self.obs[:, -1])

    def _on_reset(self, mask: torch.Tensor) -> None:
        """Hook for subclasses: per-world state to clear on reset."""

    def _keep_missed(self, mask: torch.Tensor) -> None:
        """Before the worlds of ``mask`` start anew: the goals of those whose episode ran to its end and missed."""
        missed = mask & (self.episode_length_buf >= self.max_episode_length) & (self.dist >= self.cfg.success_threshold)
        idx = missed.nonzero().flatten()
        if idx.numel() == 0:
            return
        goals = torch.stack([self.goal_in_mount()[idx], self.goal_world()[idx]], 1)  # [m, 2, 3]
        slots = (self._missed_count + torch.arange(idx.numel(), device=self.device)) % self.num_envs  # at most W misses
        self._missed[slots] = goals
        self._missed_count += idx.numel()

    def _replay_missed(self, mask: torch.Tensor) -> None:
        """After new goals were drawn for ``mask``: a ``replay_missed`` share of those worlds (drawn from the env's
        own seeded generator) takes instead a kept missed goal, uniformly, in both frames."""
        held = min(self._missed_count, self.num_envs)
        if held == 0:
            return
        draw = torch.rand(self.num_envs, generator=self._replay_rng).to(self.device) < self.cfg.replay_missed
        idx = (mask & draw).nonzero().flatten()
        if idx.numel() == 0:
            return
        pick = torch.randint(held, (idx.numel(),), generator=self._replay_rng).to(self.device)
        self.goal_in_mount()[idx] = self._missed[pick, 0]
        self.goal_world()[idx] = self._missed[pick, 1]
