"""Look up a preset by stage name and apply overrides, refusing unknown keys with the allowed ones."""

from __future__ import annotations

import copy

from modsnake_warp.envs.stages import get_stage
from modsnake_warp.spec import MAX_FOLDS, SnakeSpec
from modsnake_warp.validate import (
    MAX_SEED,
    ConfigError,
    at_most,
    boolean,
    in_range,
    int_at_least,
    int_in_range,
    non_negative,
    one_of,
    or_null,
    positive,
)

FREE = ("spec", "reach", "reuse", "a3c")  # sections validated by their dataclasses, not by the preset's keys
#: A preset's key of partial presets by fold count: ``{"8": {"reuse": {...}, "runner": {...}}}`` holds for runs of 8
#: folds or more (the global preset's θ hold is chosen per n on validation goals).
FROM_FOLDS = "from_folds"
#: A preset's key of partial presets by device kind: ``{"cuda": {"num_envs": 4096}}`` holds for runs on that kind
#: of device (layer 1's worlds are nearly free on a GPU and cost their whole share of a CPU's time).
ON_DEVICE = "on_device"
DEVICE_KINDS = ("cpu", "cuda")
#: The top-level sections of partial presets (which null drops), as their errors describe them.
TIER_HINTS = {FROM_FOLDS: "fold count -> partial preset (--set from_folds.8.reuse.decimation=VALUE)",
              ON_DEVICE: "device kind -> partial preset (--set on_device.cuda.num_envs=VALUE)"}


def load_preset(stage: str) -> dict:
    """A deep copy of the preset of ``stage`` (a name in :data:`modsnake_warp.envs.stages.STAGES`)."""
    return copy.deepcopy(get_stage(stage, "preset").preset)


def merge(preset: dict, overrides: dict, where: str = "preset") -> dict:
    """Recursively apply ``overrides`` to ``preset``; a key the preset lacks raises ConfigError (except in the
    free-form sections of FREE, which their dataclasses validate), and so does a section (a dict in the preset) given
    a non-dict, except the top-level tiers (``from_folds``, ``on_device``), which null drops. A tier's partial presets
    are merged as given (a new fold count or device kind, a key the tier did not set): :func:`with_tiers` checks
    each against the whole preset."""
    out = copy.deepcopy(preset)
    for key, value in overrides.items():
        if key not in out:
            raise ConfigError(f"{where}: unknown key {key!r}, allowed: {sorted(out)}")
        if where == "preset" and key in TIER_HINTS and isinstance(out[key], dict) and isinstance(value, dict):
            out[key] = _update(out[key], value)
        elif isinstance(out[key], dict) and not isinstance(value, dict):
            # a section given a scalar would fail later as a TypeError deep inside; the tiers alone may be dropped
            tiers = where == "preset" and key in TIER_HINTS
            if not (tiers and value is None):
                path = f"{where}.{key}"
                hint = path.removeprefix("preset.")
                allowed = (f"a dict of {TIER_HINTS[key]}, or null" if tiers
                           else f"a dict of its fields (--set {hint}.FIELD=VALUE)")
                raise ConfigError(f"{path}: got {value!r}, allowed: {allowed}")
            out[key] = value
        elif key in FREE:
            out[key] = {**out[key], **value}
        elif isinstance(out[key], dict):
            out[key] = merge(out[key], value, f"{where}.{key}")
        else:
            out[key] = value
    return out


def _update(tiers: dict, changes: dict) -> dict:
    """``tiers`` with ``changes`` merged in, dicts recursively, nothing checked (the tiers' checks come after)."""
    out = copy.deepcopy(tiers)
    for key, value in changes.items():
        out[key] = _update(out[key], value) if isinstance(out.get(key), dict) and isinstance(value, dict) else value
    return out


def with_fold_tiers(base: dict, overrides: dict) -> dict:
    """``base`` with ``overrides`` applied (:func:`merge`) and, between the two, every tier of its ``from_folds``
    whose fold count is at most the run's ``spec.n`` (ascending, so a larger count's tier wins over a smaller
    one's): a user's override wins over a tier, a tier over the preset. The ``from_folds`` read is the overridden
    one (``--set from_folds.8.reuse.decimation=...`` changes a tier)."""
    preset = merge(base, overrides)
    tiers = preset.get(FROM_FOLDS)
    if not tiers:
        return preset
    if not isinstance(tiers, dict):
        raise ConfigError(f"preset.{FROM_FOLDS}: got {tiers!r}, allowed: a dict of fold count -> partial preset")
    for key, tier in tiers.items():
        if not (isinstance(key, str) and key.isdigit() and 1 <= int(key) <= MAX_FOLDS) or not isinstance(tier, dict):
            raise ConfigError(f"preset.{FROM_FOLDS}: got {key!r}: {tier!r}, allowed: a fold count in [1, "
                              f"{MAX_FOLDS}] written as a string, mapped to a dict of preset keys")
        merge(base, tier, f"preset.{FROM_FOLDS}.{key}")  # every tier's keys checked, also on runs it does not reach
    n = preset["spec"].get("n", SnakeSpec.n) if isinstance(preset.get("spec"), dict) else SnakeSpec.n
    if isinstance(n, bool) or not isinstance(n, int):
        return preset  # SnakeSpec refuses it, naming spec.n
    out = base
    for key in sorted(tiers, key=int):
        if n >= int(key):
            out = merge(out, tiers[key], f"preset.{FROM_FOLDS}.{key}")
    return preset if out is base else merge(out, overrides)


