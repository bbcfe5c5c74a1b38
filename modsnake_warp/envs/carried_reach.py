"""CarriedReachEnv: layer 1 on a moving base, the fold riding on the tip of a scripted carrier fold."""

from __future__ import annotations

import math

import torch
import warp as wp

from ..kernels.fold_frames import launch_express_points_in_folds
from .local_reach import LocalReachEnv


class CarriedReachEnv(LocalReachEnv):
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

    Observation ``"policy"`` [num_envs, 3k+12] and actions [num_envs, k] as LocalReachEnv's (whose step, reward and
    reset code this env runs, through its carrier hooks); held-out evaluation of the policy runs on the grounded
    fold (``ReachConfig.held_out`` switches the base motion off).
    """

    CARRIERS = 1

    def _init_carriers(self) -> None:
        W, k, wd = self.num_envs, self.fold_spec.k, self.sim.device
        self._carrier_joints = k
        self._carrier_wave = wp.zeros(W * k, dtype=wp.vec4, device=wd)
        self._goal_in_fold = wp.zeros((W, 2), dtype=wp.vec3, device=wd)
        self.wave = wp.to_torch(self._carrier_wave).view(W, k, 4)
        self.goal_in_fold = wp.to_torch(self._goal_in_fold).view(W, 2, 3)
        self.command = self.sim.command.view(W, 2, k)

    def carrier_target(self, steps: torch.Tensor) -> torch.Tensor:
        """The carrier's joint targets [num_envs, k] after ``steps`` [num_envs] control steps of its episode [rad]."""
        t = (steps.to(self.wave.dtype) / self.spec.control_hz).unsqueeze(1)
        q0, amp, freq, phase = self.wave.unbind(-1)
        fade = (1.0 - t / self.cfg.base_motion_s).clamp(min=0.0)
        return q0 + amp * fade * (torch.sin(2.0 * math.pi * freq * t + phase) - torch.sin(phase))

    def goal_in_mount(self) -> torch.Tensor:
        """Goals in the fold's current base frame [num_envs, 3] (its mount is the carrier's tip)."""
        return self.goal_in_fold[:, 1]

    # ------------------------------------------------------------------ LocalReachEnv's hooks
    def _carrier_action(self) -> torch.Tensor:
        """The carrier's raw action [num_envs, k] that moves its command to this step's target."""
        c = self.cfg
        target = self.carrier_target(self.episode_length_buf + 1)
        if c.action_mode == "delta":
            return (target - self.command[:, 0]) / c.action_scale
        mid, half = 0.5 * (self.spec.target_low + self.spec.target_high), 0.5 * (self.spec.target_high - self.spec.target_low)
        return (target - mid) / half * c.action_clip

    def _goal_in_policy_fold(self) -> wp.array:
        """The world-fixed goal in every fold's current base frame (the carrier's row is not used)."""
        s = self.sim
        launch_express_points_in_folds(fold_base=s.fold_base_wp, points=self._goal_world,
                                       points_in_fold=self._goal_in_fold, device=s.device)
        return self._goal_in_fold

    def _log_step(self, log: dict) -> None:
        log["/base_speed"] = self.sim.joint_qd.view(self.num_envs, 2, -1)[:, 0].abs().amax(1).mean()
