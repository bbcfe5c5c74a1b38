"""One-line configuration errors that name the field and its allowed range."""

from __future__ import annotations

import math
import os

#: Largest seed (training, goal streams): Warp's per-world streams take a 32-bit int, and the seeds of ranks and
#: worker processes are a run's seed plus strides (train.driver.RANK_SEED_STRIDE, envs.multiproc.SEED_STRIDE)
#: that must fit too.
MAX_SEED = 2_000_000_000


class ConfigError(ValueError):
    """A configuration value (spec, env config, preset, CLI flag, file) is out of range; the message says
    which field and what is allowed, on one line."""


def int_at_least(where: str, value, low: int) -> None:
    """``value`` must be an int (not bool) >= ``low``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ConfigError(f"{where}: got {value!r}, allowed: an integer >= {low}")


def int_in_range(where: str, value, low: int, high: int) -> None:
    """``value`` must be an int (not bool) in [low, high]."""
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ConfigError(f"{where}: got {value!r}, allowed: an integer in [{low}, {high}]")


def at_most(where: str, value, high: float) -> None:
    """``value`` (already checked to be a finite number) must be <= ``high``: the upper bound a real run could
    want, so a typo such as 1e9 fails here instead of hanging or exhausting memory later."""
    if value > high:
        raise ConfigError(f"{where}: got {value!r}, allowed: <= {high:g}")


def finite(where: str, value) -> None:
    """``value`` must be a finite real number."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{where}: got {value!r}, allowed: a finite number")


def positive(where: str, value) -> None:
    """``value`` must be a finite number > 0."""
    finite(where, value)
    if value <= 0:
        raise ConfigError(f"{where}: got {value!r}, allowed: > 0")


def non_negative(where: str, value) -> None:
    """``value`` must be a finite number >= 0."""
    finite(where, value)
    if value < 0:
        raise ConfigError(f"{where}: got {value!r}, allowed: >= 0")


def in_range(where: str, value, low: float, high: float) -> None:
    """``value`` must be a finite number in the closed interval [low, high]."""
    finite(where, value)
    if not low <= value <= high:
        raise ConfigError(f"{where}: got {value!r}, allowed: [{low:g}, {high:g}]")


def or_null(where: str, value, check, *bounds, allowed: str, null: str) -> None:
    """``value`` may be None (which means ``null``), else ``check(where, value, *bounds)`` must accept it; the error
    names both: ``allowed`` (what ``check`` takes, in words) and null."""
    if value is None:
        return
    try:
        check(where, value, *bounds)
    except ConfigError:
        raise ConfigError(f"{where}: got {value!r}, allowed: {allowed} or null ({null})") from None


def one_of(where: str, value, allowed) -> None:
    """``value`` must be one of ``allowed``."""
    if value not in allowed:
        raise ConfigError(f"{where}: got {value!r}, allowed: {tuple(allowed)}")


def boolean(where: str, value) -> None:
    """``value`` must be True or False."""
    if not isinstance(value, bool):
        raise ConfigError(f"{where}: got {value!r}, allowed: True or False")


def from_dict(cls, d: dict, where: str):
    """Build dataclass ``cls`` from ``d``, refusing unknown keys with the list of known ones."""
    import dataclasses

    if not isinstance(d, dict):
        raise ConfigError(f"{where}: got {type(d).__name__}, allowed: a mapping of field names to values")
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - known)
    if unknown:
        raise ConfigError(f"{where}: unknown field(s) {unknown}, allowed: {sorted(known)}")
    return cls(**d)


def saved_fields(cls, d, where: str, legacy: dict | None = None):
    """A saved config (a run's spec.json or config.json section) for dataclass ``cls``: it must hold every field
    except those in ``legacy`` (fields added after such files were first written), which are filled with the value
    that reproduces the old behaviour; a field left to today's default would judge a policy on a task it was not
    trained on. Returns the dict to build ``cls`` from (a non-dict as it is: from_dict's error names it)."""
    import dataclasses

    legacy = legacy or {}
    if not isinstance(d, dict):
        return d
    missing = sorted({f.name for f in dataclasses.fields(cls)} - set(d) - set(legacy))
    if missing:
        raise ConfigError(f"{where}: missing field(s) {missing}, allowed: every field the run was trained with "
                          "(the files 'modsnake train' writes)")
    return {**legacy, **d}


def out_file(flag: str, out, extensions) -> str:
    """Refuse an output path that has none of ``extensions`` or whose folder is missing or unwritable, or that is
    a directory. Returns the absolute path. Raises :class:`ConfigError` naming ``flag``."""
    ends = " / ".join(extensions)
    if not isinstance(out, str) or not out:
        raise ConfigError(f"{flag}: got {out!r}, allowed: a file path ending in {ends}")
    ext = os.path.splitext(out)[1].lower()
    if ext not in extensions:
        raise ConfigError(f"{flag}: extension {ext or '(none)'!r} of {out}, allowed: {ends}")
    path = os.path.abspath(out)
    folder = os.path.dirname(path)
    if not os.path.isdir(folder):
        raise ConfigError(f"{flag}: folder {folder} does not exist, allowed: a path in an existing, writable folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ConfigError(f"{flag}: folder {folder} is not writable, allowed: a path in an existing, writable folder")
    if os.path.isdir(path):
        raise ConfigError(f"{flag}: {out} is a directory, allowed: a file path ending in {ends}")
    return path
