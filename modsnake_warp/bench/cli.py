"""`modsnake bench`: one command for the throughput figures (see docs/benchmarks.md)."""

from __future__ import annotations

import json
import sys

from ..runtime import positive_int, setup_runtime
from ..spec import SNAKE_VARIANTS, SnakeSpec
from ..validate import ConfigError
from .envs import ENV_KINDS

SOLVERS = ("featherstone", "mujoco", "chain")


def run_bench(device: str, worlds, solvers, envs, seconds: float, mujoco_ref: bool, training: bool,
              profile: bool, folds: int = 2, say=lambda *a: None, on_point=lambda res: None,
              processes=(1,), snake: str = "servo") -> dict:
    """Measure everything `modsnake bench` reports; returns one JSON-ready dict (``on_point(partial)`` is
    called after every measurement, so a long run that is cut off keeps what it measured)."""
    from .envs import env_rate, fold_kernels_vs_torch, make_bench_env, training_rate
    from .process_sim import split_sim_run
    from .timing import device_sync, metadata

    sync = device_sync(device)
    base = SnakeSpec.variant(snake, n=folds)
    out = {"meta": metadata(device), "unit": "env control steps / s (all worlds)", "spec": base.to_dict(),
           "seconds_per_point": seconds, "env": []}
    cpu = device == "cpu"
    if mujoco_ref and cpu:
        from .mujoco_ref import PHYS_PER_CONTROL, rollout_rate

        out["plain_mujoco"] = {"physics_steps_per_control_step": PHYS_PER_CONTROL, "rollout": {}}
        for w in worlds:
            say(f"[bench] plain MuJoCo rollout, {w} worlds ...")
            out["plain_mujoco"]["rollout"][str(w)] = rollout_rate(base, w, seconds)
    for solver in solvers:
        spec = base.replace(solver=solver)
        for w in worlds:
            for kind in envs:
                for procs in processes:
                    say(f"[bench] {kind:5s} {solver} {w} worlds on {device}, {procs} process(es) ...")
                    row = {"kind": kind, "solver": solver, "worlds": w, "processes": procs}
                    if kind == "sim" and procs > 1:  # one Sim per core, all timed over one window
                        obj = None
                        row["control_steps_per_s"] = split_sim_run(spec, w, procs,
                                                                   seconds=seconds)["control_steps_per_s"]
                    else:
                        obj = make_bench_env(kind, spec, w, device, processes=procs)
                        row["control_steps_per_s"] = env_rate(obj, seconds, sync)
                    close = getattr(obj, "close", None)
                    if close is not None:  # a ProcessVecEnv's workers
                        close()
                    ref = out.get("plain_mujoco", {}).get("rollout", {}).get(str(w))
                    if ref and kind != "local":  # the local env is one fold, not the chain MuJoCo steps
                        row["over_plain_mujoco"] = row["control_steps_per_s"] / ref
                    out["env"].append(row)
                    on_point(out)
                    del obj
    if envs:
        say(f"[bench] fold kernels vs torch, {max(worlds)} worlds ...")
        out["fold_kernels"] = fold_kernels_vs_torch(base.replace(solver=solvers[0]), max(worlds), device, seconds, sync)
    if profile:
        from .profile import profile_env_step

        out["profile"] = []
        for kind in ("reuse", "flat"):
            w = max(worlds)
            say(f"[bench] profile of one {kind} env step, {w} worlds ({solvers[0]}) ...")
            env = make_bench_env(kind, base.replace(solver=solvers[0]), w, device)
            out["profile"].append(profile_env_step(env, 20, sync))
            on_point(out)
    if training:
        out["training"] = []
        for stage in ("local", "global"):
            say(f"[bench] training throughput, {stage} preset ...")
            out["training"].append(training_rate(stage, device))
            on_point(out)
    return out


def format_report(res: dict) -> str:
    """The measurements as Markdown tables."""
    lines = [f"modsnake bench, {res['meta']['date']}, {res['meta']['device']} "
             f"({res['meta'].get('gpu') or res['meta']['cpu']}, {res['meta']['cpu_cores']} cores)", ""]
    ref = res.get("plain_mujoco", {}).get("rollout", {})
    lines += ["| env | solver | worlds | processes | control steps/s | / plain MuJoCo rollout |",
              "|---|---|---:|---:|---:|---:|"]
    for r in res["env"]:
        ratio = f"{r['over_plain_mujoco']:.2f}x" if "over_plain_mujoco" in r else "-"
        lines.append(f"| {r['kind']} | {r['solver']} | {r['worlds']} | {r['processes']} | "
                     f"{r['control_steps_per_s']:,.0f} | {ratio} |")
    for w, v in ref.items():
        lines.append(f"| plain MuJoCo rollout | C, {res['meta']['cpu_cores']} threads | {w} | 1 | {v:,.0f} | 1.00x |")
    fk = res.get("fold_kernels")
    if fk:
        lines += ["", f"fold frames + fold observations, {fk['rows']} rows: Warp kernels {fk['kernel_us']:.0f} us, "
                      f"torch {fk['torch_us']:.0f} us per call (torch / kernels = {fk['torch_over_kernel']:.2f}x; "
                      f"max |difference| {fk['max_abs_diff']:.1e})"]
    for p in res.get("profile", []):
        parts = ", ".join(f"{k} {v:.2f} ms ({100 * p['fraction'][k]:.0f} %)" for k, v in p["ms_per_env_step"].items())
        launches = ", ".join(f"{k} {v:g}" for k, v in p["launches_per_env_step"].items())
        phys = sum(p["physics_launches_per_control_step_uncaptured"].values())
        lines += ["", f"profile {p['env']} ({p['worlds']} worlds, {p['control_steps_per_env_step']} control steps per "
                      f"env step): {p['unprofiled_ms_per_env_step']:.2f} ms per env step; {parts}; launches per env "
                      f"step: {launches}; physics alone is {phys} launches per control step uncaptured"]
    for t in res.get("training", []):
        lines.append(f"\ntraining, {t['stage']} preset ({t['num_envs']} worlds): {t['env_steps_per_s']:,.0f} env "
                     f"steps/s including the PPO update (collect {100 * t['collect_fraction']:.0f} %, learn "
                     f"{100 * t['learn_fraction']:.0f} %)")
    return "\n".join(lines)


