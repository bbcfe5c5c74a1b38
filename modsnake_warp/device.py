"""Device names: validate ``cpu`` / ``cuda[:N]`` once, with a clear error instead of a deep Warp one."""

from __future__ import annotations

import warp as wp

from .validate import ConfigError


def resolve_device(device: str | None = "cpu") -> str:
    """Return a canonical Warp device string for ``device`` or raise ConfigError (a ValueError) naming the allowed ones."""
    name = "cpu" if device is None else str(device)
    if name == "cuda":
        name = "cuda:0"
    cuda = [d.alias for d in wp.get_cuda_devices()] if wp.is_cuda_available() else []
    allowed = ["cpu", *cuda]
    if name not in allowed:
        hint = "" if cuda else " (no CUDA device found on this machine)"
        raise ConfigError(f"device: got {device!r}, allowed: {allowed}{hint}")
    return name
