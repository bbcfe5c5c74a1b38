"""Experiment (issue 14's lead): train the fold policy on a moving, compliant base instead of a grounded one.

    python benchmarks/carried_fold.py --out runs/carried_fold [--iterations 300] [--num-envs 1024]
                                      [--carrier-scale 0.5] [--switch-s 0.5] [--hidden 128 128]

The policy's fold sits on a carrier: an identical fold below it whose drives hold random targets (within
``carrier_scale`` of the target range), redrawn on average every ``switch_s`` seconds, so the policy's base
swings, and the policy's own motion pushes the compliant carrier back, as on every fold but the first of the
servo snake. Everything else is the local task: the goal is drawn in the fold's base frame from uniform fold
angles (with the local preset's near-mount curriculum), observations, actions and rewards are the local env's
kernels on the policy's fold, PPO is the local preset's (network ``--hidden``). The result is a fold policy
directory (``modsnake eval`` / ``train global --local`` read it), then the script reports its validation success
on the grounded fold (on ``--goals``, validation by default; ``modsnake eval --policy OUT`` gives the held-out figure) and theta = 0 on the 2/3/4-fold servo snake (``benchmarks/fold_settling.py``'s figures,
validation goals) into OUT/carried_fold.json.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import torch
import warp as wp
from rsl_rl.env import VecEnv

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # benchmarks/fold_settling.py, when run as a script
from design_goals import add_goals_flag, goal_seed  # noqa: E402
from fold_settling import settle_stats  # noqa: E402

from modsnake_warp.envs import ReachConfig  # noqa: E402
from modsnake_warp.envs.episodes import ReachEpisodes  # noqa: E402
from modsnake_warp.kernels.observations import fold_obs_dim, launch_compute_fold_observations  # noqa: E402
from modsnake_warp.kernels.rewards import REWARD_TERMS, launch_compute_reach_rewards  # noqa: E402
from modsnake_warp.kernels.targets import launch_apply_fold_actions  # noqa: E402
from modsnake_warp.sim import Sim  # noqa: E402
from modsnake_warp.spec import SnakeSpec  # noqa: E402


def fold_tip_torch(q: torch.Tensor, axes: list[str], link_length: float) -> torch.Tensor:
    """q [B, k] -> the fold tip [B, 3] in the fold's base frame (each link along its own +x after its joint)."""
    B = q.shape[0]
    R = torch.eye(3, dtype=q.dtype).expand(B, 3, 3).clone()
    p = torch.zeros(B, 3, dtype=q.dtype)
    for j, ax in enumerate(axes):
        c, s = torch.cos(q[:, j]), torch.sin(q[:, j])
        Rj = torch.zeros(B, 3, 3, dtype=q.dtype)
        a, b = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[ax]  # the plane the joint turns
        other = 3 - a - b
        Rj[:, other, other] = 1.0
        Rj[:, a, a], Rj[:, a, b], Rj[:, b, a], Rj[:, b, b] = c, -s, s, c
        R = R @ Rj
        p = p + R[:, :, 0] * link_length
    return p


