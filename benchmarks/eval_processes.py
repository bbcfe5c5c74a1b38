"""A layer-2 run's validation on 1 and on 2 CPU processes: wall time and the same result (θ = 0, same goals).

    python benchmarks/eval_processes.py --local DIR [--folds 2 6 8] [--episodes 1000] [--processes 1 2]
                                        [--goals validation] [--out FILE.json]

The global preset's evaluation env (held-out task, the default reuse settings) on n folds over the frozen fold
policy in DIR, built as `modsnake train global` builds its validation env (train.driver.make_env), once per
process count; one full episode of every world at θ = 0 (``evaluate.run_episodes``), timed without the
envs' construction (built once per run, reused by every validation). The success rates must agree: the
workers draw the goals one process draws.
"""

from __future__ import annotations

import argparse
import sys
import time

from modsnake_warp.evaluate import add_goals_flag, goal_seed


def build_parser() -> argparse.ArgumentParser:
    """The script's flags (a function so tests can check its defaults)."""
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    p.add_argument("--local", required=True, help="a local policy directory")
    p.add_argument("--folds", type=int, nargs="+", default=[2, 6, 8])
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--processes", type=int, nargs="+", default=[1, 2])
    p.add_argument("--out", default=None, help="write the figures as JSON here")
    add_goals_flag(p)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    import os

    import torch

    from modsnake_warp.evaluate import run_episodes
    from modsnake_warp.policy_io import load_policy_dir, write_json
    from modsnake_warp.runtime import setup_runtime
    from modsnake_warp.train.driver import make_env, resolve_preset, stage_spec

    setup_runtime("cpu")
    torch.set_num_threads(1)
    local = load_policy_dir(args.local, "cpu", "--local")
    rows = []
    for n in args.folds:
        preset = resolve_preset("global", {"spec": {**local.spec.to_dict(), "n": n}})
        spec = stage_spec("global", preset)
        config = {"reach": preset["reach"], "reuse": preset["reuse"]}
        for procs in args.processes:
            t0 = time.time()
            env = make_env("global", spec, config, args.episodes, "cpu", goal_seed(args.goals), local, held_out=True,
                           processes=procs)
            built = time.time() - t0
            t0 = time.time()
            res = run_episodes(env, lambda obs, env=env: obs["policy"].new_zeros(env.num_envs, env.num_actions))
            wall = time.time() - t0
            if hasattr(env, "close"):
                env.close()
            rows.append({"folds": n, "processes": procs, "episodes": args.episodes, "eval_s": round(wall, 2),
                         "build_s": round(built, 2), "success_rate": res["success_rate"],
                         "mean_final_distance_m": res["mean_final_distance_m"]})
            print(f"n={n} processes={procs}: {wall:.1f} s for {args.episodes} goals (built in {built:.1f} s), θ = 0 "
                  f"{100 * res['success_rate']:.1f}%", flush=True)
    out = {"command": "python benchmarks/eval_processes.py " + " ".join(argv if argv is not None else sys.argv[1:]),
           "local": args.local, "goals": args.goals, "cpu_cores": os.cpu_count(), "rows": rows}
    if args.out:
        write_json(args.out, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
