"""Fold-frame observations of the local reach policy, one row per (world, fold).

Row layout (``obs_dim = 3 k + 12``), everything in the fold's own base frame:
``[q (k), qd * qd_scale (k), tip (3), goal (3), goal - tip (3), tanh((goal - tip) / err_scale) (3), action (k)]``.
The same kernel feeds the standalone fold (n = 1) and every fold of the reused snake (rows ``world * n + fold``),
which is what lets one frozen policy run on all folds in one batch.
"""

from __future__ import annotations

import warp as wp


def fold_obs_dim(k: int) -> int:
    """Length of one observation row for a fold of ``k`` joints."""
    return 3 * k + 12


@wp.kernel
def compute_fold_observations(
    fold_base: wp.array2d[wp.transform],
    fold_tip: wp.array2d[wp.transform],
    joint_q: wp.array[float],
    joint_qd: wp.array[float],
    goal_in_base: wp.array2d[wp.vec3],
    action: wp.array[float],
    k: int,
    qd_scale: float,
    err_scale: float,
    obs: wp.array2d[float],
    tip_in_base: wp.array2d[wp.vec3],
    dist: wp.array2d[float],
):
    """fold_base, fold_tip [W, n] world; joint_q/qd, action [W*n*k]; goal_in_base [W, n] base frame ->
    obs [W*n, 3k+12], tip_in_base [W, n] base frame, dist [W, n] m (tip to goal)."""
    env, fold = wp.tid()
    n = fold_base.shape[1]
    row = env * n + fold
    j0 = row * k
    tip = wp.transform_point(wp.transform_inverse(fold_base[env, fold]), wp.transform_get_translation(fold_tip[env, fold]))
    goal = goal_in_base[env, fold]
    err = goal - tip
    for j in range(k):
        obs[row, j] = joint_q[j0 + j]
        obs[row, k + j] = joint_qd[j0 + j] * qd_scale
        obs[row, 2 * k + 12 + j] = action[j0 + j]
    c = 2 * k
    for i in range(3):
        obs[row, c + i] = tip[i]
        obs[row, c + 3 + i] = goal[i]
        obs[row, c + 6 + i] = err[i]
        obs[row, c + 9 + i] = wp.tanh(err[i] / err_scale)
    tip_in_base[env, fold] = tip
    dist[env, fold] = wp.length(err)


def launch_compute_fold_observations(
    *,
    fold_base: wp.array2d,
    fold_tip: wp.array2d,
    joint_q: wp.array,
    joint_qd: wp.array,
    goal_in_base: wp.array2d,
    action: wp.array,
    k: int,
    qd_scale: float,
    err_scale: float,
    obs: wp.array2d,
    tip_in_base: wp.array2d,
    dist: wp.array2d,
    device=None,
) -> None:
    """Fill ``obs`` [W*n, 3k+12], ``tip_in_base`` and ``dist`` [W, n] for every fold of every world."""
    wp.launch(
        compute_fold_observations,
        dim=fold_base.shape,
        inputs=[fold_base, fold_tip, joint_q, joint_qd, goal_in_base, action, k, qd_scale, err_scale],
        outputs=[obs, tip_in_base, dist],
        device=device or obs.device,
    )
