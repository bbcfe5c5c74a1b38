"""`modsnake compare`: the reuse method against flat PPO and A3C under one env-step budget, over seeds.

Every (method, seed) run writes ``OUT/METHOD/seedS/curve.json`` (held-out success at fixed env-step intervals and
the task-reward trend); a run whose file exists is skipped, so an interrupted comparison continues where it
stopped. The report reads those files only: ``curves.csv``, ``rewards.csv``, ``summary.json`` (steps to 80 % and
90 % per method and seed, their interquartile mean and 95 % bootstrap interval, the flat / reuse ratio) and the
two figures ``success.png`` and ``reward.png``. :func:`scaling_report` reads several comparison directories (one
per snake size, ``--folds N``) and plots steps to the targets against the snake's DOF.

The reuse method's steps include layer 1's: its curve runs over the whole budget, first the zero-theta stack
with the local policy as it trains (what layer 2 starts from), then the global policy over the frozen one. The
seam point, at the end of layer 1, judges the very local policy that layer 2 then reuses (the exported,
best-validated one), not the last iteration's. ``reuse_pretrained`` is layer 2 alone over a local policy the
user already has (``--local DIR``): its curve starts at zero and its budget is all layer 2.

No step past the budget is trained or counted: PPO iterations are rounded down to fit, A3C's workers stop one
rollout each early (their last rollouts run asynchronously), and any point past the budget (a run from before
these rules) is dropped from every figure and number. Every
steps-to-X figure is the first held-out evaluation at or above X, so it is known only to within the gap between
evaluations: the report states that step resolution beside it.
"""

from __future__ import annotations

import csv
import dataclasses
import glob
import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass

from .envs.stages import STAGES, Stage
from .validate import ConfigError

#: What runs when ``--methods`` is not given (plus reuse_pretrained when ``--local`` is): each is the last stage
#: of its method in the stage table (reuse = layer 1 + layer 2).
DEFAULT_METHODS = tuple(e.compare_method for e in STAGES.values() if e.compare_method)
#: Every method `compare` knows: those, reuse_pretrained (layer 2 alone over a trained local policy) and ik (the
#: textbook controller: no learning, zero env steps); ``reuse:N`` is the reuse method with N layer-1 iterations.
METHODS = (*DEFAULT_METHODS, "reuse_pretrained", "ik")
#: The success rate whose first crossing the comparison reports (and a lower one beside it).
TARGET = 0.9
LOW_TARGET = 0.8
CURVE_COLUMNS = ("method", "seed", "env_steps", "success_rate", "mean_final_distance_m", "train_wall_s", "phase")
REWARD_COLUMNS = ("method", "seed", "env_steps", "task_reward")
#: Small runs for smoke tests: every stage a few iterations on a few worlds.
QUICK_PPO = {"num_envs": 16, "eval_every": 0, "eval_episodes": 16}
QUICK_A3C = {"eval_episodes": 16, "a3c": {"worlds_per_worker": 8, "hidden": [32, 32]}}
#: What ``--quick`` changes of the comparison itself (flags given beside it win): one seed, a few thousand steps,
#: so the whole comparison is a smoke test of a minute or two on a CPU, not the 1e7-step measurement.
QUICK_COMPARE = {"budget": 3000, "eval_every": 1000, "eval_episodes": 16, "seeds": (0,)}
#: Fields that must agree for a finished run to be reused, or for runs to be reported together.
RUN_FIELDS = ("budget", "eval_every", "eval_episodes", "quick", "folds", "num_envs")
#: Fields a method does not use, so its finished runs match whatever they are (A3C keeps its workers' worlds; ik
#: trains nothing).
UNUSED_FIELDS = {"a3c": ("num_envs",), "ik": ("num_envs", "budget", "eval_every")}


def _recorded(run: dict, field: str):
    """``field`` of a finished run's curve.json (a RUN_FIELDS name); runs from before --folds are 2-fold."""
    return run.get(field, 2 if field == "folds" else None)


def _fields_of(method: str) -> tuple[str, ...]:
    """The RUN_FIELDS that ``method`` (a name such as "reuse:100") is keyed by."""
    unused = UNUSED_FIELDS.get(split_method(method)[0], ())
    return tuple(f for f in RUN_FIELDS if f not in unused)


