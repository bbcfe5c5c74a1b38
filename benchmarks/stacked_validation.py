"""Does the fold policy's stacked success move along its training run? Layer 1 as `modsnake train local` runs it,
with θ = 0 on an n-fold stack judged beside the one-fold validation (issue 29 lever 5, issue 24's seeds).

    python benchmarks/stacked_validation.py --out DIR [--seed 2] [--folds 2] [--every 25] [--episodes 1000]
                                            [--iterations 300] [--set KEY=VALUE ...] [--json FILE]

Every ``--every`` iterations the in-training actor drives every fold of the n-fold snake with θ = 0 (the global
preset's anchor, taper and episode: what layer 2 starts from) on validation goals, beside the one-fold validation:
the run's own ``preset.stack_validation`` at that many folds (so the kept iterate is the one that stacks best). Prints and writes one JSON record: per checkpoint, the one-fold and the stacked
success. Validation goals only: this chooses, it does not report a held-out figure.
"""

from __future__ import annotations

import argparse
import json


def main():
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    p.add_argument("--out", required=True, help="the layer-1 run directory (written as `train local` writes it)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--folds", type=int, default=2)
    p.add_argument("--every", type=int, default=25, help="iterations between stacked evaluations")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--iterations", type=int, default=None, help="default: the local preset's")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a local preset override")
    p.add_argument("--json", default=None, help="also write the record here")
    args = p.parse_args()
    if not 1 <= args.folds <= 16:
        p.error(f"--folds: got {args.folds}, allowed: 1..16")

    from modsnake_warp.runtime import parse_sets, setup_runtime
    from modsnake_warp.train.driver import train_local

    setup_runtime("cpu")
    overrides = parse_sets(args.set)
    # the run's own stacked validation (preset.stack_validation) at every validation, one per --every iterations
    judged = {"stack_validation": args.folds, "stack_validation_from": 0, "eval_every": args.every,
              "eval_episodes": args.episodes}
    m = train_local(args.out, overrides={**overrides, **judged}, seed=args.seed, iterations=args.iterations,
                    force=True)
    rows = [{"iteration": h["iteration"], "one_fold_validation": h["success_rate"],
             f"stack_{args.folds}_validation": h["stack_success_rate"]} for h in m["history"]]
    record = {"what": f"layer 1 (local preset, seed {args.seed}) with theta = 0 on {args.folds} folds judged every "
                      f"{args.every} iterations on {args.episodes} validation goals",
              "command": "python benchmarks/stacked_validation.py " + " ".join(
                  [f"--out {args.out}", f"--seed {args.seed}", f"--folds {args.folds}", f"--every {args.every}",
                   f"--episodes {args.episodes}"] + [f"--set {s}" for s in args.set]),
              "overrides": overrides, "selected_iteration": m["selected_iteration"],
              "selected_by": m["selected_by"],
              "held_out_one_fold": m["success_rate"], "train_wall_s": m["train_wall_s"], "checkpoints": rows}
    print(json.dumps(record))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(record, f, indent=1)


if __name__ == "__main__":
    main()