class CarriedFoldEnv(ReachEpisodes, VecEnv):
    """``num_envs`` folds of ``fold_spec`` (the policy's), each on a carrier fold with random held targets."""

    def __init__(self, fold_spec: SnakeSpec, cfg: ReachConfig, num_envs: int, seed: int, carrier_scale: float,
                 switch_s: float, device: str = "cpu"):
        self.fold_spec = fold_spec.fold()
        self.spec = self.fold_spec.replace(n=2)  # carrier + the policy's fold: what the episode API checks
        self.cfg = cfg
        self.sim = Sim(self.spec, num_envs, device)
        self.num_envs, self.num_actions = num_envs, self.fold_spec.k
        self.max_episode_length = cfg.episode_steps(self.spec.control_hz)
        self.device = self.sim.joint_q.device
        self.carrier_scale = carrier_scale
        self.switch_p = 1.0 / max(1.0, switch_s * self.spec.control_hz)  # per control step
        self.gen = torch.Generator().manual_seed(seed)
        W, k, wd = num_envs, self.fold_spec.k, self.sim.device
        D = fold_obs_dim(k)
        self._raw_action = wp.zeros(W * 2 * k, dtype=float, device=wd)
        self._action = wp.zeros(W * 2 * k, dtype=float, device=wd)
        self._prev_action = wp.zeros(W * 2 * k, dtype=float, device=wd)
        self._goal = wp.zeros((W, 2), dtype=wp.vec3, device=wd)
        self._obs = wp.zeros((W * 2, D), dtype=float, device=wd)
        self._tip = wp.zeros((W, 2), dtype=wp.vec3, device=wd)
        self._alloc_episode_buffers(points=2, point=1)  # reach point 1: the policy's fold (the carrier's unused)
        self.raw_action = wp.to_torch(self._raw_action).view(W, 2, k)
        self.action_all = wp.to_torch(self._action).view(W, 2, k)
        self.prev_action_all = wp.to_torch(self._prev_action).view(W, 2, k)
        self.obs = wp.to_torch(self._obs).view(W, 2, D)[:, 1]  # the policy's fold
        self.goal = wp.to_torch(self._goal).view(W, 2, 3)
        self._reset(torch.ones(W, dtype=torch.bool, device=self.device))

    def _uniform(self, n: int, k: int, scale: float) -> torch.Tensor:
        lo, hi = scale * self.spec.target_low, scale * self.spec.target_high
        return lo + (hi - lo) * torch.rand(n, k, generator=self.gen)

    def _carrier_targets(self, n: int) -> torch.Tensor:
        return self._uniform(n, self.fold_spec.k, self.carrier_scale)

    def _draw_goals(self, n: int) -> torch.Tensor:
        c, k = self.cfg, self.fold_spec.k
        axes = [self.fold_spec.axis_of(j) for j in range(k)]
        goal = fold_tip_torch(self._uniform(n, k, c.goal_q_scale), axes, self.fold_spec.link_length)
        if c.near_goal_fraction > 0.0:  # the local env's curriculum: redraw some goals until they lie near the mount
            near = torch.rand(n, generator=self.gen) < c.near_goal_fraction
            for _ in range(15):
                redo = near & (goal.norm(dim=1) >= c.near_goal_radius)
                if not redo.any():
                    break
                goal[redo] = fold_tip_torch(self._uniform(int(redo.sum()), k, c.goal_q_scale), axes,
                                            self.fold_spec.link_length)
        return goal

    def _reset(self, mask: torch.Tensor) -> None:
        n, k = int(mask.sum()), self.fold_spec.k
        if n == 0:
            return
        wp.to_torch(self._episode)[mask] += 1
        q = self._uniform(n, 2 * k, self.cfg.init_q_scale)
        self.sim.reset(mask, q)
        cmd = self.sim.command[mask]
        cmd[:, :k] = self._carrier_targets(n)  # the carrier's drives head for their targets from the first step
        self.sim.command[mask] = cmd
        self.goal[mask, 1] = self._draw_goals(n).to(self.goal)
        self.action_all[mask] = 0.0
        self.prev_action_all[mask] = 0.0
        self._observe()
        self.prev_dist[mask] = self.dist[mask]
        self.episode_length_buf[mask] = 0

    def _observe(self) -> None:
        s = self.sim
        launch_compute_fold_observations(
            fold_base=s.fold_base_wp, fold_tip=s.fold_tip_wp, joint_q=s.joint_q_wp, joint_qd=s.joint_qd_wp,
            goal_in_base=self._goal, action=self._action, k=self.fold_spec.k, qd_scale=self.cfg.qd_scale,
            err_scale=self.cfg.err_scale, obs=self._obs, tip_in_base=self._tip, dist=self._dist, device=s.device,
        )

    def step(self, actions: torch.Tensor):
        """Apply the policy's fold actions [num_envs, k]; the carrier keeps (or redraws) its targets."""
        k, c = self.fold_spec.k, self.cfg
        self.raw_action[:, 1] = actions.view(self.num_envs, k)
        self.raw_action[:, 0] = 0.0
        switch = torch.rand(self.num_envs, generator=self.gen) < self.switch_p
        if switch.any():
            cmd = self.sim.command[switch]
            cmd[:, :k] = self._carrier_targets(int(switch.sum()))
            self.sim.command[switch] = cmd
        launch_apply_fold_actions(
            raw_action=self._raw_action, clip=c.action_clip, scale=c.action_scale, low=self.spec.target_low,
            high=self.spec.target_high, delta=c.action_mode == "delta", action=self._action,
            command=self.sim.command_wp, device=self.sim.device,
        )
        self.sim.step()
        self._observe()
        launch_compute_reach_rewards(
            dist=self._dist, action=self._action, k=k, w_distance=c.w_distance, w_proximity=c.w_proximity,
            proximity_scale=c.proximity_scale, w_progress=c.w_progress, w_action_rate=c.w_action_rate,
            prev_dist=self._prev_dist, prev_action=self._prev_action, reward=self._reward, terms=self._terms,
            device=self.sim.device,
        )
        log = {f"/reward/{name}": self.terms[:, i].mean() for i, name in enumerate(REWARD_TERMS)}
        return self._finish_step(self.reward.clone(), log)


