"""The one table of training stages: name -> env class, preset, the snake it runs on, the policy it needs.

Everything that dispatches on a stage name reads :data:`STAGES` (presets, ``train``, ``eval``, ``export-usd``,
``bench``, ``compare``): adding a stage is one :class:`Stage` entry here plus its preset file under ``train/``.
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Callable
from dataclasses import dataclass

from ..spec import SnakeSpec
from ..train.a3c import PRESET as A3C_PRESET
from ..train.flat import PRESET as FLAT_PRESET
from ..train.global_reuse import PRESET as GLOBAL_PRESET
from ..train.local import PRESET as LOCAL_PRESET
from ..validate import ConfigError
from .config import ReachConfig, ReuseConfig
from .local_policy import LocalPolicy, RandomLocal


@dataclass(frozen=True, kw_only=True)
class Stage:
    """One training stage."""

    name: str  # what `modsnake train NAME` and a policy directory's config.json call it
    help: str  # one line for the CLI
    # The rsl-rl VecEnv it trains and is evaluated in, as "module:Class" (imported when used, as gym.register's
    # entry points are: the table itself stays light, so `modsnake --help` does not load Newton).
    entry_point: str
    preset: dict  # its preset (data, train/<file>.py); read through train.presets.load_preset (a deep copy)
    trainer: str  # "ppo" (rsl-rl OnPolicyRunner, train.ppo) or "a3c" (train.a3c)
    fold_only: bool  # True: runs on one grounded fold (spec.fold()); False: on the whole n-fold snake
    local_policy: type | None = None  # the interface of the frozen local policy its env drives (None: none)
    random_rollout: bool = False  # `export-usd --random` may roll this stage's env out without a policy
    rollout: bool = True  # `export-usd --policy DIR` supports this stage's policies
    bench_kind: str | None = None  # its name in `modsnake bench --envs` (None: not benchmarked as an env)
    compare_method: str | None = None  # the `modsnake compare` method it is the last stage of (None: none)
    build: Callable  # (env class, spec, reach, config, num_envs, device, seed, local) -> env

    @property
    def env(self) -> type:
        """The env class of :attr:`entry_point`."""
        module, _, name = self.entry_point.partition(":")
        return getattr(importlib.import_module(module), name)

    @property
    def needs_local(self) -> bool:
        """Its env reuses a frozen local policy (layer 2)."""
        return self.local_policy is not None

    def spec_of(self, spec: SnakeSpec) -> SnakeSpec:
        """The snake this stage simulates for the n-fold ``spec``."""
        return spec.fold() if self.fold_only else spec

    def describe(self, spec: SnakeSpec) -> str:
        """What it trains, for the first progress line."""
        if self.fold_only:
            return f"k={spec.k} fold"
        if self.needs_local:
            return f"{spec.n}x{spec.k} snake over the frozen local policy"
        return f"{spec.n}x{spec.k} snake, one flat policy on all {spec.dof} joints"


def _local_env(env, spec, reach, config, num_envs, device, seed, local):
    if reach.base_motion > 0:  # training on a moving base; held-out evaluation is grounded (held_out() clears it)
        from .carried_reach import CarriedReachEnv

        env = CarriedReachEnv
    return env(spec, reach, num_envs, device, seed=seed)


def _reuse_env(env, spec, reach, config, num_envs, device, seed, local):
    return env(spec, local, reach, ReuseConfig.from_saved(config["reuse"]), num_envs, device, seed=seed)


def _flat_env(env, spec, reach, config, num_envs, device, seed, local):
    return env(spec, reach, num_envs, device, seed=seed)


#: Every stage, in the order the CLI lists them.
STAGES: dict[str, Stage] = {s.name: s for s in (
    Stage(name="local", help="one grounded fold (layer 1)", entry_point="modsnake_warp.envs.local_reach:LocalReachEnv",
          preset=LOCAL_PRESET, trainer="ppo",
          fold_only=True, random_rollout=True, bench_kind="local", build=_local_env),
    Stage(name="global", help="theta policy over a frozen local one (layer 2)", entry_point="modsnake_warp.envs.reuse:ReuseEnv",
          preset=GLOBAL_PRESET,
          trainer="ppo", fold_only=False, local_policy=LocalPolicy, bench_kind="reuse", compare_method="reuse",
          build=_reuse_env),
    Stage(name="flat", help="one policy on all joints (PPO baseline)", entry_point="modsnake_warp.envs.flat:FlatEnv",
          preset=FLAT_PRESET,
          trainer="ppo", fold_only=False, random_rollout=True, bench_kind="flat", compare_method="flat", build=_flat_env),
    # Both baselines act on all joints of the same task: A3C trains in the flat env.
    Stage(name="a3c", help="the A3C baseline", entry_point="modsnake_warp.envs.flat:FlatEnv",
          preset=A3C_PRESET, trainer="a3c", fold_only=False,
          rollout=False, compare_method="a3c", build=_flat_env),
)}


def get_stage(name: str, where: str = "stage") -> Stage:
    """The entry of ``name``; ConfigError naming ``where`` and the allowed names otherwise."""
    if name not in STAGES:
        raise ConfigError(f"{where}: got {name!r}, allowed: {tuple(STAGES)}")
    return STAGES[name]


def build_env(stage: str, spec: SnakeSpec, config: dict, num_envs: int, device: str, seed: int,
              local: LocalPolicy | None = None, held_out: bool = False):
    """The env of ``stage`` in this process from its resolved ``config`` (sections "reach", and "reuse" for
    layer 2) on the stage's snake ``spec``; with ``held_out`` the task without training curricula."""
    entry = get_stage(stage)
    reach = ReachConfig.from_dict(config["reach"])
    if reach.base_motion > 0 and not entry.fold_only:
        raise ConfigError(f"ReachConfig.base_motion: got {reach.base_motion} for stage {stage!r}, allowed: 0 (a moving "
                          "base trains the local fold; the n-fold stages have their folds under each other already)")
    if reach.replay_missed > 0 and entry.fold_only:
        raise ConfigError(f"ReachConfig.replay_missed: got {reach.replay_missed} for stage {stage!r}, allowed: 0 (it "
                          "replays the n-fold envs' missed goals; the one-fold stage has near_goal_fraction)")
    if reach.observe_phase and entry.fold_only:
        raise ConfigError(f"ReachConfig.observe_phase: got True for stage {stage!r}, allowed: False (it extends the "
                          "n-fold envs' global observation; the fold policy's observation is the one layer 2 reuses)")
    if held_out:
        reach = reach.held_out()
    return entry.build(entry.env, spec, reach, config, num_envs, device, seed, local)


