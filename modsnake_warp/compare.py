"""`modsnake compare`: the reuse method against flat PPO and A3C under one env-step budget, over seeds.

Every (method, seed) run writes ``OUT/METHOD/seedS/curve.json`` (held-out success at fixed env-step intervals and
the task-reward trend); a run whose file exists is skipped, so an interrupted comparison continues where it
stopped. The report reads those files only: ``curves.csv``, ``rewards.csv``, ``summary.json`` (steps to 90 %
per method and the flat / reuse ratio) and the two figures ``success.png`` and ``reward.png``.

The reuse method's steps include layer 1's: its curve runs over the whole budget, first the zero-theta stack
with the local policy as it trains (what layer 2 starts from), then the global policy over the frozen one.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import subprocess
import sys
import time
from dataclasses import dataclass

from .envs.stages import STAGES, Stage
from .validate import ConfigError

#: The compared methods: each is the last stage of its method in the stage table (reuse = layer 1 + layer 2).
METHODS = tuple(e.compare_method for e in STAGES.values() if e.compare_method)
#: The success rate whose first crossing the comparison reports (and a lower one beside it).
TARGET = 0.9
LOW_TARGET = 0.8
CURVE_COLUMNS = ("method", "seed", "env_steps", "success_rate", "mean_final_distance_m", "train_wall_s", "phase")
REWARD_COLUMNS = ("method", "seed", "env_steps", "task_reward")
#: Small runs for smoke tests: every stage a few iterations on a few worlds.
QUICK_PPO = {"num_envs": 16, "eval_every": 0, "eval_episodes": 16}
QUICK_A3C = {"eval_episodes": 16, "a3c": {"worlds_per_worker": 8, "hidden": [32, 32]}}


@dataclass(kw_only=True)
class CompareConfig:
    """What `modsnake compare` runs."""

    budget: int = 10_000_000  # env control steps per method and seed; reuse: layer 1 + layer 2 [-]
    eval_every: int = 1_000_000  # held-out evaluation interval [env steps]
    eval_episodes: int = 500  # held-out goals per evaluation (the same goals for every method and seed) [-]
    seeds: tuple[int, ...] = (0, 1, 2)
    methods: tuple[str, ...] = METHODS
    local_iterations: int | None = None  # layer-1 PPO iterations (None: the local preset's)
    quick: bool = False  # tiny worlds and networks: a smoke test of the whole comparison

    def __post_init__(self):
        from . import validate as v

        self.seeds, self.methods = tuple(self.seeds), tuple(self.methods)
        v.int_at_least("--budget", self.budget, 1)
        v.int_at_least("--eval-every", self.eval_every, 1)
        v.int_at_least("--eval-episodes", self.eval_episodes, 1)
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise ConfigError(f"--seeds: got {list(self.seeds)}, allowed: one or more distinct integers")
        bad = [m for m in self.methods if not _valid_method(m)]
        if bad or not self.methods or len(set(self.methods)) != len(self.methods):
            raise ConfigError(f"--methods: got {list(self.methods)}, allowed: distinct names from {list(METHODS)}, "
                              "or reuse:N (the reuse method with N layer-1 iterations)")
        if self.local_iterations is not None:
            v.int_at_least("--local-iterations", self.local_iterations, 1)


def _valid_method(m: str) -> bool:
    base, sep, arg = m.partition(":")
    return base in METHODS and (not sep or (base == "reuse" and arg.isdigit() and int(arg) >= 1))


def split_method(m: str) -> tuple[str, int | None]:
    """"reuse:100" -> ("reuse", 100); "flat" -> ("flat", None)."""
    base, _, arg = m.partition(":")
    return base, int(arg) if arg else None


def run_dir(out: str, method: str, seed: int) -> str:
    """Where one (method, seed) run writes."""
    return os.path.join(out, method.replace(":", "_l1_"), f"seed{seed}")


# ---------------------------------------------------------------------- one run per method
class LiveLocal:
    """The local policy of a layer-1 run while it trains, as a :class:`~modsnake_warp.envs.LocalPolicy`:
    :attr:`policy` runs the actor set last (an rsl-rl model taking the observation TensorDict)."""

    def __init__(self, reach):
        self.reach = reach
        self.actor = None

    def policy(self, x):
        """Fold actions of fold observations ``x`` [rows, obs_dim] from the current actor."""
        from tensordict import TensorDict

        assert self.actor is not None, "LiveLocal.actor: unset (zero_theta_stack sets it before each judgement)"
        return self.actor(TensorDict({"policy": x}, batch_size=[x.shape[0]]))

    def check_fold_matches(self, spec) -> None:
        """The local stage trains ``spec.fold()`` of this very snake: it always fits."""


def _run_reuse(out: str, cfg: CompareConfig, seed: int, device: str, say) -> dict:
    """Layer 1 (``cfg.local_iterations`` or the preset's iterations) with the whole-task zero-theta probe, then
    layer 2 until the budget is spent."""
    from .curves import Curve
    from .envs import ReachConfig, ReuseConfig, ReuseEnv
    from .evaluate import HELD_OUT_SEED, run_episodes
    from .spec import SnakeSpec
    from .train.driver import resolve_preset, train_global, train_local

    quick = QUICK_PPO if cfg.quick else {}
    local_its = cfg.local_iterations or (2 if cfg.quick else None)
    local_preset = resolve_preset("local", quick, seed, iterations=local_its)
    global_preset = resolve_preset("global", quick, seed)
    spec = SnakeSpec.from_dict(global_preset["spec"])
    per_global_it = (global_preset["num_envs"] * global_preset["runner"]["num_steps_per_env"]
                     * ReuseConfig.from_dict(global_preset["reuse"]).decimation)
    local_steps = local_preset["iterations"] * local_preset["num_envs"] * local_preset["runner"]["num_steps_per_env"]
    global_its = math.ceil((cfg.budget - local_steps) / per_global_it)
    if global_its < 1:
        raise ConfigError(f"--budget: got {cfg.budget}, allowed: more than layer 1's {local_steps} steps (or a "
                          f"smaller --local-iterations)")

    live = LiveLocal(ReachConfig.from_dict(local_preset["reach"]))
    probe = ReuseEnv(spec, live, ReachConfig.from_dict(global_preset["reach"]).held_out(),
                     ReuseConfig.from_dict(global_preset["reuse"]), cfg.eval_episodes, device, seed=HELD_OUT_SEED)

    def zero_theta_stack(pol):
        live.actor = pol
        return run_episodes(probe, lambda obs: obs["policy"].new_zeros(probe.num_envs, probe.num_actions))

    c1 = Curve(cfg.eval_every, cfg.eval_episodes, rewards=False, phase="layer 1 (theta = 0)",
               evaluate=zero_theta_stack)
    local_dir, global_dir = os.path.join(out, "local"), os.path.join(out, "global")
    say(f"[compare] reuse seed {seed}: layer 1, {local_steps} steps -> {local_dir}")
    # force: run_one has decided to (re)train this run (no matching curve.json), whatever an earlier one left.
    lm = train_local(local_dir, device=device, overrides=quick, seed=seed, iterations=local_its, curve=c1, force=True)
    c2 = Curve(cfg.eval_every, cfg.eval_episodes, offset=lm["env_steps"], phase="layer 2")
    say(f"[compare] reuse seed {seed}: layer 2, {global_its} iterations -> {global_dir}")
    gm = train_global(global_dir, local_dir, device=device, overrides={**quick, "eval_every": 0}, seed=seed,
                      iterations=global_its, curve=c2, force=True)
    return {"points": c1.points + c2.points, "rewards": c2.rewards, "final_success_rate": gm["success_rate"],
            "env_steps": lm["env_steps"] + gm["env_steps"], "layer1_env_steps": lm["env_steps"],
            "local_success_rate": lm["success_rate"], "train_wall_s": lm["train_wall_s"] + gm["train_wall_s"]}


def _run_flat(out: str, cfg: CompareConfig, seed: int, device: str, say) -> dict:
    from .curves import Curve
    from .train.driver import resolve_preset, train_stage

    quick = QUICK_PPO if cfg.quick else {}
    preset = resolve_preset("flat", quick, seed)
    its = math.ceil(cfg.budget / (preset["num_envs"] * preset["runner"]["num_steps_per_env"]))
    curve = Curve(cfg.eval_every, cfg.eval_episodes, phase="flat PPO")
    say(f"[compare] flat seed {seed}: {its} iterations -> {out}")
    m = train_stage("flat", out, device=device, overrides={**quick, "eval_every": 0}, seed=seed, iterations=its,
                    curve=curve, force=True)
    return {"points": curve.points, "rewards": curve.rewards, "final_success_rate": m["success_rate"],
            "env_steps": m["env_steps"], "train_wall_s": m["train_wall_s"]}


def _run_a3c(out: str, cfg: CompareConfig, seed: int, device: str, say) -> dict:
    from .curves import Curve
    from .train.driver import train_a3c_stage
    from .train.presets import merge

    overrides = merge(QUICK_A3C, {"a3c": {"total_env_steps": cfg.budget}}) if cfg.quick else \
        {"a3c": {"total_env_steps": cfg.budget}}
    curve = Curve(cfg.eval_every, cfg.eval_episodes, phase="A3C")
    say(f"[compare] a3c seed {seed}: {cfg.budget} steps -> {out}")
    # A3C's workers share CPU tensors (Hogwild): it runs on the CPU whatever --device the PPO methods use.
    m = train_a3c_stage(out, device="cpu", overrides=overrides, seed=seed, curve=curve, force=True)
    return {"points": curve.points, "rewards": curve.rewards, "final_success_rate": m["success_rate"],
            "env_steps": m["env_steps"], "train_wall_s": m["train_wall_s"]}


def _runner_of(stage: Stage):
    """How a method is run, from its last stage's entry: over a frozen local policy (layers 1 and 2), one PPO
    stage, or A3C."""
    if stage.needs_local:
        return _run_reuse
    return _run_flat if stage.trainer == "ppo" else _run_a3c


#: Method name -> ``runner(out, cfg, seed, device, say) -> curve dict``.
RUNNERS = {e.compare_method: _runner_of(e) for e in STAGES.values() if e.compare_method}


def run_one(out: str, cfg: CompareConfig, method: str, seed: int, device: str, say=print) -> dict:
    """Train ``method`` with ``seed`` under ``cfg``'s budget (skipped if its curve.json exists); returns it."""
    from .policy_io import write_json

    where = run_dir(out, method, seed)
    base, local_its = split_method(method)
    if local_its:  # reuse:N is the reuse method with N layer-1 iterations
        cfg = dataclasses.replace(cfg, local_iterations=local_its)
    path = os.path.join(where, "curve.json")
    if os.path.isfile(path):
        with open(path) as f:
            done = json.load(f)
        same = all(done.get(k) == getattr(cfg, k) for k in ("budget", "eval_every", "eval_episodes", "quick"))
        if same and (base != "reuse" or done.get("local_iterations") == cfg.local_iterations):
            say(f"[compare] {method} seed {seed}: done before, reading {path}")
            return done
    os.makedirs(where, exist_ok=True)
    t0 = time.time()
    res = RUNNERS[base](where, cfg, seed, device, say)
    res.update(method=method, seed=seed, budget=cfg.budget, eval_every=cfg.eval_every, quick=cfg.quick,
               eval_episodes=cfg.eval_episodes, local_iterations=cfg.local_iterations,
               total_wall_s=round(time.time() - t0, 1), device=device)
    write_json(path, res)
    say(f"[compare] {method} seed {seed}: final held-out success {100 * res['final_success_rate']:.1f}% after "
        f"{res['env_steps'] / 1e6:.2f}M steps ({res['total_wall_s']:.0f} s)")
    return res


def run_parallel(out: str, cfg: CompareConfig, jobs: int, device: str, argv_of, say=print) -> None:
    """Run the (method, seed) runs as up to ``jobs`` child processes (``argv_of(method, seed)`` is each one's
    command line); each logs to ``OUT/logs``; progress lines are relayed every 30 s."""
    os.makedirs(os.path.join(out, "logs"), exist_ok=True)
    todo = [(m, s) for s in cfg.seeds for m in cfg.methods]
    running: dict = {}
    failed = []
    last_relay = time.time()
    while todo or running:
        while todo and len(running) < jobs:
            m, s = todo.pop(0)
            log = os.path.join(out, "logs", f"{m}_seed{s}.log")
            f = open(log, "w")
            running[(m, s)] = (subprocess.Popen(argv_of(m, s), stdout=f, stderr=subprocess.STDOUT), f, log)
            say(f"[compare] started {m} seed {s} (log {log})")
        time.sleep(1.0)
        for key, (p, f, log) in list(running.items()):
            if p.poll() is not None:
                f.close()
                del running[key]
                if p.returncode:
                    failed.append(key)
                say(f"[compare] {key[0]} seed {key[1]}: " + ("finished" if not p.returncode else
                                                            f"FAILED (exit {p.returncode}, see {log})"))
        if time.time() - last_relay > 30 and running:
            last_relay = time.time()
            for (m, s), (_, _, log) in running.items():
                say(f"[compare]   {m} seed {s}: {_last_line(log)}")
    if failed:
        raise RuntimeError(f"compare: runs failed: {failed}; their logs are in {os.path.join(out, 'logs')}")


def _last_line(path: str) -> str:
    try:
        with open(path) as f:
            lines = [ln.strip() for ln in f if ln.strip()]
        return lines[-1] if lines else "(starting)"
    except OSError:
        return "(no log)"


# ---------------------------------------------------------------------- report
def first_crossing(points: list[dict], rate: float = TARGET):
    """Env steps of the first point at or above ``rate``, or None."""
    for p in points:
        if p["success_rate"] >= rate:
            return p["env_steps"]
    return None


def report(out: str, cfg: CompareConfig, say=print) -> dict:
    """Write curves.csv, rewards.csv, summary.json and the two figures from the runs' curve.json files."""
    from .figures import plot_rewards, plot_success
    from .policy_io import write_json

    runs = {}
    for m in cfg.methods:
        for s in cfg.seeds:
            path = os.path.join(run_dir(out, m, s), "curve.json")
            if not os.path.isfile(path):
                raise ConfigError(f"compare: {path} missing, allowed: run the comparison first")
            with open(path) as f:
                runs[(m, s)] = json.load(f)
    _write_csv(os.path.join(out, "curves.csv"), CURVE_COLUMNS,
               [{"method": m, "seed": s, **p} for (m, s), r in runs.items() for p in r["points"]])
    _write_csv(os.path.join(out, "rewards.csv"), REWARD_COLUMNS,
               [{"method": m, "seed": s, **p} for (m, s), r in runs.items() for p in r["rewards"]])
    summary = {"budget": cfg.budget, "eval_every": cfg.eval_every, "eval_episodes": cfg.eval_episodes,
               "seeds": list(cfg.seeds), "target_success_rate": TARGET, "low_target_success_rate": LOW_TARGET,
               "methods": {}}
    for m in cfg.methods:
        per_seed = {s: first_crossing(runs[(m, s)]["points"]) for s in cfg.seeds}
        reached = [v for v in per_seed.values() if v is not None]
        summary["methods"][m] = {
            "steps_to_target_per_seed": per_seed,
            "seeds_reaching_target": len(reached),
            "mean_steps_to_target": sum(reached) / len(reached) if len(reached) == len(per_seed) else None,
            "final_success_rate_per_seed": {s: runs[(m, s)]["final_success_rate"] for s in cfg.seeds},
            "best_success_rate_mean": sum(max(p["success_rate"] for p in runs[(m, s)]["points"])
                                          for s in cfg.seeds) / len(cfg.seeds),
        }
        # A second, lower bar: where the methods' curves part early (the reuse prior is high from the start).
        low = {s: first_crossing(runs[(m, s)]["points"], LOW_TARGET) for s in cfg.seeds}
        summary["methods"][m]["mean_steps_to_low_target"] = (
            sum(v for v in low.values() if v is not None) / len(low) if all(v is not None for v in low.values())
            else None)
        summary["methods"][m]["final_success_rate_mean"] = sum(
            runs[(m, s)]["final_success_rate"] for s in cfg.seeds) / len(cfg.seeds)
    summary["ratio_flat_over_reuse"] = {m: _ratio(summary, cfg.budget, m) for m in cfg.methods
                                        if m.startswith("reuse")}
    write_json(os.path.join(out, "summary.json"), summary)
    plot_success(os.path.join(out, "success.png"), runs, cfg, TARGET)
    plot_rewards(os.path.join(out, "reward.png"), runs, cfg)
    say(format_table(summary))
    say(f"[compare] wrote {out}/curves.csv, rewards.csv, summary.json, success.png, reward.png")
    return summary


def _ratio(summary: dict, budget: int, reuse_key: str = "reuse") -> dict | None:
    """steps_flat / steps_reuse to the target; a lower bound when flat PPO never reached it within the budget."""
    ms = summary["methods"]
    if reuse_key not in ms or "flat" not in ms or ms[reuse_key]["mean_steps_to_target"] is None:
        return None
    reuse = ms[reuse_key]["mean_steps_to_target"]
    flat = ms["flat"]["mean_steps_to_target"]
    if flat is None:
        return {"value": budget / reuse, "kind": "lower bound (flat PPO did not reach the target on every seed)"}
    return {"value": flat / reuse, "kind": "measured"}


def format_table(summary: dict) -> str:
    """The steps-to-target table as Markdown."""
    pct = round(100 * summary["target_success_rate"])
    low = round(100 * summary.get("low_target_success_rate", 0.8))
    lines = [f"| method | env steps to {low} % (mean) | seeds at {pct} % | env steps to {pct} % (mean) | "
             "best held-out success (mean over seeds) | final held-out success (mean) |",
             "|---|---:|---:|---:|---:|---:|"]

    def fmt(steps):
        return "-" if steps is None else f"{steps / 1e6:.2f}M"

    for m, r in summary["methods"].items():
        final = r.get("final_success_rate_mean")
        lines.append(f"| {m} | {fmt(r.get('mean_steps_to_low_target'))} | {r['seeds_reaching_target']}/"
                     f"{len(summary['seeds'])} | {fmt(r['mean_steps_to_target'])} | "
                     f"{100 * r['best_success_rate_mean']:.1f} % | "
                     f"{'-' if final is None else f'{100 * final:.1f} %'} |")
    for m, ratio in summary.get("ratio_flat_over_reuse", {}).items():
        if ratio:
            lines.append(f"\nsteps_flat / steps_{m} = {ratio['value']:.2f} ({ratio['kind']})")
        else:
            lines.append(f"\nsteps_flat / steps_{m}: not defined ({m} did not reach the target on every seed)")
    return "\n".join(lines)


def _write_csv(path: str, columns, rows) -> None:
    tmp = f"{path}.tmp"
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    os.replace(tmp, path)


def compare(out: str, cfg: CompareConfig, device: str = "cpu", jobs: int = 1, argv_of=None, say=print) -> dict:
    """Run every (method, seed) of ``cfg`` (in-process, or as ``jobs`` child processes), then :func:`report`."""
    say(f"[compare] methods {list(cfg.methods)}, seeds {list(cfg.seeds)}, budget {cfg.budget / 1e6:.2f}M env steps "
        f"each, held-out evaluation every {cfg.eval_every / 1e6:.2f}M steps on {cfg.eval_episodes} goals; "
        f"writing {out}")
    if jobs > 1 and argv_of is not None:
        run_parallel(out, cfg, jobs, device, argv_of, say)
    else:
        for s in cfg.seeds:
            for m in cfg.methods:
                run_one(out, cfg, m, s, device, say)
    return report(out, cfg, say)


if __name__ == "__main__":  # pragma: no cover
    sys.exit("run it as: modsnake compare")
