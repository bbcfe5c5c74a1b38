"""Where the frozen fold policy fails on the n-fold snake with theta = 0: each fold's own sub-goal, and motion.

    python benchmarks/fold_settling.py --local DIR [--folds 3] [--episode-s 2] [--local-gain 1.0]
                                       [--episodes 300] [--goals validation|held-out] [--anchor elbow]
                                       [--taper M] [--stagger T] [--freeze-after T]

At the end of theta = 0 episodes (the sub-goal anchors alone) prints per fold: the share of episodes whose fold
tip is within the success threshold of its own sub-goal, the median largest joint rate of the fold, and how many
episodes miss the global goal while the last fold still moves (a fold that settles short of its sub-goal and
one that never settles are different failures). ``--local-gain`` scales every fold's local action (theta's gain
entry), to see whether slower local policies settle.
"""

from __future__ import annotations

import argparse
import json

from modsnake_warp.envs.config import ANCHORS
from modsnake_warp.evaluate import add_goals_flag, goal_seed, reach_relative_threshold

MOVING = 0.1  # a fold "still moves" when its largest joint rate exceeds this [rad/s]


def build_parser() -> argparse.ArgumentParser:
    """The script's flags (a function so tests can check its defaults)."""
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    p.add_argument("--local", required=True, help="a local policy directory")
    p.add_argument("--folds", type=int, default=3)
    p.add_argument("--episode-s", type=float, default=None,
                   help="the n-fold episode's whole length [s] (default: the task's, 2 s per fold; the θ = 0 figures "
                        "of docs/lab/layer2.md §13-17 ran at 2 s)")
    p.add_argument("--local-gain", type=float, default=1.0, help="factor on every fold's local action (default 1)")
    p.add_argument("--episodes", type=int, default=300)
    p.add_argument("--anchor", default="elbow", choices=ANCHORS, help="ReuseConfig.anchor of the sub-goals (default elbow)")
    p.add_argument("--taper", type=float, default=None, help="ReuseConfig.taper [m] (default: ReuseConfig's)")
    p.add_argument("--plan-every", type=int, default=None, help="ReuseConfig.plan_every of the ik anchors (default: its)")
    p.add_argument("--plan-iterations", type=int, default=None, help="ReuseConfig.plan_iterations (default: its)")
    p.add_argument("--plan-chord", type=float, default=None, help="ReuseConfig.plan_chord [m] (default: its)")
    p.add_argument("--plan-chord-gain", type=float, default=None, help="ReuseConfig.plan_chord_gain (default: its)")
    p.add_argument("--stagger", type=int, default=0, help="fold i's local action starts after i * T control steps")
    p.add_argument("--freeze-after", type=int, default=None, help="every local action off from control step T on")
    add_goals_flag(p)
    return p


