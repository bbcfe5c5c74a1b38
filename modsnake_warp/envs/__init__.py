"""rsl-rl vectorized environments over the simulated snake, and the table of training stages.

Names are imported on first use (PEP 562): ``modsnake_warp.envs.stages`` and the configs stay light, the envs
bring Newton and rsl-rl with them.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

_WHERE = {
    "SnakeReachBase": "base", "ReachConfig": "config", "ReuseConfig": "config", "FlatEnv": "flat",
    "LocalPolicy": "local_policy", "RandomLocal": "local_policy", "LocalReachEnv": "local_reach",
    "ReuseEnv": "reuse", "STAGES": "stages", "Stage": "stages", "build_env": "stages", "get_stage": "stages",
}

__all__ = ["STAGES", "FlatEnv", "LocalPolicy", "LocalReachEnv", "RandomLocal", "ReachConfig", "ReuseConfig",
           "ReuseEnv", "SnakeReachBase", "Stage", "build_env", "get_stage"]

if TYPE_CHECKING:
    from .base import SnakeReachBase
    from .config import ReachConfig, ReuseConfig
    from .flat import FlatEnv
    from .local_policy import LocalPolicy, RandomLocal
    from .local_reach import LocalReachEnv
    from .reuse import ReuseEnv
    from .stages import STAGES, Stage, build_env, get_stage


def __getattr__(name: str):
    if name in _WHERE:
        return getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
