"""What the frozen local policy achieves on the n-fold snake with theta = 0: the sub-goal anchors alone.

    python benchmarks/zero_theta.py --local DIR [--folds 2] [--anchor elbow] [--segment 0.4] [--episodes 500]
                                    [--goals validation|held-out]

Prints success, median final distance and success by goal distance on the validation goals (the goals training
validates on; `--goals held-out` for a final number only: anchors are a design choice, made on validation).
"""

from __future__ import annotations

import argparse
import json

from modsnake_warp.evaluate import add_goals_flag, goal_seed


def build_parser() -> argparse.ArgumentParser:
    """The script's flags (a function so tests can check its defaults)."""
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    p.add_argument("--local", required=True, help="a local policy directory")
    p.add_argument("--folds", type=int, default=2)
    p.add_argument("--anchor", default="elbow", choices=["none", "goal", "split", "elbow"])
    p.add_argument("--segment", type=float, default=0.4)
    p.add_argument("--decimation", type=int, default=5)
    p.add_argument("--episodes", type=int, default=500)
    add_goals_flag(p)
    return p


def main():
    args = build_parser().parse_args()
    import torch

    from modsnake_warp.envs import ReuseConfig, ReuseEnv
    from modsnake_warp.evaluate import run_episodes
    from modsnake_warp.policy_io import load_policy_dir
    from modsnake_warp.runtime import setup_runtime

    setup_runtime("cpu")
    reuse = ReuseConfig(anchor=args.anchor, segment=args.segment, decimation=args.decimation)
    local = load_policy_dir(args.local)
    # The snake of the local policy's folds (its dynamics too: gain profile, armature, solver), n of them.
    env = ReuseEnv(local.spec.replace(n=args.folds), local, reuse=reuse, num_envs=args.episodes,
                   seed=goal_seed(args.goals))
    res = run_episodes(env, lambda obs: torch.zeros(env.num_envs, env.num_actions))
    res.pop("final_distance_m")
    print(json.dumps({"folds": args.folds, "gain_profile": local.spec.gain_profile, "armature": local.spec.armature,
                      "solver": local.spec.solver, "anchor": args.anchor, "segment": args.segment, "goals": args.goals,
                      "goal_seed": goal_seed(args.goals), **res}, indent=2))


if __name__ == "__main__":
    main()