def settle_stats(local, n: int, *, episode_s: float | None = None, local_gain: float = 1.0, episodes: int = 300,
                 seed: int, anchor: str = "elbow", taper: float | None = None, stagger: int = 0,
                 freeze_after: int | None = None, plan_every: int | None = None,
                 plan_iterations: int | None = None, plan_chord: float | None = None,
                 plan_chord_gain: float | None = None) -> dict:
    """theta = 0 episodes of the fold policy ``local`` (a loaded policy directory) on the n-fold snake of its
    own dynamics; the figures this script prints (see the module docstring). ``stagger`` T: fold i's local
    action is off (gain 0) for its first i * T control steps (lower folds settle first); ``freeze_after`` T:
    every local action is off from control step T on (the targets hold: how fast the snake itself comes to rest;
    adds the median largest joint rate per fold 2, 5, 10 and 25 steps later)."""
    import torch

    from modsnake_warp.envs import ReachConfig, ReuseConfig, ReuseEnv

    # theta = [sub-goal offset (3), gain (1)] per fold; gain = 1 + theta_gain, so theta_gain = local_gain - 1.
    plan = {k: v for k, v in (("plan_every", plan_every), ("plan_iterations", plan_iterations),
                              ("plan_chord", plan_chord), ("plan_chord_gain", plan_chord_gain)) if v is not None}
    reuse = ReuseConfig(theta="subgoal_gain", gain_scale=1.0, anchor=anchor, **plan,
                        **({} if taper is None else {"taper": taper}))
    # episode_s: the whole n-fold episode (no per-fold growth on top); None: the task's default for n folds.
    task = ReachConfig() if episode_s is None else ReachConfig(episode_s=episode_s, episode_fold_scale=0.0)
    env = ReuseEnv(local.spec.replace(n=n), local, task=task, reuse=reuse,
                   num_envs=episodes, seed=seed)
    theta = torch.zeros(env.num_envs, n, reuse.theta_per_fold(local.spec.k))
    decay = {}
    for t in range(env.max_episode_length - 1):  # the last step would reset the episode: read the state before it
        on = torch.tensor([float(t >= i * stagger and (freeze_after is None or t < freeze_after)) for i in range(n)])
        theta[:, :, 3] = local_gain * on - 1.0
        env.step(theta.view(env.num_envs, -1))
        if freeze_after is not None and t - freeze_after + 1 in (2, 5, 10, 25):
            r = env.sim.joint_qd.view(env.num_envs, n, -1).abs().amax(2).median(0).values
            decay[str(t - freeze_after + 1)] = [round(float(x), 4) for x in r]
    thr = env.cfg.success_threshold
    sub_ok = (env.sub_dist < thr).float().mean(0)  # [n]
    rate = env.sim.joint_qd.view(env.num_envs, n, -1).abs().amax(2)  # [W, n] largest joint rate per fold
    miss = env.dist > thr
    rel = reach_relative_threshold(env.spec, thr)
    return {
        "folds": n, "anchor": anchor, "plan_every": reuse.plan_every, "plan_iterations": reuse.plan_iterations,
        "plan_chord": reuse.plan_chord, "plan_chord_gain": reuse.plan_chord_gain, "taper": reuse.taper, "stagger": stagger, "freeze_after": freeze_after,
        "episode_s": task.episode_seconds(n), "local_gain": local_gain, "episodes": episodes,
        "goal_seed": seed, "gain_profile": local.spec.gain_profile, "armature": local.spec.armature,
        "success_rate": float(1.0 - miss.float().mean()),
        # labelled as such: the threshold per 1.2 m of arm (modsnake_warp.evaluate.reach_relative_threshold)
        "success_rate_reach_relative": float((env.dist < rel).float().mean()),
        "reach_relative_threshold_m": round(rel, 6),
        "fold_within_threshold_of_own_subgoal": [round(float(x), 4) for x in sub_ok],
        "median_largest_joint_rate_rad_s": [round(float(x), 4) for x in rate.median(0).values],
        "miss_while_last_fold_moves": float((miss & (rate[:, -1] > MOVING)).float().mean()),
        "median_last_fold_rate_of_misses_rad_s": float(rate[miss, -1].median()) if miss.any() else None,
        **({"median_largest_joint_rate_after_freeze_rad_s": decay} if decay else {}),
    }


def main():
    args = build_parser().parse_args()
    from modsnake_warp.policy_io import load_policy_dir
    from modsnake_warp.runtime import setup_runtime

    setup_runtime("cpu")
    seed = goal_seed(args.goals)
    print(json.dumps(settle_stats(load_policy_dir(args.local), args.folds, episode_s=args.episode_s,
                                  local_gain=args.local_gain, episodes=args.episodes, seed=seed,
                                  anchor=args.anchor, taper=args.taper, stagger=args.stagger,
                                  freeze_after=args.freeze_after, plan_every=args.plan_every,
                                  plan_iterations=args.plan_iterations, plan_chord=args.plan_chord,
                                  plan_chord_gain=args.plan_chord_gain), indent=2))


if __name__ == "__main__":
    main()
