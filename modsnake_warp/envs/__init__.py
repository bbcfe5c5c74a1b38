"""rsl-rl vectorized environments over the simulated snake, and the table of training stages."""

from .base import SnakeReachBase
from .config import ReachConfig, ReuseConfig
from .flat import FlatEnv
from .local_policy import LocalPolicy, RandomLocal
from .local_reach import LocalReachEnv
from .reuse import ReuseEnv
from .stages import STAGES, Stage, build_env, get_stage

__all__ = ["STAGES", "FlatEnv", "LocalPolicy", "LocalReachEnv", "RandomLocal", "ReachConfig", "ReuseConfig",
           "ReuseEnv", "SnakeReachBase", "Stage", "build_env", "get_stage"]
