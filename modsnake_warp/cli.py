"""The `modsnake` command line: pipeline, train, eval."""

from __future__ import annotations

import argparse
import json
import os
import sys

from .bench.cli import add_bench_command
from .envs.stages import STAGES
from .render import add_render_command
from .runtime import non_negative_int, parse_sets, positive_int, seed_int, setup_runtime, step_count
from .usd.cli import add_usd_commands
from .validate import MAX_SEED, ConfigError

QUICK = {"num_envs": 64, "iterations": 4, "eval_every": 0, "eval_episodes": 64}


def out_dir(flag: str, value) -> str:
    """An output directory flag's value; ConfigError naming ``flag`` for an empty one (argparse passes "" on)."""
    if not value:
        raise ConfigError(f"{flag}: got {value!r}, allowed: a directory path")
    return value


def cmd_train(args) -> int:
    from .envs.stages import get_stage
    from .train.driver import train_stage

    device = setup_runtime(args.device)
    entry = get_stage(args.stage)
    if not entry.needs_local and args.local is not None:
        raise ConfigError("--local: only for 'train global' (the frozen layer-1 policy it reuses)")
    out = os.path.join("runs", args.stage) if args.out is None else out_dir("--out", args.out)
    if entry.trainer == "a3c":
        from .train.driver import train_a3c_stage

        for flag, value in (("--iterations", args.iterations), ("--num-envs", args.num_envs)):
            if value is not None:
                raise ConfigError(f"{flag}: not used by a3c, allowed: --set a3c.total_env_steps=N / "
                                  "a3c.worlds_per_worker=N / a3c.workers=N")
        if args.resume:
            raise ConfigError("--resume: not supported by a3c yet")
        train_a3c_stage(out, device=device, overrides=parse_sets(args.set), seed=args.seed, force=args.force)
        return 0
    train_stage(args.stage, out, device=device, overrides=parse_sets(args.set), seed=args.seed,
                num_envs=args.num_envs, iterations=args.iterations, resume=args.resume, local_dir=args.local,
                force=args.force)
    return 0


def cmd_eval(args) -> int:
    from .evaluate import evaluate_policy_dir

    device = setup_runtime(args.device)
    sets = parse_sets(args.set)
    unknown = sorted(set(sets) - {"spec"})
    if unknown:
        raise ConfigError(f"--set: unknown section(s) {unknown} for eval, allowed: ['spec']")
    res = evaluate_policy_dir(args.policy, args.episodes, args.seed, device, sets.get("spec"))
    per_episode = res.pop("final_distance_m")
    if args.per_episode:
        res["final_distance_m"] = per_episode
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        print(f"{res['policy']}: success {100 * res['success_rate']:.1f}% on {res['episodes']} held-out goals "
              f"(seed {res['seed']}), mean final distance {1e3 * res['mean_final_distance_m']:.1f} mm; reach-relative "
              f"{100 * res['success_rate_reach_relative']:.1f}% (within {1e3 * res['reach_relative_threshold_m']:.0f} mm: "
              f"the threshold per 1.2 m of arm)")
    return 0


def cmd_pipeline(args) -> int:
    from .evaluate import evaluate_policy_dir
    from .train.driver import check_stage, train_global, train_local

    device = setup_runtime(args.device)
    out = out_dir("--out", args.out)
    overrides = dict(QUICK) if args.quick else {}
    local_dir, global_dir = os.path.join(out, "local"), os.path.join(out, "global")
    # layer 1 keeps the iterate whose stack at theta = 0 validates best: of the snake it will serve, and of at least
    # the local preset's 8 folds, so that the default fold serves every n (a 2-fold pick stacked 13 points worse on 8
    # folds, a 4-fold pick 2-10: docs/lab/layer2.md §37-38; docs/lab/comparison.md §34)
    from .train.presets import load_preset

    local_overrides = {**overrides, "stack_validation": max(args.folds, load_preset("local")["stack_validation"])}
    if args.quick:  # its few iterations end before the probe's first one: probe them, so the smoke test runs it
        local_overrides["stack_validation_from"] = 0
    global_overrides = {**overrides, "spec": {"n": args.folds}}
    # Both stages checked before layer 1 trains: a bad layer-2 setting must not cost minutes and leave a folder.
    # Layer 2 first: a --folds out of range is named as the snake's (SnakeSpec.n), not as layer 1's stack.
    check_stage("global", global_dir, device=device, overrides=global_overrides, seed=args.seed, force=args.force,
                local_pending=True)
    check_stage("local", local_dir, device=device, overrides=local_overrides, seed=args.seed, force=args.force)
    print(f"[pipeline] layer 1: the local fold policy -> {local_dir}", flush=True)
    lm = train_local(local_dir, device=device, overrides=local_overrides, seed=args.seed, force=args.force)
    print(f"[pipeline] layer 2: the global theta policy over the frozen local one on {args.folds} folds -> "
          f"{global_dir}", flush=True)
    train_global(global_dir, local_dir, device=device, overrides=global_overrides, seed=args.seed, force=args.force)
    from .train.ppo import dist_ranks

    if dist_ranks()[0] != 0:
        return 0  # under torchrun rank 0 alone evaluates and writes the USD rollout
    episodes = 64 if args.quick else 1000
    res = evaluate_policy_dir(global_dir, episodes, None, device)
    print(f"[pipeline] local fold policy: {100 * lm['success_rate']:.1f}% held-out success", flush=True)
    print(f"[pipeline] final held-out success rate (whole {res['episodes']}-goal stack, last tip within "
          f"{100 * res['success_threshold_m']:.0f} cm): {100 * res['success_rate']:.1f}%", flush=True)
    from .usd.cli import export_policy_rollout

    usd_path = export_policy_rollout(global_dir, 2 if args.quick else 4, 2.0 if args.quick else 4.0,
                                     os.path.join(out, "rollout.usda"), device, None)
    print(f"[pipeline] USD rollout of the trained policy: {usd_path}", flush=True)
    return 0


