"""CarriedReachEnv: layer 1 on a moving base, the fold riding on the tip of a scripted carrier fold."""

from __future__ import annotations

import math

import torch
import warp as wp
from rsl_rl.env import VecEnv

from ..kernels.fold_frames import launch_express_points_in_folds
from ..kernels.observations import fold_obs_dim, launch_compute_fold_observations
from ..kernels.rewards import REWARD_TERMS, launch_compute_reach_rewards
from ..kernels.targets import launch_apply_fold_actions
from ..sim import Sim
from ..spec import SnakeSpec
from .config import ReachConfig
from .episodes import ReachEpisodes, start_episodes
from .local_reach import AXIS_CODE


class CarriedReachEnv(ReachEpisodes, VecEnv):
    """``num_envs`` two-fold snakes: fold 1 is the policy's fold, fold 0 a carrier that moves its base.

    What a fold of the stack meets and a grounded fold never does: its base moves (and tilts it against
    gravity) while it reaches. Each episode the carrier starts at a random pose (angles ~ U(target range)) and
    every carrier joint swings about it, ``amp * (sin(2 pi f t + phase) - sin(phase))`` with amp ~ U(±
    ``cfg.base_motion``) and f ~ U(:data:`~modsnake_warp.envs.episodes.CARRIER_FREQUENCY_RANGE`), faded out
    linearly by ``cfg.base_motion_s``, so the base is back at its start pose when the episode is judged. The goal is
    drawn as in :class:`~modsnake_warp.envs.LocalReachEnv` from that start pose and stays put in the world; the
    policy sees it, as every observation, in the fold's current base frame. The physics is that of fold 1 of a
    two-fold snake: the same gains as a grounded fold (the last fold carries only itself), but a base that
    accelerates.

    The carrier's command moves as the fold's own actions do, at most ``action_scale * action_clip`` per control
    step (5 rad/s by default): a faster swing (0.6 rad above about 1.2 Hz, 0.9 rad above about 0.8 Hz) is
    slew-limited, so its effective amplitude is smaller than ``base_motion``; it is back at its start pose all the
    same once the swing has faded.

    Observation ``"policy"`` [num_envs, 3k+12] and actions [num_envs, k] as LocalReachEnv's; held-out evaluation
    of the policy runs on the grounded fold (``ReachConfig.held_out`` switches the base motion off).
    """

    def __init__(self, spec: SnakeSpec, cfg: ReachConfig | None = None, num_envs: int = 512, device: str = "cpu",
                 seed: int = 0):
        self.cfg = cfg or ReachConfig()
        self.fold_spec = spec.fold()
        self.spec = self.fold_spec.replace(n=2)  # the simulated chain: carrier + fold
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
        self._carrier_joints = k
        self._carrier_wave = wp.zeros(W * k, dtype=wp.vec4, device=wd)
        self._axes = wp.array([AXIS_CODE[self.spec.axis_of(j % k)] for j in range(D)], dtype=wp.int32, device=wd)
        # Per (world, fold) like ReuseEnv's local buffers; the carrier's row is computed alongside and not used.
        self._raw_action = wp.zeros(W * D, dtype=float, device=wd)
        self._action = wp.zeros(W * D, dtype=float, device=wd)
        self._prev_action = wp.zeros(W * D, dtype=float, device=wd)
        self._goal_mount = wp.zeros((W, 1), dtype=wp.vec3, device=wd)
        self._goal_in_fold = wp.zeros((W, 2), dtype=wp.vec3, device=wd)
        self._obs_rows = wp.zeros((W * 2, self.obs_dim), dtype=float, device=wd)
        self._tip = wp.zeros((W, 2), dtype=wp.vec3, device=wd)
        self._alloc_episode_buffers(points=2, point=1)
        # Zero-copy torch views, bound once.
        self.raw_action = wp.to_torch(self._raw_action).view(W, 2, k)
        self.obs = wp.to_torch(self._obs_rows).view(W, 2, self.obs_dim)[:, 1]
        self.wave = wp.to_torch(self._carrier_wave).view(W, k, 4)
        self.goal_in_fold = wp.to_torch(self._goal_in_fold).view(W, 2, 3)
        self.command = self.sim.command.view(W, 2, k)
        self._reset(torch.ones(W, dtype=torch.bool, device=self.device))

    # ------------------------------------------------------------------ VecEnv API
    def step(self, actions: torch.Tensor):
        """Apply ``actions`` [num_envs, k] to the fold, move the carrier, advance one control step."""
        c = self.cfg
        self.raw_action[:, 1].copy_(actions.view(self.num_envs, self.num_actions))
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
        log["/base_speed"] = self.sim.joint_qd.view(self.num_envs, 2, -1)[:, 0].abs().amax(1).mean()
        return self._finish_step(self.reward.clone(), log)

    def carrier_target(self, steps: torch.Tensor) -> torch.Tensor:
        """The carrier's joint targets [num_envs, k] after ``steps`` [num_envs] control steps of its episode [rad]."""
        t = (steps.to(self.wave.dtype) / self.spec.control_hz).unsqueeze(1)
        q0, amp, freq, phase = self.wave.unbind(-1)
        fade = (1.0 - t / self.cfg.base_motion_s).clamp(min=0.0)
        return q0 + amp * fade * (torch.sin(2.0 * math.pi * freq * t + phase) - torch.sin(phase))

    def goal_in_mount(self) -> torch.Tensor:
        """Goals in the fold's current base frame [num_envs, 3] (its mount is the carrier's tip)."""
        return self.goal_in_fold[:, 1]

    # ------------------------------------------------------------------ internals
    def _carrier_action(self) -> torch.Tensor:
        """The carrier's raw action [num_envs, k] that moves its command to this step's target."""
        c = self.cfg
        target = self.carrier_target(self.episode_length_buf + 1)
        if c.action_mode == "delta":
            return (target - self.command[:, 0]) / c.action_scale
        mid, half = 0.5 * (self.spec.target_low + self.spec.target_high), 0.5 * (self.spec.target_high - self.spec.target_low)
        return (target - mid) / half * c.action_clip

    def _observe(self) -> None:
        s = self.sim
        launch_express_points_in_folds(fold_base=s.fold_base_wp, points=self._goal_world,
                                       points_in_fold=self._goal_in_fold, device=s.device)
        launch_compute_fold_observations(
            fold_base=s.fold_base_wp, fold_tip=s.fold_tip_wp, joint_q=s.joint_q_wp, joint_qd=s.joint_qd_wp,
            goal_in_base=self._goal_in_fold, action=self._action, k=self.spec.k, qd_scale=self.cfg.qd_scale,
            err_scale=self.cfg.err_scale, obs=self._obs_rows, tip_in_base=self._tip, dist=self._dist, device=s.device,
        )

    def _reset(self, mask: torch.Tensor) -> None:
        start_episodes(self, mask, self._goal_mount)
        self._observe()
        self.prev_dist[mask] = self.dist[mask]
        self.episode_length_buf[mask] = 0
