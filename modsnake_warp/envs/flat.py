"""FlatEnv: the single-policy baseline (the paper's "DPPO"), one policy acting on all n*k joints directly."""

from __future__ import annotations

import torch

from ..kernels.rewards import REWARD_TERMS
from ..kernels.targets import launch_apply_fold_actions
from ..spec import SnakeSpec
from .base import SnakeReachBase
from .config import ReachConfig


class FlatEnv(SnakeReachBase):
    """The n-fold snake, same task, goals, reward terms and success rule as :class:`ReuseEnv`, but the action
    [num_envs, n*k] is every joint's target delta (``task.action_mode`` / ``action_scale``), one control step
    per env step. The observation is the global one with the previous action in place of theta."""

    def __init__(self, spec: SnakeSpec, task: ReachConfig | None = None, num_envs: int = 512, device: str = "cpu",
                 seed: int = 0):
        super().__init__(spec, task or ReachConfig(), num_envs, device, seed, action_per_fold=spec.k)
        self.num_actions = spec.dof
        self.max_episode_length = self.cfg.episode_steps(spec.control_hz, spec.n)
        self.control_steps_per_step = 1
        self._reset(torch.ones(num_envs, dtype=torch.bool, device=self.device))

    def step(self, actions: torch.Tensor):
        """Apply joint-target actions [num_envs, n*k] and advance one control step."""
        s, c = self.sim, self.cfg
        self.policy_action.copy_(actions.view(self.num_envs, -1))
        # The clipped action is written back in place: the observation's previous-action slot.
        launch_apply_fold_actions(
            raw_action=self._policy_action, clip=c.action_clip, scale=c.action_scale, low=self.spec.target_low,
            high=self.spec.target_high, delta=c.action_mode == "delta", action=self._policy_action, command=s.command_wp,
            device=s.device,
        )
        s.step()
        self._observe_global()
        self._global_reward()
        log = {f"/reward/{t}": self.terms[:, i].mean() for i, t in enumerate(REWARD_TERMS)}
        return self._finish_step(self.reward.clone(), log)
