"""What `modsnake compare` runs: its methods, settings (CompareConfig), run directories and the presets each
method trains with."""

from __future__ import annotations

import os
from dataclasses import dataclass

from ..envs.stages import STAGES
from ..validate import ConfigError

#: What runs when ``--methods`` is not given (plus reuse_pretrained when ``--local`` is): each is the last stage
#: of its method in the stage table (reuse = layer 1 + layer 2).
DEFAULT_METHODS = tuple(e.compare_method for e in STAGES.values() if e.compare_method)


#: Every method `compare` knows: those, reuse_pretrained (layer 2 alone over a trained local policy) and ik (the
#: textbook controller: no learning, zero env steps); ``reuse:N`` is the reuse method with N layer-1 iterations.
METHODS = (*DEFAULT_METHODS, "reuse_pretrained", "ik", "skrl_ppo", "mappo", "ippo")


#: The success rate whose first crossing the comparison reports (and a lower one beside it).
TARGET = 0.9


LOW_TARGET = 0.8


CURVE_COLUMNS = ("method", "seed", "env_steps", "success_rate", "mean_final_distance_m", "train_wall_s", "phase")


REWARD_COLUMNS = ("method", "seed", "env_steps", "task_reward")


#: Small runs for smoke tests: every stage a few iterations on a few worlds.
QUICK_PPO = {"num_envs": 16, "eval_every": 0, "eval_episodes": 16}


QUICK_A3C = {"eval_episodes": 16, "a3c": {"worlds_per_worker": 8, "hidden": [32, 32]}}


#: What ``--quick`` changes of the comparison itself (flags given beside it win): one seed, a few thousand steps,
#: so the whole comparison is a smoke test of a minute or two on a CPU, not the 1e7-step measurement. The budget
#: leaves room for two layer-2 iterations after layer 1 (16 worlds x 8 global steps x 25 control steps each; 4 x 50
#: from 8 folds on).
QUICK_COMPARE = {"budget": 8000, "eval_every": 2000, "eval_episodes": 16, "seeds": (0,)}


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
    # worlds of reuse's layer 2 alone (None: num_envs). A layer-2 iteration is num_steps_per_env x decimation
    # control steps per world (200), so at 4096 worlds 0.8M env steps buy one update; the preset's 1024 buys four.
    layer2_envs: int | None = None  # [-]
    # reuse's layer 1 picks its fold by the theta = 0 stack of this many folds on validation goals (None: the
    # comparison's own folds, the snake it is about; 0: by the fold alone). Chosen on validation: on 6 and 8 folds
    # the 2-fold pick kept a worse iterate for 3 of 10 GPU runs (docs/lab/comparison.md §34)
    stack_validation: int | None = None  # [-]

    def __post_init__(self):
        from .. import validate as v

        self.seeds, self.methods = tuple(self.seeds), tuple(self.methods)
        v.int_at_least("--budget", self.budget, 1)
        v.int_at_least("--eval-every", self.eval_every, 1)
        v.int_at_least("--eval-episodes", self.eval_episodes, 1)
        v.int_at_least("--folds", self.folds, 1)
        from ..train.presets import MAX_STACK_FOLDS, MAX_WORLDS

        for flag, worlds in (("--num-envs", self.num_envs), ("--layer2-envs", self.layer2_envs)):
            if worlds is not None:
                v.int_in_range(flag, worlds, 1, MAX_WORLDS)
        if self.stack_validation is not None:
            v.int_in_range("--stack-validation", self.stack_validation, 0, MAX_STACK_FOLDS)
        # each flag sets one layer of reuse: refused where no method has that layer
        for flag, value, has_it in (("--stack-validation", self.stack_validation, ("reuse",)),
                                    ("--layer2-envs", self.layer2_envs, ("reuse", "reuse_pretrained"))):
            if value is not None and not any(split_method(m)[0] in has_it for m in self.methods):
                raise ConfigError(f"{flag}: got {value} but --methods {list(self.methods)} has no method with that "
                                  f"layer, allowed: {flag} only with {', '.join(has_it)} (or reuse:N)")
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
    from ..spec import SnakeSpec
    from ..train.presets import load_preset

    return SnakeSpec.from_dict({**load_preset("flat")["spec"], "n": cfg.folds})


def _spec_overrides(cfg: CompareConfig) -> dict:
    return {"spec": {"n": cfg.folds}}


def _local_overrides(cfg: CompareConfig) -> dict:
    """Layer 1's preset overrides (the fold is the snake's, so no spec): --quick's small runs, then --num-envs
    (which wins over --quick's worlds). A3C keeps its own workers' worlds."""
    return {**(QUICK_PPO if cfg.quick else {}), **({"num_envs": cfg.num_envs} if cfg.num_envs is not None else {})}


def _layer1_overrides(cfg: CompareConfig) -> dict:
    """Reuse's layer-1 preset overrides: the worlds of :func:`_local_overrides`, ``--stack-validation`` (by
    default the comparison's folds) and a float32 update."""
    folds = cfg.folds if cfg.stack_validation is None else cfg.stack_validation
    # float32 as every other method's update (the local preset's "auto" bfloat16 is measured for layer 1 alone, not
    # for flat PPO), so the methods share their numerics and finished runs read back as they trained
    float32 = {"algorithm": {"use_mixed_precision": False}}
    # the probe on every validation goal and from the first one, as before stack_validation_episodes and
    # stack_validation_from: finished comparisons stay comparable; and without the one-fold gate
    # (stack_validation_alone_within) or the GPU's tier of worlds and iterations (on_device), which came after them
    # (so a comparison's layer 1 is the same run on either device, its steps counted in the budget alike)
    return {**_local_overrides(cfg), "stack_validation": folds, "stack_validation_episodes": None,
            "stack_validation_from": 0, "stack_validation_alone_within": None, "runner": float32, "on_device": None}


def _ppo_overrides(cfg: CompareConfig) -> dict:
    """Preset overrides of the n-fold PPO stages (layer 2, flat PPO): layer 1's and the snake's folds."""
    return {**_local_overrides(cfg), **_spec_overrides(cfg)}


def _layer2_overrides(cfg: CompareConfig) -> dict:
    """Layer 2's preset overrides: the n-fold PPO stages', with ``--layer2-envs`` worlds when given."""
    # one process, as every other method's PPO run (and as the comparisons made before "auto"), so that --jobs
    # runs share the cores the same way and finished runs read back as they trained
    return {**_ppo_overrides(cfg), "processes": 1,
            **({"num_envs": cfg.layer2_envs} if cfg.layer2_envs is not None else {})}
