"""Timing helpers shared by the benchmarks: adaptive rates and a description of the machine."""

from __future__ import annotations

import datetime
import os
import platform
import shlex
import sys
import time

WARMUP = 3  # untimed units before every measurement
PROBE = 3  # units timed to choose the measured count


def rate(run, seconds: float, sync=lambda: None) -> float:
    """Units per second of ``run(count)`` (runs ``count`` units, then ``sync()``): probe, then time ~``seconds``."""
    run(WARMUP)
    sync()
    t0 = time.perf_counter()
    run(PROBE)
    sync()
    per_unit = (time.perf_counter() - t0) / PROBE
    count = max(PROBE, int(seconds / max(per_unit, 1e-9)))
    t0 = time.perf_counter()
    run(count)
    sync()
    return count / (time.perf_counter() - t0)


def device_sync(device: str):
    """A function that waits for ``device``'s queued Warp and torch work."""
    import torch
    import warp as wp

    def sync():
        wp.synchronize_device(device)
        if str(device).startswith("cuda"):
            torch.cuda.synchronize(device)

    return sync


def cpu_name() -> str:
    """The CPU's model name (from /proc/cpuinfo where there is one)."""
    cpu = platform.processor()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), cpu)
    except OSError:
        pass
    return cpu


def metadata(device: str) -> dict:
    """Date, command, CPU/GPU, core count and package versions of this run."""
    import newton
    import torch
    import warp as wp

    cpu = cpu_name()
    meta = {
        "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "command": shlex.join(["modsnake", *sys.argv[1:]]),
        "device": device,
        "cpu": cpu,
        "cpu_cores": os.cpu_count(),
        "python": platform.python_version(),
        "versions": {"warp": wp.__version__, "newton": newton.__version__, "torch": torch.__version__},
    }
    if str(device).startswith("cuda"):
        meta["gpu"] = torch.cuda.get_device_name(device)
    try:
        import mujoco

        meta["versions"]["mujoco"] = mujoco.__version__
    except ImportError:
        pass
    return meta
