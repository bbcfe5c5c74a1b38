"""Overhead of reuse: env control steps/s of ReuseEnv (frozen local policy on every fold) vs FlatEnv.

Both envs run the same n-fold snake, same worlds and device, in the same process one after the other, with
zero actions (the policy under training is not timed: only env.step, which for ReuseEnv includes the frozen
local policy's batched inference over num_envs * n rows every control step). Reported as control steps/s
(ReuseEnv's step is ``decimation`` control steps) and as the ratio reuse / flat.

    python benchmarks/bench_envs.py --local DIR [--worlds 256] [--folds 2] [--seconds 5] [--device cpu]
"""

from __future__ import annotations

import argparse
import json
import time

import torch


def rate(env, seconds: float) -> float:
    """Control steps per second of ``env.step`` with zero actions (all worlds)."""
    act = torch.zeros(env.num_envs, env.num_actions, device=env.device)
    per_step = getattr(env, "control_steps_per_step", 1)
    for _ in range(3):
        env.step(act)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        env.step(act)
        n += 1
    return env.num_envs * per_step * n / (time.perf_counter() - t0)


def main():
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    p.add_argument("--local", required=True, help="a local policy directory (modsnake train local)")
    p.add_argument("--worlds", type=int, default=256)
    p.add_argument("--folds", type=int, default=2)
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--device", default="cpu")
    args = p.parse_args()
    from modsnake_warp.runtime import quiet_runtime

    quiet_runtime()
    from modsnake_warp import SnakeSpec
    from modsnake_warp.envs import FlatEnv, ReuseEnv
    from modsnake_warp.policy_io import load_policy_dir

    spec = SnakeSpec(n=args.folds)
    local = load_policy_dir(args.local, args.device)
    flat = rate(FlatEnv(spec, num_envs=args.worlds, device=args.device), args.seconds)
    reuse = rate(ReuseEnv(spec, local, num_envs=args.worlds, device=args.device), args.seconds)
    print(json.dumps({"worlds": args.worlds, "folds": args.folds, "device": args.device,
                      "flat_control_steps_per_s": round(flat), "reuse_control_steps_per_s": round(reuse),
                      "reuse_over_flat": round(reuse / flat, 3)}))


if __name__ == "__main__":
    main()
