"""Process setup and command-line value types shared by the `modsnake` CLI, its sub-commands and benchmarks/.

Everything that starts a process (the CLI, a benchmark script, an env or A3C worker) calls :func:`setup_runtime`
or :func:`quiet_runtime` here instead of reaching into the CLI module, so no module imports the CLI.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from collections.abc import Callable, Iterable

from .validate import MAX_SEED, ConfigError

#: Environment variable that turns the libraries' routine console notices back on (``modsnake --verbose`` sets
#: it, so child processes, env workers and A3C workers inherit it).
VERBOSE_ENV = "MODSNAKE_VERBOSE"
#: What Warp's native code prints to stderr on every start of a machine without an NVIDIA driver.
_NO_CUDA_NOTICE = "Could not find or load the NVIDIA CUDA driver"


def verbose() -> bool:
    """True when the user asked for the libraries' notices (``--verbose`` / ``MODSNAKE_VERBOSE=1``)."""
    return os.environ.get(VERBOSE_ENV, "") not in ("", "0")


def set_verbose(on: bool) -> None:
    """Turn the notices on or off for this process and the processes it starts."""
    os.environ[VERBOSE_ENV] = "1" if on else "0"


def init_warp_quietly() -> None:
    """``wp.init()`` without Warp's "Could not find or load the NVIDIA CUDA driver" notice (printed by its C++ code
    on every CPU-only start, so only a file-descriptor redirect catches it); every other line it prints still
    reaches stderr. With :func:`verbose` on, or once Warp is initialised, a plain ``wp.init()``."""
    import warp as wp

    if verbose() or getattr(getattr(wp, "_src", None), "context", None) is None:
        wp.init()
        return
    from warp._src import context

    if context.runtime is not None:
        return
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            wp.init()
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        tmp.seek(0)
        text = tmp.read().decode(errors="replace")
    rest = "".join(line for line in text.splitlines(True) if _NO_CUDA_NOTICE not in line)
    if rest:
        sys.stderr.write(rest)
        sys.stderr.flush()


def quiet_runtime() -> None:
    """Warp quiet and torch on one thread: what every process of ours (CLI, worker, benchmark) runs with."""
    import torch
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING  # Warp 1.19 prints every module load otherwise (it has no config.quiet)
    init_warp_quietly()
    torch.set_num_threads(1)  # measured: 2 threads were 20-50x slower on 2 shared cores


def setup_runtime(device: str) -> str:
    """:func:`quiet_runtime`, then ``device`` checked and resolved ("cpu", "cuda" -> "cuda:0", ...)."""
    from .device import resolve_device

    quiet_runtime()
    return resolve_device(device)


# The argparse ``type`` functions below take the flag for their callers' sake but leave it out of the message:
# argparse already starts it with "argument --flag:".
def _int_type(low: int, high: int | None) -> Callable[[str], int]:
    """An argparse ``type`` for an integer in [``low``, ``high``] (no upper bound for None)."""
    allowed = f"an integer in [{low}, {high}]" if high is not None else f"an integer >= {low}"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"got {text!r}, allowed: {allowed}") from None
        if value < low or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"got {value}, allowed: {allowed}")
        return value

    return parse


def positive_int(flag: str) -> Callable[[str], int]:
    """An argparse ``type`` for an integer >= 1."""
    return _int_type(1, None)


def non_negative_int(flag: str) -> Callable[[str], int]:
    """An argparse ``type`` for an integer >= 0."""
    return _int_type(0, None)


def seed_int(flag: str, high: int = MAX_SEED) -> Callable[[str], int]:
    """An argparse ``type`` for a seed: an integer in [0, ``high``] (what torch and Warp's 32-bit streams take)."""
    return _int_type(0, high)


def step_count(flag: str) -> Callable[[str], int]:
    """An argparse ``type`` for a whole number >= 1 that may be written as a float (``1e7``)."""

    def parse(text: str) -> int:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"got {text!r}, allowed: a whole number >= 1, e.g. 1e7") from None
        if not value.is_integer() or value < 1:
            raise argparse.ArgumentTypeError(f"got {text!r}, allowed: a whole number >= 1, e.g. 1e7")
        return int(value)

    return parse


def parse_sets(items: Iterable[str] | None) -> dict:
    """``["reach.init_q_scale=0.5", ...]`` (``--set`` flags) -> nested dict; values parsed as JSON where they
    parse, kept as strings otherwise."""
    out: dict = {}
    for item in items or []:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"--set: got {item!r}, allowed: KEY=VALUE, e.g. reach.init_q_scale=0.5")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        node = out
        parts = key.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = value
    return out