def cmd_compare(args) -> int:
    from .compare import compare, config_from_flags, discover, only_arg, parse_only, report, run_one, scaling_report

    def say(*a):
        print(*a, flush=True)

    out_dir("--out", args.out)
    if args.scaling:  # a report over several finished comparisons: no training, no runtime
        scaling_report(args.scaling, args.out, say)
        return 0
    if args.report_only:  # the directory says what it holds; --methods / --seeds pick a subset
        for flag, value in (("--budget", args.budget), ("--eval-every", args.eval_every),
                            ("--eval-episodes", args.eval_episodes), ("--folds", args.folds),
                            ("--local-iterations", args.local_iterations), ("--local", args.local),
                            ("--num-envs", args.num_envs), ("--layer2-envs", args.layer2_envs),
                            ("--stack-validation", args.stack_validation)):
            if value is not None:
                raise ConfigError(f"{flag}: not with --report-only, allowed: --methods / --seeds to pick runs "
                                  "(the runs in --out say their own settings)")
        report(args.out, discover(args.out, args.methods, args.seeds), say)
        return 0
    device = setup_runtime(args.device)
    cfg = config_from_flags(args.quick, budget=args.budget, eval_every=args.eval_every,
                            eval_episodes=args.eval_episodes, seeds=args.seeds, methods=args.methods,
                            local_iterations=args.local_iterations, folds=args.folds, local_dir=args.local,
                            num_envs=args.num_envs, layer2_envs=args.layer2_envs,
                            stack_validation=args.stack_validation)
    if args.only:  # one run of a parallel comparison (a child process)
        method, seed = parse_only(args.only)
        run_one(args.out, cfg, method, seed, device, say)
        return 0

    def argv_of(method, seed):
        child = [sys.executable, "-m", "modsnake_warp.cli", *args.argv]
        return [*child, "--only", only_arg(method, seed), "--jobs", "1"]

    compare(args.out, cfg, device, args.jobs, argv_of, say)
    return 0


def version_line() -> str:
    """``modsnake X (warp-lang Y, newton Z, torch T, rsl-rl-lib R)`` from the installed distributions."""
    from importlib.metadata import PackageNotFoundError, version

    def v(name):
        try:
            return version(name)
        except PackageNotFoundError:
            return "not installed"

    deps = ", ".join(f"{n} {v(n)}" for n in ("warp-lang", "newton", "torch", "rsl-rl-lib"))
    return f"modsnake {v('modsnake-warp')} ({deps})"