def device_kind(device) -> str:
    """The kind of ``device`` a preset's ``on_device`` tiers are keyed by: "cuda" for cuda / cuda:N, else "cpu"."""
    return "cuda" if str(device).startswith("cuda") else "cpu"


def with_tiers(base: dict, overrides: dict, device="cpu") -> dict:
    """:func:`with_fold_tiers` of ``base`` after its ``on_device`` tier of ``device``'s kind: a user's override wins
    over both tiers, a fold tier over the device tier (its keys are the snake's, the device's are the run's size).
    The ``on_device`` read is the overridden one (``--set on_device.cuda.num_envs=...`` changes the tier, ``--set
    on_device=null`` drops it: the run then trains as on a CPU)."""
    tiers = merge(base, overrides).get(ON_DEVICE)
    if tiers:
        if not isinstance(tiers, dict):
            raise ConfigError(f"preset.{ON_DEVICE}: got {tiers!r}, allowed: a dict of {TIER_HINTS[ON_DEVICE]}, "
                              "or null")
        merged = {}  # device kind -> the preset with its tier, each checked (also off its device), one applied
        for key, tier in tiers.items():
            if key not in DEVICE_KINDS or not isinstance(tier, dict) or ON_DEVICE in tier:
                raise ConfigError(f"preset.{ON_DEVICE}: got {key!r}: {tier!r}, allowed: a device kind of "
                                  f"{list(DEVICE_KINDS)} mapped to a dict of preset keys (no {ON_DEVICE} inside)")
            where = f"preset.{ON_DEVICE}.{key}"
            merged[key] = merge(base, tier, where)
            try:  # named as the tier's, not as the key it would set
                check_counts(merged[key])
            except ConfigError as e:
                raise ConfigError(str(e).replace("preset.", f"{where}.", 1)) from None
        base = merged.get(device_kind(device), base)
    return with_fold_tiers(base, overrides)


#: Upper bounds of the preset's counts: what a real run could want (a typo such as 1e9 fails at once).
MAX_WORLDS = 1 << 20  # worlds per process (an H100 runs ~65k; beyond a million is a typo) [-]
MAX_STACK_FOLDS = MAX_FOLDS  # folds of the stack layer 1 may validate on (stack_validation): any snake's [-]
#: Activations rsl-rl 5.5.1's MLPModel resolves (rsl_rl.utils.resolve_nn_activation).
ACTIVATIONS = ("elu", "selu", "relu", "crelu", "lrelu", "tanh", "sigmoid", "softplus", "gelu", "swish", "mish",
               "identity")


def check_counts(preset: dict) -> None:
    """The counts a run needs must be positive and below the bounds a real run could want."""
    int_in_range("preset.num_envs", preset["num_envs"], 1, MAX_WORLDS)
    if preset["processes"] != "auto":  # "auto" is resolved when a run starts (resolve_processes)
        value = preset["processes"]
        if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= 64:
            raise ConfigError(f"preset.processes: got {value!r}, allowed: an integer in [1, 64] or 'auto'")
        if value > preset["num_envs"]:
            raise ConfigError(f"preset.processes: got {value}, allowed: 1..{preset['num_envs']} "
                              "(preset.num_envs) or 'auto'")
    int_in_range("preset.iterations", preset["iterations"], 1, 10_000_000)
    int_in_range("preset.eval_episodes", preset["eval_episodes"], 1, MAX_WORLDS)
    int_in_range("preset.eval_every", preset["eval_every"], 0, 10_000_000)
    boolean("preset.keep_best", preset["keep_best"])
    if "eval_start" in preset:
        boolean("preset.eval_start", preset["eval_start"])
    if "keep_validated" in preset:
        boolean("preset.keep_validated", preset["keep_validated"])
    if "stack_validation" in preset:
        int_in_range("preset.stack_validation", preset["stack_validation"], 0, MAX_STACK_FOLDS)
    if "stack_validation_from" in preset:
        int_in_range("preset.stack_validation_from", preset["stack_validation_from"], 0, 10_000_000)
    or_null("preset.stack_validation_episodes", preset.get("stack_validation_episodes"), int_in_range, 1, MAX_WORLDS,
            allowed=f"an integer in [1, {MAX_WORLDS}]", null="every validation goal")
    or_null("preset.stack_validation_alone_within", preset.get("stack_validation_alone_within"), in_range, 0.0, 1.0,
            allowed="a number in [0, 1] (a fraction of the validation goals)", null="no gate")
    if "update_threads" in preset and preset["update_threads"] != "auto":
        int_in_range("preset.update_threads", preset["update_threads"], 1, 256)
    if "seed" in preset:
        int_in_range("preset.seed", preset["seed"], 0, MAX_SEED)
    if "runner" in preset:
        check_runner(preset["runner"], preset["num_envs"])