def main():
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    p.add_argument("--out", required=True)
    p.add_argument("--iterations", type=int, default=300)
    p.add_argument("--num-envs", type=int, default=1024)
    p.add_argument("--carrier-scale", type=float, default=0.5, help="carrier targets within this share of the range")
    p.add_argument("--switch-s", type=float, default=0.5, help="mean time between carrier target changes [s]")
    p.add_argument("--hidden", type=int, nargs="+", default=[128, 128])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--episodes", type=int, default=300, help="goals per theta = 0 figure")
    add_goals_flag(p)
    args = p.parse_args()

    from modsnake_warp.envs import LocalReachEnv
    from modsnake_warp.evaluate import run_episodes
    from modsnake_warp.policy_io import load_policy_dir, write_json
    from modsnake_warp.runtime import setup_runtime
    from modsnake_warp.train.ppo import PPOTrainer
    from modsnake_warp.train.presets import load_preset

    setup_runtime("cpu")
    torch.manual_seed(args.seed)
    preset = load_preset("local")
    cfg = ReachConfig.from_dict({**ReachConfig().to_dict(), **preset["reach"]})
    runner = json.loads(json.dumps(preset["runner"]))
    runner["actor"]["hidden_dims"] = runner["critic"]["hidden_dims"] = list(args.hidden)
    fold = SnakeSpec(n=1)
    env = CarriedFoldEnv(fold, cfg, args.num_envs, args.seed, args.carrier_scale, args.switch_s)
    trainer = PPOTrainer(env, runner)

    def progress(tr, info):
        if info["iteration"] % 10 == 0:
            print(f"[carried] it {info['iteration']:4d}  steps {info['env_steps'] / 1e6:6.2f}M  train-success "
                  f"{info['train_success']}  {info['wall_s']:.0f}s", flush=True)

    trainer.learn(args.iterations, on_iteration=progress)
    os.makedirs(args.out, exist_ok=True)
    trainer.runner.export_policy_to_jit(args.out, "policy.pt")
    write_json(os.path.join(args.out, "spec.json"), fold.to_dict())
    write_json(os.path.join(args.out, "config.json"), {
        "stage": "local", "reach": cfg.to_dict(), "runner": runner,
        "carried_fold": {"carrier_scale": args.carrier_scale, "switch_s": args.switch_s,
                         "iterations": args.iterations, "num_envs": args.num_envs, "seed": args.seed}})
    local = load_policy_dir(args.out)

    def grounded(seed):
        genv = LocalReachEnv(fold, cfg.held_out(), num_envs=1000, seed=seed)
        with torch.inference_mode():
            return run_episodes(genv, lambda obs: local.policy(obs["policy"]))["success_rate"]

    res = {"command": " ".join(sys.argv), "env_steps": args.iterations * args.num_envs * runner["num_steps_per_env"],
           "goals": args.goals, "grounded_success": grounded(goal_seed(args.goals)),
           "theta0": [settle_stats(local, n, episodes=args.episodes, seed=goal_seed(args.goals)) for n in (2, 3, 4)]}
    write_json(os.path.join(args.out, "carried_fold.json"), res)
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