def cmd_bench(args) -> int:
    device = setup_runtime(args.device)
    bad = [e for e in args.envs if e not in ENV_KINDS]
    if bad:
        raise ConfigError(f"--envs: got {bad}, allowed: any of {list(ENV_KINDS)}")
    if args.solvers is None:  # every solver the snake can run (Featherstone's explicit drives may go NaN on it)
        diverges = SnakeSpec.variant(args.snake, n=args.folds).featherstone_diverges
        args.solvers = [s for s in SOLVERS if not (s == "featherstone" and diverges)]
    bad = [s for s in args.solvers if s not in SOLVERS]
    if bad:
        raise ConfigError(f"--solvers: got {bad}, allowed: any of {list(SOLVERS)}")
    if args.seconds <= 0:
        raise ConfigError(f"--seconds: got {args.seconds}, allowed: > 0")
    import os

    processes = args.processes or ([1, 2] if device == "cpu" and (os.cpu_count() or 1) >= 2 else [1])
    if device != "cpu" and max(processes) > 1:
        raise ConfigError(f"--processes: got {processes} on {device}, allowed: 1 off the CPU")
    if max(processes) > min(args.worlds):  # every process steps at least one world
        raise ConfigError(f"--processes: got {max(processes)} for {min(args.worlds)} worlds, "
                          f"allowed: 1..{min(args.worlds)}")
    say = (lambda *a: None) if args.json else (lambda *a: print(*a, file=sys.stderr, flush=True))
    from ..policy_io import write_json

    def on_point(partial):
        if args.out:
            write_json(args.out, partial)

    res = run_bench(device, args.worlds, args.solvers, args.envs, args.seconds, not args.no_mujoco,
                    not args.no_training, not args.no_profile, args.folds, say, on_point, processes, args.snake)
    on_point(res)
    print(json.dumps(res, indent=2) if args.json else format_report(res))
    return 0


def add_bench_command(sub) -> None:
    """Register `modsnake bench` on the CLI's subparsers."""
    b = sub.add_parser("bench", help="throughput: raw sim, local / reuse / flat envs, fold kernels vs torch, "
                                     "plain MuJoCo on CPU, training; a profile of one env step",
                       description="Throughput in one run: raw sim, the local / reuse / flat envs, fold kernels vs "
                                   "torch, plain MuJoCo on the CPU, training iterations; a profile of one env step.")
    b.add_argument("--device", default="cpu", help="cpu or cuda:N (default cpu)")
    b.add_argument("--worlds", type=positive_int("--worlds"), nargs="+", default=[256, 1024],
                   help="world counts (default 256 1024; on a GPU try 4096 16384 65536)")
    b.add_argument("--solvers", nargs="+", default=None,
                   help="any of featherstone, mujoco, chain (default: all the snake can run; Featherstone not on the "
                        "servo snake of 2+ folds)")
    b.add_argument("--snake", choices=tuple(SNAKE_VARIANTS), default="servo",
                   help="the snake: servo (default) or inertia_armature (the first results' snake)")
    b.add_argument("--envs", nargs="*", default=list(ENV_KINDS), help=f"any of {' '.join(ENV_KINDS)} (default all)")
    b.add_argument("--folds", type=positive_int("--folds"), default=2, help="n of the snake (default 2)")
    b.add_argument("--processes", type=positive_int("--processes"), nargs="+", default=None,
                   help="process counts for the sim and the envs (CPU: each process steps its share of the worlds on one core; "
                        "default 1 2 on a machine with 2+ cores)")
    b.add_argument("--seconds", type=float, default=2.0, help="timed seconds per point (default 2)")
    b.add_argument("--no-mujoco", action="store_true", help="skip the plain MuJoCo reference (CPU only anyway)")
    b.add_argument("--no-training", action="store_true", help="skip the training-throughput runs")
    b.add_argument("--no-profile", action="store_true", help="skip the profile of one env step")
    b.add_argument("--json", action="store_true", help="print one JSON object instead of the tables")
    b.add_argument("--out", default=None, metavar="FILE", help="also write the JSON to FILE")
    b.set_defaults(func=cmd_bench)