class _Parser(argparse.ArgumentParser):
    """argparse without prefix matching (``--num-env`` is not taken for ``--num-envs``); its sub-commands too."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)


class _Version(argparse.Action):
    """``--version`` on one line (argparse's own action wraps it at the terminal width)."""

    def __call__(self, parser, namespace, values, option_string=None):
        print(version_line())
        parser.exit()


def _add_pipeline_command(sub) -> None:
    """`modsnake pipeline`: the main job."""
    pipe = sub.add_parser("pipeline", help="train layer 1 (and later layer 2), evaluate, report the success rate",
                          description="The main job: train layer 1 (one fold policy), then layer 2 (theta over the "
                                      "frozen fold on --folds folds), report the stack's success on 1000 held-out "
                                      "goals and write a USD rollout.")
    pipe.add_argument("--quick", action="store_true",
                      help="a smoke test of seconds (64 worlds, 4 iterations per layer): its near-0%% success is "
                           "expected, it checks that everything runs")
    pipe.add_argument("--out", default="runs/pipeline", help="output directory (default runs/pipeline)")
    pipe.add_argument("--device", default="cpu", help="cpu or cuda:N (default cpu)")
    pipe.add_argument("--seed", type=seed_int("--seed"), default=None, help="training seed (default: the preset's)")
    pipe.add_argument("--folds", type=positive_int("--folds"), default=2,
                      help="folds n of the snake layer 2 reuses the fold policy on; layer 1 keeps the iterate "
                           "whose stack of max(n, 8) folds at theta = 0 validates best (default 2)")
    pipe.add_argument("--force", action="store_true", help="replace the policies a finished pipeline left in OUT")
    pipe.set_defaults(func=cmd_pipeline)


def _add_train_commands(sub) -> None:
    """`modsnake train STAGE`: one parser per stage, each showing only its flags."""
    tr = sub.add_parser("train", help="train one stage from its preset",
                        description="; ".join(f"{s.name} = {s.help}" for s in STAGES.values()))
    stages = tr.add_subparsers(dest="stage", required=True, metavar="STAGE")
    for entry in STAGES.values():
        # One parser per stage, so each --help shows only the flags that stage takes; the others stay accepted
        # (hidden) and get a one-line error that says what to use instead.
        st = stages.add_parser(entry.name, help=entry.help, description=entry.help)
        ppo = entry.trainer == "ppo"
        st.add_argument("--local", default=None, metavar="DIR",
                        help="the layer-1 policy directory to reuse (required)" if entry.needs_local else argparse.SUPPRESS)
        st.add_argument("--device", default="cpu", help="cpu or cuda:N (default cpu)")
        st.add_argument("--seed", type=seed_int("--seed"), default=None, help="training seed (default: the preset's)")
        st.add_argument("--num-envs", type=positive_int("--num-envs"), default=None,
                        help="parallel worlds" if ppo else argparse.SUPPRESS)
        st.add_argument("--iterations", type=positive_int("--iterations"), default=None,
                        help="PPO iterations" if ppo else argparse.SUPPRESS)
        st.add_argument("--out", default=None, help=f"output directory (default runs/{entry.name})")
        st.add_argument("--resume", action="store_true",
                        help="continue from OUT/model.pt for --iterations more" if ppo else argparse.SUPPRESS)
        st.add_argument("--force", action="store_true", help="replace the policy a finished run left in OUT")
        example = "a3c.workers=2" if not ppo else "reach.init_q_scale=0.5 or runner.algorithm.entropy_coef=0.01"
        st.add_argument("--set", action="append", metavar="KEY=VALUE", help=f"override a preset key, e.g. {example}")
        st.set_defaults(func=cmd_train)


def _add_eval_command(sub) -> None:
    """`modsnake eval`: a policy directory on held-out goals."""
    ev = sub.add_parser("eval", help="evaluate a trained policy on held-out goals",
                        description="Evaluate a trained policy directory on held-out goals (one episode each, "
                                    "deterministic actions): success rate and final distances.")
    ev.add_argument("--policy", required=True, help="a directory written by 'modsnake train'")
    ev.add_argument("--episodes", type=positive_int("--episodes"), default=1000, help="held-out goals (default 1000)")
    ev.add_argument("--seed", type=seed_int("--seed"), default=None, help="goal stream seed (default: the held-out seed)")
    ev.add_argument("--device", default="cpu", help="cpu or cuda:N (default cpu)")
    ev.add_argument("--json", action="store_true", help="print one JSON object")
    ev.add_argument("--per-episode", action="store_true", help="include every final distance in the JSON")
    ev.add_argument("--set", action="append", metavar="spec.FIELD=VALUE",
                    help="evaluate on a changed simulation, e.g. spec.solver=mujoco (the other solver) or "
                         "spec.substeps=20; fields that change the folds or their dynamics are refused")
    ev.set_defaults(func=cmd_eval)


def _add_compare_command(sub) -> None:
    """`modsnake compare`: the methods under one budget, over seeds."""
    cp = sub.add_parser("compare", help="reuse vs flat PPO vs A3C under one env-step budget, over seeds: "
                                        "CSV, steps-to-90%% table and two figures",
                        description="Reuse vs flat PPO vs A3C (and the IK controller) under one env-step budget, over "
                                    "seeds: held-out success curves (CSV), a steps-to-90%% table and two figures.")
    cp.add_argument("--out", default="runs/compare", help="output directory (default runs/compare)")
    cp.add_argument("--budget", type=step_count("--budget"), default=None,
                    help="env control steps per method and seed, layer 1 included for reuse (default 1e7)")
    cp.add_argument("--eval-every", type=step_count("--eval-every"), default=None,
                    help="held-out evaluation interval in env steps (default 1e6)")
    cp.add_argument("--eval-episodes", type=positive_int("--eval-episodes"), default=None,
                    help="held-out goals per evaluation (default 500)")
    cp.add_argument("--seeds", type=seed_int("--seeds", MAX_SEED // 1000), nargs="+", default=None, help="training seeds (default 0 1 2)")
    cp.add_argument("--methods", nargs="+", default=None,
                    help="any of reuse, reuse:N (N layer-1 iterations), reuse_pretrained (layer 2 over --local), "
                         "flat, a3c, skrl_ppo (skrl's PPO on the flat task; the ecosystem extra), mappo / ippo (skrl's multi-agent PPO, "
                         "one shared-parameter agent per fold, acting on its joints; the ecosystem extra), ik (the textbook controller: resolved-rate IK, no learning, one held-out evaluation "
                         "per seed, all alike) "
                         "(default reuse flat a3c, plus reuse_pretrained with --local)")
    cp.add_argument("--folds", type=positive_int("--folds"), default=None,
                    help="folds n of the snake, for every method (default 2; DOF = n x 6)")
    cp.add_argument("--local", default=None, metavar="DIR",
                    help="a trained layer-1 policy for the reuse_pretrained method (its steps are not counted)")
    cp.add_argument("--local-iterations", type=positive_int("--local-iterations"), default=None,
                    help="layer-1 PPO iterations of the reuse method (default: the local preset's)")
    cp.add_argument("--num-envs", type=positive_int("--num-envs"), default=None,
                    help="worlds of every PPO method (default: each preset's, 1024, or 16 with --quick; 4096 suits a GPU); "
                         "A3C keeps its own")
    cp.add_argument("--layer2-envs", type=positive_int("--layer2-envs"), default=None,
                    help="worlds of reuse's layer 2 alone (default: --num-envs's); a layer-2 update costs 200 control "
                         "steps per world, so fewer worlds buy more updates of one budget")
    cp.add_argument("--stack-validation", type=non_negative_int("--stack-validation"), default=None, metavar="FOLDS",
                    help="reuse's layer 1 keeps the iterate whose FOLDS-fold stack at theta = 0 does best on "
                         "validation goals (default: --folds, the snake compared; 0: the fold alone)")
    cp.add_argument("--jobs", type=positive_int("--jobs"), default=1,
                    help="runs at once, as child processes (default 1; A3C itself uses its workers' processes)")
    cp.add_argument("--device", default="cpu", help="cpu or cuda:N for the PPO methods (default cpu)")
    cp.add_argument("--quick", action="store_true",
                    help="a smoke test of a minute or two: tiny worlds and networks, budget 8000, one seed")
    cp.add_argument("--report-only", action="store_true",
                    help="only rebuild the CSV, table and figures from the runs in --out")
    cp.add_argument("--scaling", nargs="+", default=None, metavar="DIR",
                    help="steps to 80/90 %% against DOF from several compare directories (one per --folds) into --out")
    cp.add_argument("--only", default=None, help=argparse.SUPPRESS)  # METHOD:SEED, one child run
    cp.set_defaults(func=cmd_compare)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="modsnake", description="Modular policy reuse for a serpentine arm (Warp + Newton).")
    p.add_argument("--version", action=_Version, nargs=0, help="print the version (and the key libraries') and exit")
    p.add_argument("--verbose", action="store_true",
                   help="show the libraries' routine notices (Warp's missing-CUDA-driver line, rsl-rl's git diff)")
    sub = p.add_subparsers(dest="command", required=True)
    for add in (_add_pipeline_command, _add_train_commands, _add_eval_command, _add_compare_command,
                add_usd_commands, add_render_command, add_bench_command):
        add(sub)
    return p


def main(argv=None) -> int:
    """Entry point of the `modsnake` console script."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--verbose" in argv:  # accepted anywhere on the line (it is a top-level flag)
        argv = ["--verbose", *[a for a in argv if a != "--verbose"]]
    args = build_parser().parse_args(argv)
    if args.verbose:
        from .runtime import set_verbose

        set_verbose(True)
    args.argv = argv  # a parallel comparison hands it to its children
    try:
        return args.func(args)
    except ConfigError as e:  # bad user input; any other exception is a bug and keeps its traceback
        print(f"modsnake: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
