"""rsl-rl vectorized environments over the simulated snake."""

from .config import ReachConfig, ReuseConfig
from .local_reach import LocalReachEnv
from .reuse import ReuseEnv, SnakeReachBase

__all__ = ["LocalReachEnv", "ReachConfig", "ReuseConfig", "ReuseEnv", "SnakeReachBase"]