def random_local_policy(spec: SnakeSpec, device: str) -> RandomLocal:
    """An untrained local policy of the local preset's size and task (benchmarks: cost, not skill)."""
    preset = STAGES["local"].preset
    return RandomLocal(spec, device, hidden_dims=preset["runner"]["actor"]["hidden_dims"],
                       reach=ReachConfig.from_dict(preset["reach"]))


def _any_n(pol) -> bool:
    """A layer-2 policy whose one network serves every fold (train/fold_shared.py) runs on any n."""
    from ..train.fold_shared import is_fold_shared

    return pol.stage == "global" and is_fold_shared(pol.config)


def policy_env(pol, spec: SnakeSpec, num_envs: int, device: str, seed: int, n_flag: str | None = None):
    """The env a trained policy directory ``pol`` runs in on ``spec``: its stage's task without training
    curricula, after checking that the snake fits the policy (``n_flag`` names the CLI flag that set n, if
    any). A layer-2 directory's frozen local policy is loaded from ``DIR/local``."""
    from ..policy_io import load_policy_dir

    pol.check_fold_matches(spec)
    entry = get_stage(pol.stage)
    if not entry.fold_only and spec.n != pol.spec.n and not _any_n(pol):
        prefix = f"{n_flag}: got {spec.n} -> " if n_flag else ""
        raise ConfigError(f"{prefix}policy {pol.path}: SnakeSpec.n is {spec.n} here but the policy was trained for "
                          f"n={pol.spec.n}; allowed: {pol.spec.n} (train a policy per n, or a layer-2 one with "
                          "runner.actor.class_name=FoldSharedMLPModel, which runs on any n)")
    local = load_policy_dir(os.path.join(pol.path, "local"), device) if entry.needs_local else None
    return build_env(pol.stage, spec, pol.config, num_envs, device, seed, local, held_out=True)
