"""rsl-rl vectorized environments over the simulated snake."""

from .config import ReachConfig
from .local_reach import LocalReachEnv

__all__ = ["LocalReachEnv", "ReachConfig"]