def update_threads(preset: dict, device: str) -> int:
    """Torch threads of the PPO update: the preset's number, or for "auto" the cores this process may use (at most
    4; 1 off the CPU, where the update runs on the GPU). Measured on 2 idle cores (docs/physics.md, the learner):
    2 threads make the fold preset's update 1.8x faster; collection keeps one (Warp's CPU kernels are single
    threaded); with OMP_WAIT_POLICY=PASSIVE (set by `import modsnake_warp`) two such trainings at once run as fast
    as with one thread each."""
    value = preset.get("update_threads", 1)
    if value != "auto":
        return int(value)
    if str(device).startswith("cuda"):
        return 1
    return max(1, min(4, usable_cores()))


def usable_cores() -> int:
    """The CPU cores this process may run on (its affinity on Linux, the machine's elsewhere)."""
    import os

    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


#: The most worker processes "auto" takes: measured on 2 cores only, and a run's goal streams depend on the count
#: (each worker draws its own), so a larger machine does not change them.
AUTO_PROCESSES = 2


def resolve_processes(preset: dict, device: str, saved=None) -> None:
    """A preset with processes "auto" made an int in place (before a run records it): ``saved`` (the value a resumed
    run trained with) when given; else 1 off the CPU (one process drives a GPU) and under torchrun (a rank is a
    process already); else the usable cores, at most :data:`AUTO_PROCESSES` and the worlds."""
    if preset.get("processes") != "auto":
        return
    if saved is not None:
        preset["processes"] = int(saved)
    elif _one_process_per_rank(device):
        preset["processes"] = 1
    else:
        preset["processes"] = max(1, min(AUTO_PROCESSES, usable_cores(), preset["num_envs"]))


def _one_process_per_rank(device: str) -> bool:
    """Whether a run's envs stay in its own process: off the CPU (one process drives a GPU) and under torchrun (a
    rank is a process already)."""
    import os

    return not str(device).startswith("cpu") or int(os.getenv("WORLD_SIZE", "1")) > 1


#: Goals from which a run's validation, test and stack-probe envs are split over worker processes: a worker's start
#: (~6 s on a 2-core CPU: docs/pipeline/eval_processes_2026-12-23.json) pays back on large evaluations only.
SPLIT_EVAL_MIN_EPISODES = 256


def eval_processes(preset: dict, device: str) -> int:
    """Worker processes of a run's evaluation envs (validation, held-out test, layer 1's stack probe), which judge
    the goals one process would (each worker its slice of the stream): on a CPU, not under torchrun, for at least
    :data:`SPLIT_EVAL_MIN_EPISODES` goals, the training env's processes or the usable cores up to
    :data:`AUTO_PROCESSES`, whichever is more; else 1. Layer 1 trains in one process (its update takes the
    cores) but validates in two: its evaluations leave a core idle otherwise."""
    episodes = preset["eval_episodes"]
    if _one_process_per_rank(device) or episodes < SPLIT_EVAL_MIN_EPISODES:
        return 1
    return max(1, min(episodes, max(int(preset["processes"]), min(AUTO_PROCESSES, usable_cores()))))


def native_bfloat16(device: str) -> bool:
    """Whether "auto" mixed precision takes bfloat16 on ``device``: a CPU that computes it natively (AVX512-BF16 or
    AMX in Linux's /proc/cpuinfo flags; elsewhere autocast emulates it and is slower). A GPU: False, float32, until
    bfloat16 is measured against it there (docs/lab/main_job.md measured it on this project's CPU only)."""
    if not str(device).startswith("cpu"):
        return False
    return bool({"avx512_bf16", "amx_bf16"} & _cpu_flags())


