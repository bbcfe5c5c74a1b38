"""Fold-relative base transforms: where each fold's base and tip are, and points seen from a fold's base.

Conventions: a world holds one snake of ``n * k`` links, link ``j`` of the world is body ``world * n * k + j``
and joint ``world * n * k + j``. A link's body frame sits on its joint and the link extends ``link_length``
along its +x. The base of fold 0 is the grounded mount (the root joint's parent transform, ``joint_X_p``);
the base of fold ``i > 0`` is the tip frame of fold ``i - 1``: its last link's frame moved ``link_length``
along that link's +x.
"""

from __future__ import annotations

import warp as wp

# Nothing differentiates through these kernels: skip generating their adjoints (faster compiles).
wp.set_module_options({"enable_backward": False})


@wp.kernel
def eval_fold_frames(
    body_q: wp.array[wp.transform],
    joint_X_p: wp.array[wp.transform],
    k: int,
    links_per_world: int,
    link_length: float,
    fold_base: wp.array2d[wp.transform],
    fold_tip: wp.array2d[wp.transform],
):
    """body_q [W*n*k] world link frames, joint_X_p [W*n*k] -> fold_base, fold_tip [W, n] world frames."""
    env, fold = wp.tid()
    first = env * links_per_world + fold * k
    to_tip = wp.transform(wp.vec3(link_length, 0.0, 0.0), wp.quat_identity())
    fold_tip[env, fold] = body_q[first + k - 1] * to_tip
    if fold == 0:
        fold_base[env, fold] = joint_X_p[first]
    else:
        fold_base[env, fold] = body_q[first - 1] * to_tip


@wp.kernel
def express_points_in_folds(
    fold_base: wp.array2d[wp.transform],
    points: wp.array[wp.vec3],
    points_in_fold: wp.array2d[wp.vec3],
):
    """fold_base [W, n] world, points [W] world -> points_in_fold [W, n]: world w's point in fold i's base frame."""
    env, fold = wp.tid()
    points_in_fold[env, fold] = wp.transform_point(wp.transform_inverse(fold_base[env, fold]), points[env])


@wp.kernel
def express_tips_in_bases(
    fold_base: wp.array2d[wp.transform],
    fold_tip: wp.array2d[wp.transform],
    tip_in_base: wp.array2d[wp.transform],
):
    """fold_base, fold_tip [W, n] world -> tip_in_base [W, n]: fold i's tip frame in fold i's own base frame."""
    env, fold = wp.tid()
    tip_in_base[env, fold] = wp.transform_inverse(fold_base[env, fold]) * fold_tip[env, fold]


@wp.kernel
def fold_points_to_world(
    fold_base: wp.array2d[wp.transform],
    points_in_fold: wp.array2d[wp.vec3],
    points_world: wp.array2d[wp.vec3],
):
    """fold_base [W, n] world, points_in_fold [W, n] base frames -> points_world [W, n] world frame."""
    env, fold = wp.tid()
    points_world[env, fold] = wp.transform_point(fold_base[env, fold], points_in_fold[env, fold])


def launch_eval_fold_frames(
    *,
    body_q: wp.array,
    joint_X_p: wp.array,
    k: int,
    link_length: float,
    fold_base: wp.array2d,
    fold_tip: wp.array2d,
    device=None,
) -> None:
    """Fill ``fold_base`` and ``fold_tip`` ([W, n] world transforms) from the link frames ``body_q``."""
    worlds, n = fold_base.shape
    wp.launch(
        eval_fold_frames,
        dim=(worlds, n),
        inputs=[body_q, joint_X_p, k, n * k, link_length],
        outputs=[fold_base, fold_tip],
        device=device or fold_base.device,
    )


def launch_express_points_in_folds(
    *, fold_base: wp.array2d, points: wp.array, points_in_fold: wp.array2d, device=None
) -> None:
    """Fill ``points_in_fold`` [W, n] with each world's point ``points`` [W] seen from every fold's base."""
    wp.launch(
        express_points_in_folds,
        dim=fold_base.shape,
        inputs=[fold_base, points],
        outputs=[points_in_fold],
        device=device or fold_base.device,
    )


def launch_express_tips_in_bases(
    *, fold_base: wp.array2d, fold_tip: wp.array2d, tip_in_base: wp.array2d, device=None
) -> None:
    """Fill ``tip_in_base`` [W, n] with every fold's tip frame in its own base frame."""
    wp.launch(
        express_tips_in_bases,
        dim=fold_base.shape,
        inputs=[fold_base, fold_tip],
        outputs=[tip_in_base],
        device=device or fold_base.device,
    )


def launch_fold_points_to_world(
    *, fold_base: wp.array2d, points_in_fold: wp.array2d, points_world: wp.array2d, device=None
) -> None:
    """Fill ``points_world`` [W, n] with per-fold points given in their fold's base frame (e.g. sub-goals)."""
    wp.launch(
        fold_points_to_world,
        dim=fold_base.shape,
        inputs=[fold_base, points_in_fold],
        outputs=[points_world],
        device=device or fold_base.device,
    )