@dataclass(kw_only=True)
class CompareConfig:
    """What `modsnake compare` runs."""

    budget: int = 10_000_000  # env control steps per method and seed; reuse: layer 1 + layer 2 [-]
    eval_every: int = 1_000_000  # held-out evaluation interval [env steps]
    eval_episodes: int = 500  # held-out goals per evaluation (the same goals for every method and seed) [-]
    seeds: tuple[int, ...] = (0, 1, 2)
    methods: tuple[str, ...] = DEFAULT_METHODS
    local_iterations: int | None = None  # layer-1 PPO iterations (None: the local preset's)
    quick: bool = False  # tiny worlds and networks: a smoke test of the whole comparison
    folds: int = 2  # folds n of the snake every method trains on (DOF = n * k) [-]
    local_dir: str | None = None  # reuse_pretrained: the trained layer-1 policy directory it reuses
    num_envs: int | None = None  # worlds of every PPO method's runner (None: each preset's; a GPU takes 4096) [-]

    def __post_init__(self):
        from . import validate as v

        self.seeds, self.methods = tuple(self.seeds), tuple(self.methods)
        v.int_at_least("--budget", self.budget, 1)
        v.int_at_least("--eval-every", self.eval_every, 1)
        v.int_at_least("--eval-episodes", self.eval_episodes, 1)
        v.int_at_least("--folds", self.folds, 1)
        if self.num_envs is not None:
            from .train.presets import MAX_WORLDS

            v.int_in_range("--num-envs", self.num_envs, 1, MAX_WORLDS)
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise ConfigError(f"--seeds: got {list(self.seeds)}, allowed: one or more distinct integers")
        for seed in self.seeds:  # a3c runs seed each worker at seed * 1000 + r (train/a3c.py)
            v.int_in_range("--seeds", seed, 0, v.MAX_SEED // 1000)
        bad = [m for m in self.methods if not _valid_method(m)]
        if bad or not self.methods or len(set(self.methods)) != len(self.methods):
            raise ConfigError(f"--methods: got {list(self.methods)}, allowed: distinct names from {list(METHODS)}, "
                              "or reuse:N (the reuse method with N layer-1 iterations)")
        if self.local_iterations is not None:
            v.int_at_least("--local-iterations", self.local_iterations, 1)
        if "reuse_pretrained" in self.methods and self.local_dir is None:
            raise ConfigError("--local: missing, allowed: the layer-1 policy directory that the reuse_pretrained "
                              "method reuses (a 'modsnake train local' output)")
        if self.local_dir is not None and "reuse_pretrained" not in self.methods:
            raise ConfigError(f"--local: got {self.local_dir!r} but --methods {list(self.methods)} has no "
                              "reuse_pretrained, allowed: --local only with reuse_pretrained")


def config_from_flags(quick: bool = False, **given) -> CompareConfig:
    """The comparison the CLI's flags ask for: ``given`` holds the flags that were set (None = not given);
    ``--quick`` brings :data:`QUICK_COMPARE` for the ones that were not, ``--local`` adds reuse_pretrained to the
    default methods."""
    kw = {k: v for k, v in given.items() if v is not None}
    if quick:
        kw = {**QUICK_COMPARE, **kw}
    local_dir = kw.get("local_dir")
    if local_dir is not None and "methods" not in kw:
        kw["methods"] = (*DEFAULT_METHODS, "reuse_pretrained")
    cfg = CompareConfig(quick=quick, **kw)
    if local_dir is not None and not os.path.isfile(os.path.join(local_dir, "policy.pt")):
        # before any run directory is made (a report of finished runs does not need the policy any more)
        raise ConfigError(f"--local: {local_dir} holds no policy.pt, allowed: a 'modsnake train local' output")
    return cfg


def _valid_method(m: str) -> bool:
    base, sep, arg = m.partition(":")
    return base in METHODS and (not sep or (base == "reuse" and arg.isdigit() and int(arg) >= 1))


def split_method(m: str) -> tuple[str, int | None]:
    """"reuse:100" -> ("reuse", 100); "flat" -> ("flat", None)."""
    base, _, arg = m.partition(":")
    return base, int(arg) if arg else None


def only_arg(method: str, seed: int) -> str:
    """The ``--only`` value that hands one (method, seed) run to a child process: ``METHOD:SEED``."""
    return f"{method}:{seed}"


def parse_only(text: str) -> tuple[str, int]:
    """``"reuse:100:0"`` -> ("reuse:100", 0): the seed follows the *last* colon (a method may hold one)."""
    method, sep, seed = text.rpartition(":")
    try:
        value = int(seed)
    except ValueError:
        value = None
    if not sep or value is None or not _valid_method(method):
        raise ConfigError(f"--only: got {text!r}, allowed: METHOD:SEED, e.g. reuse:100:0 or flat:2")
    return method, value


def run_dir(out: str, method: str, seed: int) -> str:
    """Where one (method, seed) run writes."""
    return os.path.join(out, method.replace(":", "_l1_"), f"seed{seed}")


def iterations_within(budget: int, steps_per_iteration: int, what: str) -> int:
    """Whole iterations of ``steps_per_iteration`` env steps that fit in ``budget`` (rounded down: no step past
    the budget); ConfigError if not even one fits."""
    its = budget // steps_per_iteration
    if its < 1:
        raise ConfigError(f"--budget: {budget} steps leave no room for one {what} iteration "
                          f"({steps_per_iteration} steps), allowed: a larger --budget")
    return its


def snake_of(cfg: CompareConfig):
    """The n-fold snake every method of ``cfg`` trains on (the flat preset's spec with n = ``cfg.folds``)."""
    from .spec import SnakeSpec
    from .train.presets import load_preset

    return SnakeSpec.from_dict({**load_preset("flat")["spec"], "n": cfg.folds})


def _spec_overrides(cfg: CompareConfig) -> dict:
    return {"spec": {"n": cfg.folds}}


def _local_overrides(cfg: CompareConfig) -> dict:
    """Layer 1's preset overrides (the fold is the snake's, so no spec): --quick's small runs, then --num-envs
    (which wins over --quick's worlds). A3C keeps its own workers' worlds."""
    return {**(QUICK_PPO if cfg.quick else {}), **({"num_envs": cfg.num_envs} if cfg.num_envs is not None else {})}


def _ppo_overrides(cfg: CompareConfig) -> dict:
    """Preset overrides of the n-fold PPO stages (layer 2, flat PPO): layer 1's and the snake's folds."""
    return {**_local_overrides(cfg), **_spec_overrides(cfg)}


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


def _global_preset(cfg: CompareConfig, seed: int):
    """(overrides, resolved preset, env steps per iteration) of layer 2 on ``cfg``'s snake."""
    from .envs import ReuseConfig
    from .train.driver import resolve_preset

    overrides = _ppo_overrides(cfg)
    preset = resolve_preset("global", overrides, seed)
    per_it = (preset["num_envs"] * preset["runner"]["num_steps_per_env"]
              * ReuseConfig.from_dict(preset["reuse"]).decimation)
    return overrides, preset, per_it


def _layer2_settings(cfg: CompareConfig) -> dict:
    """What a reuse run's layer 2 was made with beyond RUN_FIELDS: the resolved ReuseConfig and the θ network, so
    a finished run of another preset is not read back as today's."""
    from .envs import ReuseConfig

    _, preset, _ = _global_preset(cfg, 0)
    actor = preset["runner"]["actor"]
    return {"reuse": ReuseConfig.from_dict(preset["reuse"]).to_dict(), "hidden_dims": list(actor["hidden_dims"])}


def _layer2(out: str, local_dir: str, cfg: CompareConfig, seed: int, device: str, say, offset: int) -> tuple:
    """Layer 2 over the frozen policy in ``local_dir`` for the whole iterations left of the budget after
    ``offset`` steps: (its Curve, its metrics)."""
    from .curves import Curve
    from .train.driver import train_global

    overrides, _, per_it = _global_preset(cfg, seed)
    its = iterations_within(cfg.budget - offset, per_it, "layer-2")
    curve = Curve(cfg.eval_every, cfg.eval_episodes, offset=offset, phase="layer 2")
    global_dir = os.path.join(out, "global")
    say(f"[compare] reuse seed {seed}: layer 2, {its} iterations -> {global_dir}")
    gm = train_global(global_dir, local_dir, device=device, overrides={**overrides, "eval_every": 0}, seed=seed,
                      iterations=its, curve=curve, force=True)
    return curve, gm


def _run_reuse(out: str, cfg: CompareConfig, seed: int, device: str, say) -> dict:
    """Layer 1 (``cfg.local_iterations`` or the preset's iterations) with the whole-task zero-theta probe, then
    layer 2 until the budget is spent."""
    from .curves import Curve
    from .envs import ReachConfig, ReuseConfig, ReuseEnv
    from .evaluate import HELD_OUT_SEED, run_episodes
    from .policy_io import load_policy_dir
    from .train.driver import resolve_preset, train_local

    quick = _local_overrides(cfg)
    local_its = cfg.local_iterations or (2 if cfg.quick else None)
    local_preset = resolve_preset("local", quick, seed, iterations=local_its)
    _, global_preset, per_global_it = _global_preset(cfg, seed)
    spec = snake_of(cfg)
    local_steps = local_preset["iterations"] * local_preset["num_envs"] * local_preset["runner"]["num_steps_per_env"]
    if cfg.budget - local_steps < per_global_it:
        raise ConfigError(f"--budget: got {cfg.budget}, allowed: more than layer 1's {local_steps} steps plus one "
                          f"layer-2 iteration ({per_global_it} steps) (or a smaller --local-iterations)")

    live = LiveLocal(ReachConfig.from_dict(local_preset["reach"]))
    probe = ReuseEnv(spec, live, ReachConfig.from_dict(global_preset["reach"]).held_out(),
                     ReuseConfig.from_dict(global_preset["reuse"]), cfg.eval_episodes, device, seed=HELD_OUT_SEED)

    def zero_theta(local_policy):  # the whole stack at theta = 0 with this local policy (tensor -> action)
        probe.local_policy = local_policy
        return run_episodes(probe, lambda obs: obs["policy"].new_zeros(probe.num_envs, probe.num_actions))

    def zero_theta_stack(pol):  # the in-training policy (an rsl-rl model taking a TensorDict)
        live.actor = pol
        return zero_theta(live.policy)

    c1 = Curve(cfg.eval_every, cfg.eval_episodes, rewards=False, phase="layer 1 (theta = 0)",
               evaluate=zero_theta_stack)
    local_dir = os.path.join(out, "local")
    say(f"[compare] reuse seed {seed}: layer 1, {local_steps} steps -> {local_dir}")
    # force: run_one has decided to (re)train this run (no matching curve.json), whatever an earlier one left.
    lm = train_local(local_dir, device=device, overrides=quick, seed=seed, iterations=local_its, curve=c1, force=True)
    # The seam: layer 2 reuses the exported policy.pt (the best validated iteration), not the last iteration
    # that the layer-1 curve judged at its end; the point at the end of layer 1 must be that policy's.
    seam_steps = lm["env_steps"]
    exported = load_policy_dir(local_dir, device)
    c1.points = [p for p in c1.points if p["env_steps"] < seam_steps]
    c1.record(seam_steps, zero_theta(exported.policy), lm["train_wall_s"])
    c1.points[-1]["local_policy_iteration"] = lm["selected_iteration"]
    c2, gm = _layer2(out, local_dir, cfg, seed, device, say, offset=seam_steps)
    return {"points": c1.points + c2.points, "rewards": c2.rewards, "final_success_rate": gm["success_rate"],
            "env_steps": lm["env_steps"] + gm["env_steps"], "layer1_env_steps": lm["env_steps"],
            "local_success_rate": lm["success_rate"], "local_selected_iteration": lm["selected_iteration"],
            "local_iterations_trained": lm["iterations"],
            "train_wall_s": lm["train_wall_s"] + gm["train_wall_s"]}


def _run_reuse_pretrained(out: str, cfg: CompareConfig, seed: int, device: str, say) -> dict:
    """Layer 2 alone over the already-trained local policy in ``cfg.local_dir``: the whole budget is layer 2's
    (the local policy's own training steps are not counted; they are recorded as ``local_env_steps``)."""
    from .train.run_dir import recorded_env_steps

    local_dir = cfg.local_dir
    if local_dir is None:  # CompareConfig refuses reuse_pretrained without --local; a direct call may not
        raise ConfigError("--local: missing, allowed: the layer-1 policy directory that reuse_pretrained reuses")
    c2, gm = _layer2(out, local_dir, cfg, seed, device, say, offset=0)
    return {"points": c2.points, "rewards": c2.rewards, "final_success_rate": gm["success_rate"],
            "env_steps": gm["env_steps"], "layer1_env_steps": 0, "local_dir": os.path.abspath(local_dir),
            "local_env_steps": recorded_env_steps(local_dir), "train_wall_s": gm["train_wall_s"]}


def _run_flat(out: str, cfg: CompareConfig, seed: int, device: str, say) -> dict:
    from .curves import Curve
    from .train.driver import resolve_preset, train_stage

    overrides = _ppo_overrides(cfg)
    preset = resolve_preset("flat", overrides, seed)
    its = iterations_within(cfg.budget, preset["num_envs"] * preset["runner"]["num_steps_per_env"], "flat PPO")
    curve = Curve(cfg.eval_every, cfg.eval_episodes, phase="flat PPO")
    say(f"[compare] flat seed {seed}: {its} iterations -> {out}")
    m = train_stage("flat", out, device=device, overrides={**overrides, "eval_every": 0}, seed=seed, iterations=its,
                    curve=curve, force=True)
    return {"points": curve.points, "rewards": curve.rewards, "final_success_rate": m["success_rate"],
            "env_steps": m["env_steps"], "train_wall_s": m["train_wall_s"]}


def _run_a3c(out: str, cfg: CompareConfig, seed: int, device: str, say) -> dict:
    from .curves import Curve
    from .train.a3c import A3CConfig
    from .train.driver import train_a3c_stage
    from .train.presets import load_preset
    from .validate import from_dict

    a3c = {**load_preset("a3c")["a3c"], **(QUICK_A3C["a3c"] if cfg.quick else {})}
    ac = from_dict(A3CConfig, {**a3c, "total_env_steps": cfg.budget}, "A3CConfig")
    # A worker starts a rollout while the shared count is below total_env_steps and adds its steps after it, so
    # all workers together can pass the total by workers x one rollout: stop that much early to stay within.
    chunk = ac.worlds_per_worker * ac.n_steps
    cap = cfg.budget - ac.workers * chunk + 1
    if cap < chunk:
        raise ConfigError(f"--budget: {cfg.budget} steps leave no room for A3C's {ac.workers} workers x one rollout "
                          f"({chunk} steps each), allowed: a larger --budget")
    overrides = {**(QUICK_A3C if cfg.quick else {}), "a3c": {**a3c, "total_env_steps": cap}, **_spec_overrides(cfg)}
    curve = Curve(cfg.eval_every, cfg.eval_episodes, phase="A3C")
    say(f"[compare] a3c seed {seed}: {cfg.budget} steps -> {out}")
    # A3C's workers share CPU tensors (Hogwild): it runs on the CPU whatever --device the PPO methods use.
    m = train_a3c_stage(out, device="cpu", overrides=overrides, seed=seed, curve=curve, force=True)
    return {"points": curve.points, "rewards": curve.rewards, "final_success_rate": m["success_rate"],
            "env_steps": m["env_steps"], "train_wall_s": m["train_wall_s"]}


def _run_ik(out: str, cfg: CompareConfig, seed: int, device: str, say) -> dict:
    """The textbook ceiling: resolved-rate damped-least-squares IK of the whole chain (controllers.ResolvedRateIK)
    on the held-out goals, every control step, through the same joint-target path; no learning, so one point at
    0 env steps (its seed does not change it: the controller is deterministic)."""
    from .controllers import IKConfig, ResolvedRateIK
    from .envs import FlatEnv, ReachConfig
    from .evaluate import HELD_OUT_SEED, run_episodes
    from .train.presets import load_preset

    spec = snake_of(cfg)
    # The flat baseline's task (its episode, success rule), as its held-out evaluation runs it, with targets.
    task = dataclasses.replace(ReachConfig.from_dict(load_preset("flat")["reach"]).held_out(), action_mode="absolute")
    ik = IKConfig()
    say(f"[compare] ik seed {seed}: {cfg.eval_episodes} held-out goals on {spec.n} folds -> {out}")
    env = FlatEnv(spec, task, num_envs=cfg.eval_episodes, device=device, seed=HELD_OUT_SEED)
    t0 = time.time()
    r = run_episodes(env, ResolvedRateIK(env, ik).act)
    point = {"env_steps": 0, "success_rate": r["success_rate"], "mean_final_distance_m": r["mean_final_distance_m"],
             "train_wall_s": 0.0, "phase": "ik"}
    return {"points": [point], "rewards": [], "final_success_rate": r["success_rate"], "env_steps": 0,
            "median_final_distance_m": r["median_final_distance_m"], "ik": ik.to_dict(),
            "train_wall_s": 0.0, "eval_wall_s": round(time.time() - t0, 1)}


def _runner_of(stage: Stage):
    """How a method is run, from its last stage's entry: over a frozen local policy (layers 1 and 2), one PPO
    stage, or A3C."""
    if stage.needs_local:
        return _run_reuse
    return _run_flat if stage.trainer == "ppo" else _run_a3c


#: Method name -> ``runner(out, cfg, seed, device, say) -> curve dict``; reuse_pretrained is the reuse method's
#: layer 2 alone (its stage is the same as reuse's last one).
RUNNERS = {**{e.compare_method: _runner_of(e) for e in STAGES.values() if e.compare_method},
           "reuse_pretrained": _run_reuse_pretrained, "ik": _run_ik}


def _same_run(done: dict, cfg: CompareConfig, base: str) -> bool:
    """Whether a finished run's curve.json was made with ``cfg`` (runs from before --folds are 2-fold)."""
    if any(_recorded(done, k) != getattr(cfg, k) for k in _fields_of(base)):
        return False
    if base in ("reuse", "reuse_pretrained") and done.get("layer2") != _layer2_settings(cfg):
        return False  # run with another layer-2 preset (e.g. before ik_local became the default anchor)
    if base == "reuse":
        return done.get("local_iterations") == cfg.local_iterations
    if base == "reuse_pretrained":
        return cfg.local_dir is not None and done.get("local_dir") == os.path.abspath(cfg.local_dir)
    if base == "ik":
        from .controllers import IKConfig

        return done.get("ik") == IKConfig().to_dict()
    return True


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
        if _same_run(done, cfg, base):
            say(f"[compare] {method} seed {seed}: done before, reading {path}")
            return done
    os.makedirs(where, exist_ok=True)
    t0 = time.time()
    res = RUNNERS[base](where, cfg, seed, device, say)
    spec = snake_of(cfg)
    res.update(method=method, seed=seed, budget=cfg.budget, eval_every=cfg.eval_every, quick=cfg.quick,
               eval_episodes=cfg.eval_episodes, local_iterations=cfg.local_iterations, folds=cfg.folds,
               num_envs=cfg.num_envs if "num_envs" in _fields_of(base) else None,
               k=spec.k, dof=spec.dof, total_wall_s=round(time.time() - t0, 1), device=device,
               **({"layer2": _layer2_settings(cfg)} if base in ("reuse", "reuse_pretrained") else {}))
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
def within_budget(points: list[dict], budget: int) -> list[dict]:
    """The points at or below ``budget`` env steps: nothing past the budget is ever counted."""
    return [p for p in points if p["env_steps"] <= budget]


def first_crossing(points: list[dict], rate: float = TARGET, budget: int | None = None):
    """Env steps of the first point at or above ``rate`` (within ``budget`` if given), or None."""
    for p in points if budget is None else within_budget(points, budget):
        if p["success_rate"] >= rate:
            return p["env_steps"]
    return None


def step_resolution(points: list[dict]) -> int:
    """The largest gap between consecutive evaluations of a curve [env steps]: a first crossing at step s lies
    somewhere in (s - gap, s]."""
    steps = sorted(p["env_steps"] for p in points)
    return max((b - a for a, b in zip(steps, steps[1:])), default=0)


def _order(methods) -> list[str]:
    return sorted(methods, key=lambda m: (METHODS.index(split_method(m)[0]), m))


def discover(out: str, methods=None, seeds=None) -> CompareConfig:
    """The comparison a directory holds, read from its runs' curve.json files (``--report-only``); ``methods``
    and ``seeds``, if given, pick a subset. Runs made with different budgets, intervals or snakes are refused."""
    found = {}
    for path in sorted(glob.glob(os.path.join(out, "*", "seed*", "curve.json"))):
        try:
            with open(path) as f:
                r = json.load(f)
            found[(r["method"], int(r["seed"]))] = r
        except (OSError, ValueError, KeyError, TypeError):
            raise ConfigError(f"--report-only: {path} is not a comparison run's curve.json, allowed: files written "
                              "by 'modsnake compare'") from None
    if not found:
        raise ConfigError(f"--out: {out} holds no runs (no METHOD/seedS/curve.json), allowed: a directory written "
                          "by 'modsnake compare'")
    if methods:
        found = {k: r for k, r in found.items() if k[0] in methods}
    if seeds:
        found = {k: r for k, r in found.items() if k[1] in seeds}
    if not found:
        raise ConfigError(f"--methods/--seeds: none of {out}'s runs match, allowed: a method and seed it holds")
    # The comparison's fields from a run that uses them (ik ignores the budget, A3C the worlds).
    first = next((r for (m, _), r in found.items() if "budget" in _fields_of(m)), next(iter(found.values())))
    for field in RUN_FIELDS:
        values = sorted({json.dumps(_recorded(r, field)) for (m, _), r in found.items()
                         if field in _fields_of(m)})
        if len(values) > 1:
            raise ConfigError(f"--report-only: the runs in {out} differ in {field} ({', '.join(values)}), allowed: "
                              "one comparison per directory (or pick runs with --methods / --seeds)")
    ms = _order({m for m, _ in found})
    ss = sorted({s for _, s in found})
    missing = [f"{m} seed {s}" for m in ms for s in ss if (m, s) not in found]
    if missing:
        raise ConfigError(f"--report-only: {out} lacks {', '.join(missing)}, allowed: finish those runs or pick the "
                          "complete ones with --methods / --seeds")
    local_dir = next((r.get("local_dir") for r in found.values() if r.get("local_dir")), None)
    return CompareConfig(budget=first["budget"], eval_every=first["eval_every"], eval_episodes=first["eval_episodes"],
                         seeds=tuple(ss), methods=tuple(ms), quick=bool(first.get("quick")),
                         folds=_recorded(first, "folds"), local_dir=local_dir if "reuse_pretrained" in ms else None,
                         num_envs=next((_recorded(r, "num_envs") for (m, _), r in found.items()
                                        if "num_envs" in _fields_of(m)), None))


def _load_runs(out: str, cfg: CompareConfig) -> dict:
    runs = {}
    for m in cfg.methods:
        for s in cfg.seeds:
            path = os.path.join(run_dir(out, m, s), "curve.json")
            if not os.path.isfile(path):
                raise ConfigError(f"compare: {path} missing, allowed: run the comparison first")
            with open(path) as f:
                r = json.load(f)
            r["points"] = within_budget(r["points"], cfg.budget)
            r["rewards"] = within_budget(r["rewards"], cfg.budget)
            runs[(m, s)] = r
    return runs


def summarize(runs: dict, cfg: CompareConfig) -> dict:
    """summary.json's content from the runs' (budget-clipped) curves: per method and seed, steps to the two
    targets, best and final success; over seeds, their IQM and 95 % bootstrap interval (:mod:`.stats`)."""
    from .stats import seed_summary

    spec = snake_of(cfg)
    resolution = max(step_resolution(r["points"]) for r in runs.values())
    summary = {"budget": cfg.budget, "eval_every": cfg.eval_every, "eval_episodes": cfg.eval_episodes,
               "seeds": list(cfg.seeds), "folds": cfg.folds, "k": spec.k, "dof": spec.dof,
               "target_success_rate": TARGET, "low_target_success_rate": LOW_TARGET,
               "step_resolution": resolution,
               "steps_to_note": ("env steps of the first held-out evaluation at or above the target, within the "
                                 "budget; the crossing lies up to step_resolution steps before it. Over seeds: "
                                 "interquartile mean and 95 % percentile-bootstrap interval; a seed that never "
                                 "reached the target is counted at the budget, making them lower bounds."),
               "methods": {}}
    for m in cfg.methods:
        pts = {s: runs[(m, s)]["points"] for s in cfg.seeds}
        to90 = {s: first_crossing(pts[s], TARGET) for s in cfg.seeds}
        to80 = {s: first_crossing(pts[s], LOW_TARGET) for s in cfg.seeds}
        summary["methods"][m] = {
            "steps_to_target": seed_summary(to90, censor_at=cfg.budget),
            "steps_to_low_target": seed_summary(to80, censor_at=cfg.budget),
            "seeds_reaching_target": sum(v is not None for v in to90.values()),
            "seeds_reaching_low_target": sum(v is not None for v in to80.values()),
            "final_success_rate": seed_summary({s: runs[(m, s)]["final_success_rate"] for s in cfg.seeds}),
            "best_success_rate": seed_summary({s: max(p["success_rate"] for p in pts[s]) for s in cfg.seeds}),
            "env_steps_per_seed": {s: runs[(m, s)]["env_steps"] for s in cfg.seeds},
            "step_resolution": max(step_resolution(pts[s]) for s in cfg.seeds),
        }
    summary["ratio_flat_over_reuse"] = {m: _ratio(summary, cfg.budget, m) for m in cfg.methods
                                        if m.startswith("reuse")}
    return summary


def report(out: str, cfg: CompareConfig, say=print) -> dict:
    """Write curves.csv, rewards.csv, summary.json and the two figures from the runs' curve.json files."""
    from .figures import plot_rewards, plot_success
    from .policy_io import write_json

    runs = _load_runs(out, cfg)
    _write_csv(os.path.join(out, "curves.csv"), CURVE_COLUMNS,
               [{"method": m, "seed": s, **p} for (m, s), r in runs.items() for p in r["points"]])
    _write_csv(os.path.join(out, "rewards.csv"), REWARD_COLUMNS,
               [{"method": m, "seed": s, **p} for (m, s), r in runs.items() for p in r["rewards"]])
    summary = summarize(runs, cfg)
    write_json(os.path.join(out, "summary.json"), summary)
    # Every run's own record (final success, steps, layer-1 choice, wall time) beside the summary, so that
    # checking in a comparison's report directory checks in the metrics of every run it reports.
    write_json(os.path.join(out, "runs.json"), {m: {s: {k: v for k, v in runs[(m, s)].items()
                                                       if k not in ("points", "rewards")} for s in cfg.seeds}
                                                for m in cfg.methods})
    plot_success(os.path.join(out, "success.png"), runs, cfg, TARGET, summary["step_resolution"])
    plot_rewards(os.path.join(out, "reward.png"), runs, cfg)
    say(format_table(summary))
    say(f"[compare] wrote {out}/curves.csv, rewards.csv, summary.json, runs.json, success.png, reward.png")
    return summary


def _ratio(summary: dict, budget: int, reuse_key: str = "reuse") -> dict | None:
    """steps_flat / steps_reuse to the target (IQMs over seeds); a lower bound when flat PPO did not reach it on
    every seed (those seeds count at the budget); None when the reuse method did not; value None (unbounded) when
    the reuse method was at the target at step 0."""
    ms = summary["methods"]
    if reuse_key not in ms or "flat" not in ms:
        return None
    reuse, flat = ms[reuse_key]["steps_to_target"], ms["flat"]["steps_to_target"]
    if reuse["iqm"] is None or reuse["censored"] or flat["iqm"] is None:
        return None
    if reuse["iqm"] == 0:  # at the target from its first evaluation (a trained local policy at theta = 0)
        return {"value": None, "kind": f"unbounded (the IQM of {reuse_key}'s steps to the target is 0: at the "
                                       "target from its first evaluation)"}
    if flat["censored"]:
        return {"value": flat["iqm"] / reuse["iqm"],
                "kind": f"lower bound (flat PPO did not reach the target on {flat['censored']} of {flat['n']} seeds "
                        f"within {budget} steps)"}
    return {"value": flat["iqm"] / reuse["iqm"], "kind": "measured"}


def _unit(steps: float) -> tuple[float, str]:
    """(scale, unit) to print step counts of this size: millions, or thousands for smoke-test budgets."""
    return (1e6, "M") if steps >= 1e6 else (1e3, "k")


def _per_seed(s: dict, scale: float = 1e6, unit: str = "M") -> str:
    return " / ".join("never" if v is None else f"{v / scale:.2f}{unit}" for v in s["per_seed"].values())


def format_table(summary: dict) -> str:
    """The steps-to-target table as Markdown, with the step resolution and the statistics it uses."""
    from .stats import format_estimate

    pct = round(100 * summary["target_success_rate"])
    low = round(100 * summary["low_target_success_rate"])
    n = len(summary["seeds"])
    sc, u = _unit(summary["budget"])
    lines = [f"| method | seeds at {low} % | env steps to {low} % | seeds at {pct} % | env steps to {pct} % | "
             f"per seed to {pct} % | final held-out success | best held-out success |",
             "|---|---:|---:|---:|---:|---|---:|---:|"]
    for m, r in summary["methods"].items():
        lines.append(f"| {m} | {r['seeds_reaching_low_target']}/{n} | "
                     f"{format_estimate(r['steps_to_low_target'], sc, u)} | {r['seeds_reaching_target']}/{n} | "
                     f"{format_estimate(r['steps_to_target'], sc, u)} | {_per_seed(r['steps_to_target'], sc, u)} | "
                     f"{format_estimate(r['final_success_rate'], 0.01, ' %', 1)} | "
                     f"{format_estimate(r['best_success_rate'], 0.01, ' %', 1)} |")
    lines.append(f"\n{summary.get('folds', 2)} folds ({summary.get('dof', '?')} DOF), budget "
                 f"{summary['budget'] / sc:.2f}{u} env steps per method and seed, {n} seed{'s' * (n != 1)}. Env steps "
                 f"to X %: the first held-out evaluation at or above X % within the budget; evaluations every "
                 f"{summary['eval_every'] / sc:.2f}{u} steps, so each is known to within "
                 f"{summary['step_resolution'] / sc:.3f}{u} steps (the curves' step resolution). Cells: interquartile "
                 "mean [95 % bootstrap interval] over seeds (with fewer than 4 seeds the IQM is the mean); "
                 "≥: a lower bound, seeds that never reached X counted at the budget.")
    for m, ratio in summary.get("ratio_flat_over_reuse", {}).items():
        if ratio and ratio["value"] is None:
            lines.append(f"\nsteps_flat / steps_{m} to {pct} %: {ratio['kind']}")
        elif ratio:
            lines.append(f"\nsteps_flat / steps_{m} to {pct} % (IQMs) = {ratio['value']:.2f} ({ratio['kind']})")
        else:
            lines.append(f"\nsteps_flat / steps_{m}: not defined ({m} did not reach {pct} % on every seed, or no "
                         "flat run)")
    return "\n".join(lines)


def _write_csv(path: str, columns, rows) -> None:
    tmp = f"{path}.tmp"
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    os.replace(tmp, path)


# ---------------------------------------------------------------------- several snake sizes
def scaling_report(dirs, out: str, say=print) -> dict:
    """Steps to 80 % and 90 % against the snake's DOF, one line per method, from several comparison directories
    (each a ``modsnake compare --folds N`` output with its summary.json): writes OUT/scaling.json, scaling.md and
    scaling.png; a method that never reached a target within a directory's budget is marked at that budget."""
    from .figures import plot_scaling
    from .policy_io import write_json

    rows = []
    for d in dirs:
        path = os.path.join(d, "summary.json")
        try:
            with open(path) as f:
                s = json.load(f)
        except OSError:
            raise ConfigError(f"--scaling: {path} missing, allowed: a 'modsnake compare' directory (rebuild its "
                              f"summary with: modsnake compare --report-only --out {d})") from None
        if "steps_to_target" not in next(iter(s["methods"].values()), {}):
            raise ConfigError(f"--scaling: {path} is an older summary, allowed: one rebuilt with "
                              f"'modsnake compare --report-only --out {d}'")
        for m, r in s["methods"].items():
            rows.append({"dir": d, "method": m, "folds": s["folds"], "dof": s["dof"], "budget": s["budget"],
                         "step_resolution": s["step_resolution"], "seeds": len(s["seeds"]),
                         "to_target": r["steps_to_target"], "to_low_target": r["steps_to_low_target"],
                         "ratio_flat_over_this": s["ratio_flat_over_reuse"].get(m)})
    if len({(r["method"], r["dof"]) for r in rows}) != len(rows):
        raise ConfigError("--scaling: two directories hold the same method at the same DOF, allowed: one "
                          "directory per snake size")
    rows.sort(key=lambda r: (METHODS.index(split_method(r["method"])[0]), r["method"], r["dof"]))
    os.makedirs(out, exist_ok=True)
    result = {"target_success_rate": TARGET, "low_target_success_rate": LOW_TARGET, "rows": rows}
    write_json(os.path.join(out, "scaling.json"), result)
    table = format_scaling_table(rows)
    with open(os.path.join(out, "scaling.md"), "w") as f:
        f.write(table + "\n")
    plot_scaling(os.path.join(out, "scaling.png"), rows, (LOW_TARGET, TARGET))
    say(table)
    say(f"[compare] wrote {out}/scaling.json, scaling.md, scaling.png")
    return result


def format_scaling_table(rows: list[dict]) -> str:
    """The DOF table: per method and DOF, steps to 80 % and 90 % (IQM [95 % CI]), seeds, budget, resolution."""
    from .stats import format_estimate

    lines = [f"| method | DOF | seeds | budget | env steps to {round(100 * LOW_TARGET)} % | env steps to "
             f"{round(100 * TARGET)} % | per seed to {round(100 * TARGET)} % | step resolution | steps_flat / steps |",
             "|---|---:|---:|---:|---:|---:|---|---:|---:|"]
    for r in rows:
        ratio = r["ratio_flat_over_this"]
        rtxt = ("-" if not ratio else f"∞ (at {round(100 * TARGET)} % at step 0)" if ratio["value"] is None
                else f"{'≥ ' if ratio['kind'] != 'measured' else ''}{ratio['value']:.2f}")
        lines.append(f"| {r['method']} | {r['dof']} | {r['seeds']} | {r['budget'] / 1e6:.2f}M | "
                     f"{format_estimate(r['to_low_target'], 1e6, 'M')} | {format_estimate(r['to_target'], 1e6, 'M')}"
                     f" | {_per_seed(r['to_target'])} | {r['step_resolution'] / 1e6:.3f}M | {rtxt} |")
    lines.append("\nIQM [95 % bootstrap interval] over seeds; ≥: seeds that never reached the target counted at the "
                 "budget (a lower bound). Step resolution: the largest gap between held-out evaluations.")
    return "\n".join(lines)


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


if __name__ == "__main__":  # pragma: no cover
    sys.exit("run it as: modsnake compare")
