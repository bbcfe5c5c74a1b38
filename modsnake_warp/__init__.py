"""modsnake_warp: modular policy reuse for a serpentine arm on NVIDIA Warp and Newton."""

import os

# OpenMP threads that wait for work sleep instead of spinning (read when torch loads its OpenMP runtime, so it
# must be set before `import torch`). Measured on 2 cores (docs/physics.md, the learner): two trainings at
# once, each updating with 2 threads, ran 2.0x slower per update with the default (spinning) policy and as fast
# as with one thread each with PASSIVE; a lone training keeps its 1.8x from the second thread.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from .spec import SnakeSpec, SpecError  # noqa: E402

__all__ = ["SnakeSpec", "SpecError", "Sim"]  # pyright: ignore[reportUnsupportedDunderAll]  (Sim: lazy, below)
__version__ = "0.1.0"


def __getattr__(name):
    # Sim pulls in Newton and Warp (seconds); keep `import modsnake_warp` and the CLI's --help fast.
    if name == "Sim":
        from .sim import Sim

        return Sim
    raise AttributeError(name)
