"""Where a CPU training iteration goes, and what the PPO update gains from more torch threads (issue #24).

Builds a stage's env and PPOTrainer from its preset (1024 worlds by default), runs ``--iterations`` iterations
with 1 torch thread everywhere (what training does today), then the same number with ``--update-threads`` threads
during the update only (the env is idle then: one process steps its worlds, or ProcessVecEnv's workers wait for
the next action), and reports collect / update seconds per iteration and the update's share.

    python benchmarks/learner_profile.py [--stage local] [--num-envs 1024] [--iterations 6] [--update-threads 2]
        [--set runner.algorithm.num_learning_epochs=3 ...] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import os

import torch


def main():
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    p.add_argument("--stage", default="local", choices=["local", "flat"])
    p.add_argument("--num-envs", type=int, default=1024)
    p.add_argument("--iterations", type=int, default=6)
    p.add_argument("--update-threads", type=int, nargs="+", default=[2])
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="a preset override, as train's --set (e.g. runner.algorithm.num_learning_epochs=3)")
    p.add_argument("--out", default=None)
    args = p.parse_args()
    from modsnake_warp.runtime import parse_sets, quiet_runtime

    quiet_runtime()
    from modsnake_warp.train.driver import make_env, resolve_preset, stage_spec
    from modsnake_warp.train.ppo import PPOTrainer

    preset = resolve_preset(args.stage, {**parse_sets(args.set), "num_envs": args.num_envs})
    spec = stage_spec(args.stage, preset)
    from modsnake_warp.envs import ReachConfig

    config = {"stage": args.stage, "preset": preset, "reach": ReachConfig.from_dict(preset["reach"]).to_dict(),
              "device": "cpu"}
    env = make_env(args.stage, spec, config, args.num_envs, "cpu", 0)
    results = []
    for threads in [1, *args.update_threads]:
        torch.manual_seed(0)
        trainer = PPOTrainer(env, preset["runner"], device="cpu", update_threads=threads)
        rows = []
        trainer.learn(1)  # warm-up (first-call allocations)
        trainer.learn(args.iterations, lambda tr, info: rows.append((info["collect_s"], info["learn_s"])))
        collect = sum(r[0] for r in rows) / len(rows)
        update = sum(r[1] for r in rows) / len(rows)
        r = {"stage": args.stage, "num_envs": args.num_envs, "steps_per_env": preset["runner"]["num_steps_per_env"],
             "hidden_dims": preset["runner"]["actor"]["hidden_dims"],
             "epochs": preset["runner"]["algorithm"]["num_learning_epochs"],
             "mini_batches": preset["runner"]["algorithm"]["num_mini_batches"], "update_threads": threads,
             "collect_s": round(collect, 4), "update_s": round(update, 4), "update_share": round(update / (collect + update), 3),
             "env_steps_per_s": round(args.num_envs * preset["runner"]["num_steps_per_env"] / (collect + update))}
        results.append(r)
        print(json.dumps(r), flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"cpu_count": os.cpu_count(), "results": results}, f, indent=2)


if __name__ == "__main__":
    main()
