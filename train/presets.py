"""Look up a preset by stage name and apply overrides, refusing unknown keys with the allowed ones."""

from __future__ import annotations

import copy

from modsnake_warp.envs.stages import get_stage
from modsnake_warp.validate import ConfigError, boolean, int_at_least, int_in_range

FREE = ("spec", "reach", "reuse", "a3c")  # sections validated by their dataclasses, not by the preset's keys


def load_preset(stage: str) -> dict:
    """A deep copy of the preset of ``stage`` (a name in :data:`modsnake_warp.envs.stages.STAGES`)."""
    return copy.deepcopy(get_stage(stage, "preset").preset)


def merge(preset: dict, overrides: dict, where: str = "preset") -> dict:
    """Recursively apply ``overrides`` to ``preset``; a key the preset lacks raises ConfigError (except in the
    free-form sections of FREE, which their dataclasses validate)."""
    out = copy.deepcopy(preset)
    for key, value in overrides.items():
        if key not in out:
            raise ConfigError(f"{where}: unknown key {key!r}, allowed: {sorted(out)}")
        if isinstance(out[key], dict) and isinstance(value, dict) and key not in FREE:
            out[key] = merge(out[key], value, f"{where}.{key}")
        elif key in FREE:
            out[key] = {**out[key], **value}
        else:
            out[key] = value
    return out


#: Upper bounds of the preset's counts: what a real run could want (a typo such as 1e9 fails at once).
MAX_WORLDS = 1 << 20  # worlds per process (an H100 runs ~65k; beyond a million is a typo) [-]


def check_counts(preset: dict) -> None:
    """The counts a run needs must be positive and below the bounds a real run could want."""
    int_in_range("preset.num_envs", preset["num_envs"], 1, MAX_WORLDS)
    int_in_range("preset.processes", preset["processes"], 1, 64)
    if preset["processes"] > preset["num_envs"]:
        raise ConfigError(f"preset.processes: got {preset['processes']}, allowed: 1..{preset['num_envs']} "
                          "(preset.num_envs)")
    int_in_range("preset.iterations", preset["iterations"], 1, 10_000_000)
    int_in_range("preset.eval_episodes", preset["eval_episodes"], 1, MAX_WORLDS)
    int_in_range("preset.eval_every", preset["eval_every"], 0, 10_000_000)
    boolean("preset.keep_best", preset["keep_best"])
    int_in_range("preset.runner.num_steps_per_env", preset["runner"]["num_steps_per_env"], 1, 10_000)
    int_at_least("preset.runner.save_interval", preset["runner"]["save_interval"], 1)
