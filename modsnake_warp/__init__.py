"""modsnake_warp: modular policy reuse for a serpentine arm on NVIDIA Warp and Newton."""

from .spec import SnakeSpec, SpecError

__all__ = ["SnakeSpec", "SpecError", "Sim"]  # pyright: ignore[reportUnsupportedDunderAll]  (Sim: lazy, below)
__version__ = "0.1.0"


def __getattr__(name):
    # Sim pulls in Newton and Warp (seconds); keep `import modsnake_warp` and the CLI's --help fast.
    if name == "Sim":
        from .sim import Sim

        return Sim
    raise AttributeError(name)
