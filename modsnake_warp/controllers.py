"""Classical controllers of the reach task, no learning: what a textbook method gets on the same snake.

:class:`ResolvedRateIK` is ``modsnake compare``'s method ``ik``: every control step one damped-least-squares
step of the whole chain from the measured joint angles toward the goal, sent as absolute joint targets through
:class:`~modsnake_warp.envs.FlatEnv`, so through the same clipping, slewing, gravity feed-forward and PD servos
the learned methods drive.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch
import warp as wp

from . import validate as v
from .kernels.ik import ik_scratch, launch_step_chain_ik


@dataclass(kw_only=True)
class IKConfig:
    """Settings of the damped-least-squares step (see :func:`~modsnake_warp.kernels.ik.step_chain_ik`)."""

    damping: float = 0.05  # lambda of J^T (J J^T + lambda^2 I)^-1: step size near singular poses [m]
    max_error: float = 0.1  # the task-space error one step aims at is clipped to this length [m]
    gain: float = 1.0  # fraction of the step taken [-]
    iterations: int = 5  # DLS iterations per control step, from the measured angles each time (validation goals,
    #                      300, 2 s: 1 iteration 98.0 / 100 / 18.7 % on 2 / 4 / 8 folds, 5: 100 % on 2, 3, 4, 6, 8) [-]

    def __post_init__(self):
        v.positive("IKConfig.damping", self.damping)
        v.positive("IKConfig.max_error", self.max_error)
        v.positive("IKConfig.gain", self.gain)
        v.at_most("IKConfig.gain", self.gain, 2.0)
        v.int_in_range("IKConfig.iterations", self.iterations, 1, 1000)
        v.at_most("IKConfig.damping", self.damping, 10.0)
        v.at_most("IKConfig.max_error", self.max_error, 100.0)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


class ResolvedRateIK:
    """Drives a :class:`~modsnake_warp.envs.FlatEnv` whose task has ``action_mode="absolute"``: ``act(obs)``
    returns the absolute action [num_envs, n*k] whose joint targets are one DLS step from the measured angles
    toward each world's goal (mount frame). The observation is not used: the controller reads the env's state."""

    def __init__(self, env, cfg: IKConfig | None = None):
        if env.cfg.action_mode != "absolute":
            raise v.ConfigError(f"ReachConfig.action_mode: got {env.cfg.action_mode!r}, allowed: 'absolute' for "
                                "the ik controller (it sends joint targets)")
        self.env, self.cfg = env, cfg or IKConfig()
        s = env.sim
        self._q = wp.zeros_like(s.joint_q_wp)
        self._tip = wp.zeros(env.num_envs, dtype=wp.vec3, device=s.device)
        self._scratch = ik_scratch(self._q.shape[0], s.device)  # one DLS launch every control step
        self.q = wp.to_torch(self._q).view(env.num_envs, -1)
        sp = env.spec
        self._mid, self._half = 0.5 * (sp.target_low + sp.target_high), 0.5 * (sp.target_high - sp.target_low)

    def act(self, obs=None) -> torch.Tensor:
        """The absolute action of this control step (``obs`` ignored)."""
        env, c, sp = self.env, self.cfg, self.env.spec
        launch_step_chain_ik(
            q_in=env.sim.joint_q_wp, axes=env._axes, goal=env._goal_mount.flatten(), link_length=sp.link_length,
            damping=c.damping, max_error=c.max_error, gain=c.gain, low=sp.target_low, high=sp.target_high,
            iterations=c.iterations, q_out=self._q, tip=self._tip, scratch=self._scratch, device=env.sim.device,
        )
        return (self.q - self._mid) / self._half * env.cfg.action_clip
