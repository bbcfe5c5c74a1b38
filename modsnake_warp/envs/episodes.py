"""Episode starts shared by the reach envs: per-world seeded start poses and goals, then forward kinematics."""

from __future__ import annotations

import torch
import warp as wp
from tensordict import TensorDict

from ..kernels.resets import launch_reset_reach_episodes
from .config import ReachConfig


def goal_and_init_ranges(spec, cfg) -> tuple[tuple[float, float], tuple[float, float]]:
    """Joint-angle ranges the goals and the start poses are drawn from (fractions of the target range)."""
    lo, hi = spec.target_low, spec.target_high
    return (cfg.goal_q_scale * lo, cfg.goal_q_scale * hi), (cfg.init_q_scale * lo, cfg.init_q_scale * hi)


def start_episodes(env, mask: torch.Tensor, goal_in_mount) -> None:
    """New episodes in the worlds of ``mask`` [W] bool: draw start poses and goals (into ``goal_in_mount``
    [W, 1] and ``env._goal_world``), clear the actions, and recompute those worlds' link and fold frames."""
    s = env.sim
    env.done_flags.copy_(mask)
    goal_range, init_range = goal_and_init_ranges(env.spec, env.cfg)
    launch_reset_reach_episodes(
        done=env._done, seed=env.seed, axes=env._axes, link_length=env.spec.link_length, goal_range=goal_range,
        init_range=init_range, joint_X_p=s.model.joint_X_p, near=(env.cfg.near_goal_fraction, env.cfg.near_goal_radius),
        episode=env._episode, joint_q=s.joint_q_wp, joint_qd=s.joint_qd_wp, command=s.command_wp,
        joint_target=s.control.joint_target_q, goal_in_base=goal_in_mount, goal_world=env._goal_world,
        action=env._action, prev_action=env._prev_action, device=s.device,
    )
    s.refresh(mask)


class ReachEpisodes:
    """The episode side of the reach envs' ``VecEnv`` API, shared by all of them: observations as a TensorDict,
    fixed-length episodes judged at their last step, restart to the same goals. Subclasses own ``obs``,
    ``dist`` [W], ``_episode``, ``_goal_world``, ``episode_length_buf``, ``max_episode_length`` and ``_reset``."""

    # What the subclasses set (declared for the type checker; rsl-rl's VecEnv types cfg as dict | object).
    cfg: ReachConfig
    obs: torch.Tensor
    dist: torch.Tensor
    num_envs: int
    max_episode_length: int
    episode_length_buf: torch.Tensor
    device: torch.device
    _episode: wp.array
    _goal_world: wp.array

    def _reset(self, mask: torch.Tensor) -> None:
        raise NotImplementedError

    def get_observations(self) -> TensorDict:
        """Current observations as ``{"policy": [num_envs, obs_dim]}`` (a copy)."""
        return TensorDict({"policy": self.obs.clone()}, batch_size=[self.num_envs])

    def restart(self) -> TensorDict:
        """Every world back to episode 0 of its goal stream (the same goals as after construction)."""
        wp.to_torch(self._episode).zero_()
        self._reset(torch.ones(self.num_envs, dtype=torch.bool, device=self.device))
        return self.get_observations()

    def goal_world(self) -> torch.Tensor:
        """Goals in world coordinates [num_envs, 3]."""
        return wp.to_torch(self._goal_world).view(self.num_envs, 3)

    def _finish_step(self, reward: torch.Tensor, log: dict):
        """Count the step, judge and restart the episodes that end, return the VecEnv step tuple."""
        self.episode_length_buf += 1
        done = self.episode_length_buf >= self.max_episode_length
        log["/distance"] = self.dist.mean()
        if bool(done.any()):
            log["/success_rate"] = (self.dist[done] < self.cfg.success_threshold).float().mean()
            log["/final_distance"] = self.dist[done].mean()
            self.last_final_dist = self.dist[done].clone()
            self._reset(done)
        return self.get_observations(), reward, done.clone(), {"time_outs": done.clone(), "log": log}