def _cpu_flags() -> set:
    """The CPU's feature flags from /proc/cpuinfo (empty where there is none)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    return set(line.partition(":")[2].split())
    except OSError:
        pass
    return set()


def resolve_mixed_precision(algorithm: dict, device: str, saved=None) -> None:
    """A runner's ``algorithm`` dict with use_mixed_precision "auto" made a bool in place (before a run records it):
    ``saved`` (the value a resumed run trained with) when given, else :func:`native_bfloat16` of ``device``."""
    if algorithm.get("use_mixed_precision") == "auto":
        algorithm["use_mixed_precision"] = bool(saved) if saved is not None else native_bfloat16(device)


def _check_model(where: str, model: dict, actor: bool) -> None:
    one_of(f"{where}.class_name", model["class_name"], ("MLPModel", "FoldSharedMLPModel"))
    dims = model["hidden_dims"]
    if not isinstance(dims, list) or not dims or any(isinstance(h, bool) or not isinstance(h, int)
                                                     or not 1 <= h <= 8192 for h in dims):
        raise ConfigError(f"{where}.hidden_dims: got {dims!r}, allowed: a non-empty list of integers in [1, 8192]")
    one_of(f"{where}.activation", model["activation"], ACTIVATIONS)
    boolean(f"{where}.obs_normalization", model["obs_normalization"])
    if actor:
        dist = model["distribution_cfg"]
        one_of(f"{where}.distribution_cfg.class_name", dist["class_name"], ("GaussianDistribution",))
        positive(f"{where}.distribution_cfg.init_std", dist["init_std"])
        at_most(f"{where}.distribution_cfg.init_std", dist["init_std"], 10.0)
        one_of(f"{where}.distribution_cfg.std_type", dist["std_type"], ("scalar", "log"))


def check_runner(runner: dict, num_envs: int, where: str = "preset.runner") -> None:
    """Every number of an OnPolicyRunner dict finite and in the range a run can use, checked before anything is
    built (rsl-rl itself fails minutes later, deep inside torch, on a NaN learning rate or a negative entropy)."""
    int_in_range(f"{where}.num_steps_per_env", runner["num_steps_per_env"], 1, 10_000)
    int_at_least(f"{where}.save_interval", runner["save_interval"], 1)
    if "zero_init_actor_output" in runner:
        boolean(f"{where}.zero_init_actor_output", runner["zero_init_actor_output"])
    if "actor_lr_scale" in runner:
        positive(f"{where}.actor_lr_scale", runner["actor_lr_scale"])
        at_most(f"{where}.actor_lr_scale", runner["actor_lr_scale"], 1.0)
    if "critic_warmup" in runner:
        int_in_range(f"{where}.critic_warmup", runner["critic_warmup"], 0, 100_000)
    groups = runner["obs_groups"]
    if groups != {"actor": ["policy"], "critic": ["policy"]}:
        raise ConfigError(f"{where}.obs_groups: got {groups!r}, allowed: {{'actor': ['policy'], 'critic': "
                          "['policy']}} (the envs have one observation group)")
    _check_model(f"{where}.actor", runner["actor"], actor=True)
    _check_model(f"{where}.critic", runner["critic"], actor=False)
    a, at = runner["algorithm"], f"{where}.algorithm"
    one_of(f"{at}.class_name", a["class_name"], ("PPO",))
    one_of(f"{at}.schedule", a["schedule"], ("fixed", "adaptive"))
    for key, high in (("learning_rate", 1.0), ("desired_kl", 10.0), ("clip_param", 10.0), ("max_grad_norm", 1.0e6)):
        positive(f"{at}.{key}", a[key])
        at_most(f"{at}.{key}", a[key], high)
    for key, high in (("entropy_coef", 1.0), ("value_loss_coef", 1.0e3)):
        non_negative(f"{at}.{key}", a[key])
        at_most(f"{at}.{key}", a[key], high)
    for key in ("gamma", "lam"):
        in_range(f"{at}.{key}", a[key], 0.0, 1.0)
    if a["schedule"] == "adaptive":  # its learning-rate steps overwrite every parameter group's rate
        for key, off in (("actor_lr_scale", 1.0), ("critic_warmup", 0)):
            if runner.get(key, off) != off:
                raise ConfigError(f"{where}.{key}: got {runner[key]!r} with {at}.schedule 'adaptive', allowed: "
                                  f"{off} (or schedule 'fixed')")
    mixed = a.get("use_mixed_precision", False)  # absent in runs saved before it
    if mixed != "auto" and not isinstance(mixed, bool):
        raise ConfigError(f"{at}.use_mixed_precision: got {mixed!r}, allowed: True, False or 'auto' (bfloat16 where "
                          "the device computes it natively)")
    int_in_range(f"{at}.num_learning_epochs", a["num_learning_epochs"], 1, 1000)
    int_in_range(f"{at}.num_mini_batches", a["num_mini_batches"], 1, num_envs * runner["num_steps_per_env"])
