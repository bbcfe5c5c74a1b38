"""Running and resuming runs: a (method, seed) run is skipped when its curve.json was made with the same
settings; runs go in process or as child processes; :func:`compare` runs them all, then the report."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import time

from .config import CompareConfig, _fields_of, _recorded, run_dir, snake_of, split_method
from .methods import PARTIAL, RESUMABLE, RUNNERS, _layer1_settings, _layer2_settings, recorded_layer2
from .report import report


def _same_run(done: dict, cfg: CompareConfig, base: str) -> bool:
    """Whether a finished run's curve.json was made with ``cfg`` (runs from before --folds are 2-fold)."""
    if any(_recorded(done, k) != getattr(cfg, k) for k in _fields_of(base)):
        return False
    if base in ("reuse", "reuse_pretrained") and recorded_layer2(done) != _layer2_settings(cfg):
        return False  # run with another layer-2 preset (e.g. before ik_local became the default anchor)
    if base == "reuse":  # the same layer-1 length, and its fold chosen the same way
        return (done.get("local_iterations") == cfg.local_iterations
                and done.get("layer1", {"stack_validation": 0}) == _layer1_settings(cfg))
    if base == "reuse_pretrained":
        return cfg.local_dir is not None and done.get("local_dir") == os.path.abspath(cfg.local_dir)
    if base == "ik":
        from ..controllers import IKConfig

        return done.get("ik") == IKConfig().to_dict()
    return True


def run_one(out: str, cfg: CompareConfig, method: str, seed: int, device: str, say=print) -> dict:
    """Train ``method`` with ``seed`` under ``cfg``'s budget (skipped if its curve.json exists; a RESUMABLE method
    killed part way continues from its checkpoint); returns its curve record."""
    from ..policy_io import write_json

    where = run_dir(out, method, seed)
    base, local_its = split_method(method)
    if local_its:  # reuse:N is the reuse method with N layer-1 iterations
        cfg = dataclasses.replace(cfg, local_iterations=local_its)
    path = os.path.join(where, "curve.json")
    if os.path.isfile(path):
        with open(path) as f:
            done = json.load(f)
        if _same_run(done, cfg, base):
            say(f"[compare] {method} seed {seed}: done before, reading {path}")
            return done
    os.makedirs(where, exist_ok=True)
    spec = snake_of(cfg)
    # What a finished run is keyed by (_same_run), recorded in its curve.json and in a resumable run's partial one.
    settings = dict(method=method, seed=seed, budget=cfg.budget, eval_every=cfg.eval_every, quick=cfg.quick,
                    eval_episodes=cfg.eval_episodes, local_iterations=cfg.local_iterations, folds=cfg.folds,
                    num_envs=cfg.num_envs if "num_envs" in _fields_of(base) else None, k=spec.k, dof=spec.dof)
    t0 = time.time()
    res = RUNNERS[base](where, cfg, seed, device, say, **({"meta": settings} if base in RESUMABLE else {}))
    # A resumed run's processes took longer than this one: its runner gives the whole run's time.
    res.update(**settings, total_wall_s=res.get("total_wall_s", round(time.time() - t0, 1)), device=device,
               **({"layer2": _layer2_settings(cfg)} if base in ("reuse", "reuse_pretrained") else {}),
               **({"layer1": _layer1_settings(cfg)} if base == "reuse" else {}))
    write_json(path, res)
    if os.path.isfile(os.path.join(where, PARTIAL)):
        os.remove(os.path.join(where, PARTIAL))  # curve.json holds it all now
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


def compare(out: str, cfg: CompareConfig, device: str = "cpu", jobs: int = 1, argv_of=None, say=print) -> dict:
    """Run every (method, seed) of ``cfg`` (in-process, or as ``jobs`` child processes), then :func:`report`."""
    say(f"[compare] methods {list(cfg.methods)}, seeds {list(cfg.seeds)}, {cfg.folds} folds, budget "
        f"{cfg.budget / 1e6:.4g}M env steps each, held-out evaluation every {cfg.eval_every / 1e6:.4g}M steps on "
        f"{cfg.eval_episodes} goals; writing {out}")
    if jobs > 1 and argv_of is not None:
        run_parallel(out, cfg, jobs, device, argv_of, say)
    else:
        for s in cfg.seeds:
            for m in cfg.methods:
                run_one(out, cfg, m, s, device, say)
    return report(out, cfg, say)
