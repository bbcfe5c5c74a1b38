"""LocalReachEnv: layer 1 of the method, goal-conditioned reach of one standalone grounded fold; and the hooks
through which :class:`~modsnake_warp.envs.carried_reach.CarriedReachEnv` puts that fold on a moving carrier
(the episode, reward and reset code exist once, here)."""

from __future__ import annotations

import torch
import warp as wp
from rsl_rl.env import VecEnv

from ..kernels.observations import fold_obs_dim, launch_compute_fold_observations
from ..kernels.rewards import REWARD_TERMS, launch_compute_reach_rewards
from ..kernels.targets import launch_apply_fold_actions
from ..sim import Sim
from ..spec import SnakeSpec
from .config import ReachConfig
from .episodes import ReachEpisodes, start_episodes

AXIS_CODE = {"x": 0, "y": 1, "z": 2}


class LocalReachEnv(ReachEpisodes, VecEnv):
    """``num_envs`` grounded folds of ``spec.k`` joints, each reaching a goal drawn in its base frame.

    Observation group ``"policy"`` [num_envs, 3k+12] (see :mod:`modsnake_warp.kernels.observations`), all in the
    fold's base frame. Actions [num_envs, k]: joint-target deltas (or absolute targets), clipped inside the
    limits. Episodes last ``cfg.episode_s``; every termination is a time-out (``extras["time_outs"]``); success
    is the tip within ``cfg.success_threshold`` of the goal at the last step. Goals and start poses come from a
    per-world random stream of ``seed``, so world w sees the same goals whatever the batch size.

    A subclass may simulate carrier folds under the policy's fold (:attr:`CARRIERS`, the policy's fold the last
    of the chain) and give them actions (:meth:`_carrier_action`) and the goal's per-step frame
    (:meth:`_goal_in_policy_fold`).
    """

    #: Folds simulated under the policy's fold (0: it is grounded).
    CARRIERS = 0

    def __init__(self, spec: SnakeSpec, cfg: ReachConfig | None = None, num_envs: int = 512, device: str = "cpu",
                 seed: int = 0):
        self.cfg = cfg or ReachConfig()
        self.fold_spec = spec.fold()
        F = self.CARRIERS + 1  # folds in the simulated chain, the policy's last
        self.spec = self.fold_spec.replace(n=F) if F > 1 else self.fold_spec
        self.sim = Sim(self.spec, num_envs, device)
        self.seed = int(seed)
        self.num_envs = num_envs
        k = self.fold_spec.k
        self.num_actions = k
        self.max_episode_length = self.cfg.episode_steps(self.spec.control_hz)
        self.device = self.sim.joint_q.device
        self.obs_dim = fold_obs_dim(k)
        W, D = num_envs, self.spec.dof
        wd = self.sim.device
        self._axes = wp.array([AXIS_CODE[self.spec.axis_of(j % k)] for j in range(D)], dtype=wp.int32, device=wd)
        # Per (world, fold) like ReuseEnv's local buffers; a carrier's rows are computed alongside, not used.
        self._raw_action = wp.zeros(W * D, dtype=float, device=wd)
        self._action = wp.zeros(W * D, dtype=float, device=wd)
        self._prev_action = wp.zeros(W * D, dtype=float, device=wd)
        self._goal = wp.zeros((W, 1), dtype=wp.vec3, device=wd)  # drawn in the mount frame
        self._obs = wp.zeros((W * F, self.obs_dim), dtype=float, device=wd)
        self._tip = wp.zeros((W, F), dtype=wp.vec3, device=wd)
        self._alloc_episode_buffers(points=F, point=F - 1)
        # Zero-copy torch views, bound once.
        self.raw_action = wp.to_torch(self._raw_action).view(W, F, k)
        self.obs = wp.to_torch(self._obs).view(W, F, self.obs_dim)[:, F - 1]
        self.goal = wp.to_torch(self._goal).view(W, 3)
        self.tip = wp.to_torch(self._tip).view(W, F, 3)[:, F - 1]
        self._init_carriers()
        self._reset(torch.ones(W, dtype=torch.bool, device=self.device))

    # ------------------------------------------------------------------ VecEnv API
    def step(self, actions: torch.Tensor):
        """Apply ``actions`` [num_envs, k] to the policy's fold (and a carrier's own to it), advance one control
        step; returns (obs, rewards, dones, extras)."""
        c = self.cfg
        self.raw_action[:, -1].copy_(actions.view(self.num_envs, self.num_actions))
        if self.CARRIERS:
            self.raw_action[:, 0].copy_(self._carrier_action())
        launch_apply_fold_actions(
            raw_action=self._raw_action, clip=c.action_clip, scale=c.action_scale, low=self.spec.target_low,
            high=self.spec.target_high, delta=c.action_mode == "delta", action=self._action,
            command=self.sim.command_wp, device=self.sim.device,
        )
        self.sim.step()
        self._observe()
        launch_compute_reach_rewards(
            dist=self._dist, action=self._action, k=self.spec.k, w_distance=c.w_distance,
            w_proximity=c.w_proximity, proximity_scale=c.proximity_scale, w_progress=c.w_progress,
            w_action_rate=c.w_action_rate, prev_dist=self._prev_dist, prev_action=self._prev_action,
            reward=self._reward, terms=self._terms, device=self.sim.device,
        )
        log = {f"/reward/{name}": self.terms[:, i].mean() for i, name in enumerate(REWARD_TERMS)}
        self._log_step(log)
        return self._finish_step(self.reward.clone(), log)

    def goal_in_mount(self) -> torch.Tensor:
        """Goals in the policy's fold's base frame [num_envs, 3] (the mount, for a grounded fold)."""
        return self.goal

    # ------------------------------------------------------------------ hooks (a carrier's)
    def _init_carriers(self) -> None:
        """The carriers' own buffers, before the first episode starts."""

    def _carrier_action(self) -> torch.Tensor:
        """The carrier folds' raw actions [num_envs, k] this step."""
        raise NotImplementedError

    def _goal_in_policy_fold(self) -> wp.array:
        """The goal in each simulated fold's current base frame [W, folds] (Warp), the kernel's input; a grounded
        fold's base is the mount the goal was drawn in."""
        return self._goal

    def _log_step(self, log: dict) -> None:
        """Extra per-step log terms."""

    # ------------------------------------------------------------------ internals
    def _observe(self) -> None:
        s = self.sim
        launch_compute_fold_observations(
            fold_base=s.fold_base_wp, fold_tip=s.fold_tip_wp, joint_q=s.joint_q_wp, joint_qd=s.joint_qd_wp,
            goal_in_base=self._goal_in_policy_fold(), action=self._action, k=self.spec.k, qd_scale=self.cfg.qd_scale,
            err_scale=self.cfg.err_scale, obs=self._obs, tip_in_base=self._tip, dist=self._dist, device=s.device,
        )

    def _reset(self, mask: torch.Tensor) -> None:
        start_episodes(self, mask, self._goal)
        self._observe()
        self.prev_dist[mask] = self.dist[mask]
        self.episode_length_buf[mask] = 0
