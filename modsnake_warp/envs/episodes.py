"""Episode starts shared by the reach envs: per-world seeded start poses and goals, then forward kinematics."""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
import warp as wp
from tensordict import TensorDict

from ..kernels.health import launch_flag_diverged_worlds
from ..kernels.resets import launch_reset_reach_episodes
from ..kernels.rewards import REWARD_TERMS
from .config import ReachConfig

if TYPE_CHECKING:
    from ..sim import Sim
    from ..spec import SnakeSpec

#: A joint rate above this counts as diverged: drive targets slew at most SnakeSpec.max_target_rate (10 rad/s by
#: default), so a healthy arm stays orders of magnitude below it; the next step of such a world is NaN. [rad/s]
MAX_JOINT_RATE = 1.0e4
#: Frequencies of a carrier's scripted swing (envs.carried_reach): slower than the fold's own 2 s reach, up to
#: the few Hz at which folds under a stack of frozen fold policies were seen to swing (docs §13). [Hz]
CARRIER_FREQUENCY_RANGE = (0.25, 1.5)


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
    carried = env._carrier_joints
    launch_reset_reach_episodes(
        done=env._done, seed=env.seed, first_world=env.first_world, axes=env._axes,
        link_length=env.spec.link_length, goal_range=goal_range,
        init_range=init_range, joint_X_p=s.model.joint_X_p, near=(env.cfg.near_goal_fraction, env.cfg.near_goal_radius),
        carrier=(carried, env.spec.target_low, env.spec.target_high),
        motion=(env.cfg.base_motion, *CARRIER_FREQUENCY_RANGE) if carried else (0.0, 0.0, 0.0),
        episode=env._episode, joint_q=s.joint_q_wp, joint_qd=s.joint_qd_wp, command=s.command_wp,
        joint_target=s.control.joint_target_q, goal_in_base=goal_in_mount, goal_world=env._goal_world,
        action=env._action, prev_action=env._prev_action, carrier_wave=env._carrier_wave, device=s.device,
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
    sim: Sim
    spec: SnakeSpec
    # A carrier under the reaching fold (envs.carried_reach): its joints and their per-world swing; none here.
    _carrier_joints: int = 0
    _carrier_wave: wp.array | None = None
    # The index of world 0 in the goal streams of ``seed``: a ProcessVecEnv's evaluation worker holds a slice of
    # a larger batch and draws that batch's goals (set before restart()); 0 for a whole env.
    first_world: int = 0
    # Set here: the per-world divergence flags (allocated on the first step) and how many worlds diverged so far.
    _diverged: wp.array | None = None
    _diverged_t: torch.Tensor
    diverged_total: int = 0
    # Set when episodes end: the ended episodes' last observations [W, obs_dim] (rows of other worlds stale).
    final_obs: torch.Tensor

    def _reset(self, mask: torch.Tensor) -> None:
        raise NotImplementedError

    def _observe_time(self) -> None:
        """Hook: observation columns that follow the episode counter (the n-fold envs' phase); none here."""

    def _alloc_episode_buffers(self, points: int = 1, point: int = 0) -> None:
        """The buffers every reach env holds, after ``self.sim`` and ``self.num_envs``: per world and reach point
        the distance, previous distance, reward and reward terms (Warp [W, points], the reward kernel's layout),
        the episode counter, done flags and world goal [W], and ``episode_length_buf``. The torch views
        ``dist``, ``prev_dist``, ``reward`` [W] and ``terms`` [W, terms] are those of reach point ``point``, the
        one the task judges."""
        W, wd = self.num_envs, self.sim.device
        self._dist = wp.zeros((W, points), dtype=float, device=wd)
        self._prev_dist = wp.zeros((W, points), dtype=float, device=wd)
        self._reward = wp.zeros((W, points), dtype=float, device=wd)
        self._terms = wp.zeros((W, points, len(REWARD_TERMS)), dtype=float, device=wd)
        self._episode = wp.zeros(W, dtype=wp.int32, device=wd)
        self._done = wp.zeros(W, dtype=wp.int32, device=wd)
        self._goal_world = wp.zeros(W, dtype=wp.vec3, device=wd)
        # Zero-copy torch views, bound once.
        self.dist = wp.to_torch(self._dist)[:, point]
        self.prev_dist = wp.to_torch(self._prev_dist)[:, point]
        self.reward = wp.to_torch(self._reward)[:, point]
        self.terms = wp.to_torch(self._terms)[:, point]
        self.done_flags = wp.to_torch(self._done)
        self.episode_length_buf = torch.zeros(W, dtype=torch.long, device=self.sim.joint_q.device)

    def get_observations(self) -> TensorDict:
        """Current observations as ``{"policy": [num_envs, obs_dim]}`` (a copy)."""
        return TensorDict({"policy": self.obs.clone()}, batch_size=[self.num_envs])

    def new_episodes(self) -> TensorDict:
        """Every world on to its next episode (the goal stream goes on, as after a time-out)."""
        self._reset(torch.ones(self.num_envs, dtype=torch.bool, device=self.device))
        return self.get_observations()

    def restart(self) -> TensorDict:
        """Every world back to episode 0 of its goal stream (the same goals as after construction)."""
        wp.to_torch(self._episode).zero_()
        self._reset(torch.ones(self.num_envs, dtype=torch.bool, device=self.device))
        return self.get_observations()

    def goal_world(self) -> torch.Tensor:
        """Goals in world coordinates [num_envs, 3]."""
        return wp.to_torch(self._goal_world).view(self.num_envs, 3)

    def diverged_worlds(self, reward: torch.Tensor) -> torch.Tensor:
        """[W] bool: the worlds whose joint state or ``reward`` [W] is not finite (or whose joint rates exceed
        :data:`MAX_JOINT_RATE`), checked by one Warp kernel over the sim's state."""
        s = self.sim
        if self._diverged is None:  # allocated once, on the first step
            self._diverged = wp.zeros(self.num_envs, dtype=wp.int32, device=s.device)
            self._diverged_t = wp.to_torch(self._diverged)
        launch_flag_diverged_worlds(
            joint_q=s.joint_q_wp, joint_qd=s.joint_qd_wp, reward=wp.from_torch(reward.contiguous()),
            dof=self.spec.dof, max_abs_qd=MAX_JOINT_RATE, diverged=self._diverged, device=s.device,
        )
        return self._diverged_t.bool()

    def _finish_step(self, reward: torch.Tensor, log: dict):
        """Count the step, judge and restart the episodes that end, return the VecEnv step tuple.

        A world whose state went non-finite is restarted at once (a new episode, reward 0 for this step,
        done but not a time-out, so PPO does not bootstrap from its garbage state) and counted in
        ``log["/diverged_worlds"]`` and :attr:`diverged_total`; its episode counts as a failure (final
        distance inf). Without this, one NaN world would poison the observation normaliser of all of them."""
        self.episode_length_buf += 1
        self._observe_time()
        time_out = self.episode_length_buf >= self.max_episode_length
        diverged = self.diverged_worlds(reward)
        n_bad = int(diverged.sum())
        self.diverged_total += n_bad
        log["/diverged_worlds"] = torch.tensor(float(n_bad))
        done = time_out
        if n_bad:
            reward = reward.masked_fill(diverged, 0.0)
            time_out = time_out & ~diverged
            done = time_out | diverged
            log["/distance"] = self.dist[~diverged].mean()
        else:
            log["/distance"] = self.dist.mean()
        if bool(done.any()):
            final = self.dist.masked_fill(diverged, float("inf")) if n_bad else self.dist
            if bool(time_out.any()):
                log["/success_rate"] = (self.dist[time_out] < self.cfg.success_threshold).float().mean()
                log["/final_distance"] = self.dist[time_out].mean()
            self.last_final_dist = final[done].clone()
            # The ended episodes' last observations (their worlds restart below): what a Gymnasium vector env
            # hands back as final_obs, so a learner can bootstrap from a truncated episode's real last state.
            self.final_obs = self.obs.clone()
            self._reset(done)
        return self.get_observations(), reward, done.clone(), {"time_outs": time_out.clone(), "log": log}
