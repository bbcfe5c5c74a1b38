"""rsl-rl vectorized environments over the simulated snake."""

from .config import ReachConfig, ReuseConfig
from .flat import FlatEnv
from .local_reach import LocalReachEnv
from .reuse import ReuseEnv, SnakeReachBase

__all__ = ["FlatEnv", "LocalReachEnv", "ReachConfig", "ReuseConfig", "ReuseEnv", "SnakeReachBase"]
