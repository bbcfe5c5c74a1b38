"""Warp kernels of modsnake_warp, one module per concern. Imported as ``modsnake_warp.kernels``.

Kernels never import torch: they take and fill Warp arrays; the launch wrappers beside them take the device.
"""

from .fold_frames import (
    eval_fold_frames,
    express_points_in_folds,
    express_tips_in_bases,
    fold_points_to_world,
    launch_eval_fold_frames,
    launch_express_points_in_folds,
    launch_express_tips_in_bases,
    launch_fold_points_to_world,
)
from .gravity import compensate_gravity, launch_compensate_gravity
from .targets import clip_joint_targets, launch_clip_joint_targets

__all__ = [
    "clip_joint_targets",
    "compensate_gravity",
    "eval_fold_frames",
    "express_points_in_folds",
    "express_tips_in_bases",
    "fold_points_to_world",
    "launch_clip_joint_targets",
    "launch_compensate_gravity",
    "launch_eval_fold_frames",
    "launch_express_points_in_folds",
    "launch_express_tips_in_bases",
    "launch_fold_points_to_world",
]
