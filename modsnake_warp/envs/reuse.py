"""ReuseEnv: layer 2, a global theta policy over the frozen local fold policy reused on every fold."""

from __future__ import annotations

import torch
import warp as wp

from ..controllers import IKConfig
from ..kernels.ik import ik_scratch, launch_eval_fold_tips_of_angles, launch_step_chain_ik
from ..kernels.observations import fold_obs_dim, launch_compute_fold_observations
from ..kernels.rewards import REWARD_TERMS, launch_compute_reach_rewards
from ..kernels.targets import launch_apply_fold_actions
from ..kernels.theta import Anchor, launch_decode_theta, launch_modulate_local_actions
from ..spec import SnakeSpec
from ..validate import ConfigError
from .base import SnakeReachBase
from .config import ReachConfig, ReuseConfig


class ReuseEnv(SnakeReachBase):
    """The n-fold snake driven by one frozen local policy on every fold, steered by a global theta policy.

    Action [num_envs, n * P] = theta in [-1, 1] per fold (see :mod:`modsnake_warp.kernels.theta`): a sub-goal
    in the fold's current base frame, optionally a gain and a residual on the local action. Each global step
    runs ``reuse.decimation`` control steps; in each, every fold's observation is built in its own base frame
    and the frozen local policy runs once on all ``num_envs * n`` rows. Reward per global step: the mean over
    its control steps of the global terms (last tip to goal) plus ``w_local`` times the folds' summed local
    terms (each fold's tip to its sub-goal).
    """

    def __init__(self, spec: SnakeSpec, local, task: ReachConfig | None = None, reuse: ReuseConfig | None = None,
                 num_envs: int = 512, device: str = "cpu", seed: int = 0):
        task = task or ReachConfig()
        self.reuse = reuse or ReuseConfig()
        local.check_fold_matches(spec)
        self.local_cfg = local.reach
        if self.local_cfg.action_mode == "absolute" and self.reuse.taper > 0:
            # The taper scales the local action toward 0: on absolute targets that is the joints' mid-range.
            raise ConfigError(f"ReuseConfig.taper: got {self.reuse.taper!r} for a local policy with absolute "
                              "actions, allowed: 0 (it scales delta actions)")
        self.local_policy = local.policy
        steps = task.episode_steps(spec.control_hz, spec.n)
        if steps % self.reuse.decimation:
            raise ConfigError(
                f"ReuseConfig.decimation: {self.reuse.decimation} does not divide the episode's {steps} control "
                f"steps, allowed: a divisor of {steps}"
            )
        self._theta_steps = round(self.reuse.theta_until * steps)  # control steps of an episode theta acts in
        if self._theta_steps < 1:
            raise ConfigError(
                f"ReuseConfig.theta_until: got {self.reuse.theta_until!r}, less than one of the episode's {steps} "
                f"control steps, allowed: at least {1 / steps:.4g}"
            )
        super().__init__(spec, task, num_envs, device, seed, self.reuse.theta_per_fold(spec.k))
        # theta of the steered (last) folds only; the rows of the others stay 0 in raw_theta
        self._steered = self.reuse.steered_folds(spec.n)
        self.num_actions = self._steered * self._per_fold
        self.theta = self.policy_action  # [num_envs, n * P] the decoded (clipped) theta: the same tensor
        self.max_episode_length = steps // self.reuse.decimation
        self.control_steps_per_step = self.reuse.decimation
        W, n, k = num_envs, spec.n, spec.k
        wd = self.sim.device
        self._raw_theta = wp.zeros_like(self._policy_action)
        self._raw_theta_now = wp.zeros_like(self._policy_action)  # what acts this control step (theta_until)
        self._subgoal = wp.zeros((W, n), dtype=wp.vec3, device=wd)
        # The "ik" / "ik_local" anchors' plan [W, n]: fold tips in the mount frame (ik) or each in its fold's planned
        # base frame (ik_local); the plan's angles [W*D] and tip [W].
        self._waypoint = wp.zeros((W, n), dtype=wp.vec3, device=wd)
        self._q_plan = wp.zeros(W * spec.dof, dtype=float, device=wd)
        self._ik_scratch = ik_scratch(W * spec.dof, wd)  # the plan runs every control step: allocate once
        self._plan_tip = wp.zeros(W, dtype=wp.vec3, device=wd)
        self._gain = wp.ones((W, n), dtype=float, device=wd)
        self._residual = wp.zeros(W * n * k, dtype=float, device=wd)
        self._local_obs = wp.zeros((W * n, fold_obs_dim(k)), dtype=float, device=wd)
        self._local_action = wp.zeros(W * n * k, dtype=float, device=wd)
        self._raw_action = wp.zeros(W * n * k, dtype=float, device=wd)
        self._tip_in_base = wp.zeros((W, n), dtype=wp.vec3, device=wd)
        self._sub_dist = wp.zeros((W, n), dtype=float, device=wd)
        self._prev_sub_dist = wp.zeros((W, n), dtype=float, device=wd)
        self._local_reward = wp.zeros((W, n), dtype=float, device=wd)
        self._local_terms = wp.zeros((W, n, len(REWARD_TERMS)), dtype=float, device=wd)
        self.raw_theta = wp.to_torch(self._raw_theta).view(W, -1)
        self.raw_theta_now = wp.to_torch(self._raw_theta_now).view(W, -1)
        self.local_obs = wp.to_torch(self._local_obs)
        self.local_action = wp.to_torch(self._local_action).view(W * n, k)
        self.subgoal = wp.to_torch(self._subgoal).view(W, n, 3)
        self.waypoint = wp.to_torch(self._waypoint).view(W, n, 3)
        self.sub_dist = wp.to_torch(self._sub_dist)
        self.local_reward = wp.to_torch(self._local_reward)
        self.local_terms = wp.to_torch(self._local_terms)
        self._reset(torch.ones(W, dtype=torch.bool, device=self.device))

    def step(self, actions: torch.Tensor):
        """Apply theta ``actions`` [num_envs, m*P] of the last m = ``reuse.steered_folds(n)`` folds; run
        ``decimation`` control steps of the frozen local policy."""
        s, lc, r = self.sim, self.local_cfg, self.reuse
        self.raw_theta[:, (self.spec.n - self._steered) * self._per_fold:].copy_(actions.view(self.num_envs, -1))
        total = torch.zeros(self.num_envs, device=self.device)
        global_terms = torch.zeros(len(REWARD_TERMS), device=self.device)
        local_terms = torch.zeros(len(REWARD_TERMS), device=self.device)
        for sub in range(r.decimation):
            if r.plans and r.plan_every:
                # Per world, counted from its own episode start (a world restarted after diverging keeps its
                # rhythm); every step at the default plan_every = 1. Step 0 was planned by the reset.
                t = self.episode_length_buf * r.decimation + sub
                due = (t % r.plan_every == 0) & (t > 0)
                if bool(due.any()):
                    self._plan(None if bool(due.all()) else due)
            # Decoded every control step: the offsets hold for the global step, the anchors (the goal seen from
            # each fold's moving base) follow the snake instead of lagging a global step behind.
            self._decode_theta(self._theta_in_force(sub))
            self._observe_local()
            with torch.inference_mode():
                self.local_action.copy_(self.local_policy(self.local_obs))
            launch_modulate_local_actions(
                local_action=self._local_action, gain=self._gain, residual=self._residual, sub_dist=self._sub_dist,
                k=self.spec.k, taper=r.taper, action=self._raw_action, device=s.device,
            )
            launch_apply_fold_actions(
                raw_action=self._raw_action, clip=lc.action_clip, scale=lc.action_scale, low=self.spec.target_low,
                high=self.spec.target_high, delta=lc.action_mode == "delta", action=self._action,
                command=s.command_wp, device=s.device,
            )
            s.step()
            self._observe_local()
            launch_compute_reach_rewards(
                dist=self._sub_dist, action=self._action, k=self.spec.k, w_distance=lc.w_distance,
                w_proximity=lc.w_proximity, proximity_scale=lc.proximity_scale, w_progress=lc.w_progress,
                w_action_rate=lc.w_action_rate, prev_dist=self._prev_sub_dist, prev_action=self._prev_action,
                reward=self._local_reward, terms=self._local_terms, device=s.device,
            )
            self._observe_global()
            self._global_reward(roll_action=False)
            total += self.reward + r.w_local * self.local_reward.sum(1)
            global_terms += self.terms.mean(0)
            local_terms += self.local_terms.sum(1).mean(0)
        wp.copy(self._prev_policy_action, self._policy_action)
        log = {f"/reward/{t}": global_terms[i] / r.decimation for i, t in enumerate(REWARD_TERMS)}
        log.update({f"/reward/local_{t}": r.w_local * local_terms[i] / r.decimation for i, t in enumerate(REWARD_TERMS)})
        log["/subgoal_distance"] = self.sub_dist.mean()
        return self._finish_step(total / r.decimation, log)

    def _theta_in_force(self, sub: int) -> wp.array:
        """The raw theta that acts at control step ``sub`` of this global step: the policy's, zeroed in the worlds
        past their episode's first ``reuse.theta_until`` share of control steps (none, when it is 1)."""
        r = self.reuse
        if self._theta_steps >= self.max_episode_length * r.decimation:
            return self._raw_theta
        past = self.episode_length_buf * r.decimation + sub >= self._theta_steps  # [W], per world's own episode
        # a product, not a masked write behind past.any(): no host sync per control step on a GPU
        torch.mul(self.raw_theta, (~past).unsqueeze(1).to(self.raw_theta.dtype), out=self.raw_theta_now)
        return self._raw_theta_now

    def _plan(self, mask: torch.Tensor | None = None) -> None:
        """The "ik" / "ik_local" anchors' plan of the worlds in ``mask`` [W] bool (all if None): the whole chain's
        damped-least-squares solution for the goal from the measured joint angles (a fresh episode's start pose),
        with :class:`~modsnake_warp.controllers.IKConfig`'s step settings; its fold tips in the mount frame (ik) or
        each in its fold's planned base frame (ik_local)."""
        sp, s, ik = self.spec, self.sim, IKConfig()
        if mask is not None:
            kept = self.waypoint.clone()
        launch_step_chain_ik(
            q_in=s.joint_q_wp, axes=self._axes, goal=self._goal_mount.flatten(), link_length=sp.link_length,
            damping=ik.damping, max_error=ik.max_error, gain=ik.gain, low=sp.target_low, high=sp.target_high,
            iterations=self.reuse.plan_iterations, k=sp.k, chord=self.reuse.plan_chord,
            chord_gain=self.reuse.plan_chord_gain, q_out=self._q_plan, tip=self._plan_tip, scratch=self._ik_scratch,
            device=s.device,
        )
        launch_eval_fold_tips_of_angles(q=self._q_plan, axes=self._axes, k=sp.k, link_length=sp.link_length,
                                        in_fold=self.reuse.anchor_code == Anchor.IK_LOCAL, fold_tip=self._waypoint,
                                        device=s.device)
        if mask is not None:
            self.waypoint[~mask] = kept[~mask]

    def _decode_theta(self, raw: wp.array) -> None:
        r = self.reuse
        launch_decode_theta(
            raw_theta=raw, fold_base=self.sim.fold_base_wp, goal_world=self._goal_world, waypoint=self._waypoint,
            k=self.spec.k,
            has_gain=r.has_gain, has_residual=r.has_residual, anchor_goal=r.anchor_code,
            reach=0.95 * self.spec.k * self.spec.link_length, subgoal_scale=r.subgoal_scale,
            gain_scale=r.gain_scale, residual_scale=r.residual_scale, theta=self._policy_action, subgoal=self._subgoal,
            gain=self._gain, residual=self._residual, segment=r.segment, device=self.sim.device,
        )

    def _observe_local(self) -> None:
        s, lc = self.sim, self.local_cfg
        launch_compute_fold_observations(
            fold_base=s.fold_base_wp, fold_tip=s.fold_tip_wp, joint_q=s.joint_q_wp, joint_qd=s.joint_qd_wp,
            goal_in_base=self._subgoal, action=self._action, k=self.spec.k, qd_scale=lc.qd_scale,
            err_scale=lc.err_scale, obs=self._local_obs, tip_in_base=self._tip_in_base, dist=self._sub_dist,
            device=s.device,
        )

    def _on_reset(self, mask: torch.Tensor) -> None:
        if not hasattr(self, "_subgoal"):
            return  # first reset inside the base constructor runs before the reuse buffers exist
        if self.reuse.plans:
            self._plan(mask)
        # Sub-goals of a fresh episode: the anchors of a zero theta.
        self._decode_theta(self._policy_action)
        self._observe_local()
        wp.to_torch(self._prev_sub_dist)[mask] = self.sub_dist[mask]
