"""Fold-frame observations of the local reach policy, one row per (world, fold).

Row layout (``obs_dim = 3 k + 12``), everything in the fold's own base frame:
``[q (k), qd * qd_scale (k), tip (3), goal (3), goal - tip (3), tanh((goal - tip) / err_scale) (3), action (k)]``.
The same kernel feeds the standalone fold (n = 1) and every fold of the reused snake (rows ``world * n + fold``),
which is what lets one frozen policy run on all folds in one batch.
"""

from __future__ import annotations

import warp as wp

# Nothing differentiates through these kernels: skip generating their adjoints (faster compiles).
wp.set_module_options({"enable_backward": False})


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


def global_obs_dim(n: int, k: int, theta_per_fold: int, phase: bool = False) -> int:
    """Length of the global policy's observation row: the kernel's columns, plus one with ``phase``
    (ReachConfig.observe_phase, written by the env after them)."""
    return 12 + 6 * n + 2 * n * k + n * theta_per_fold + int(phase)


@wp.kernel
def compute_global_observations(
    fold_base: wp.array2d[wp.transform],
    fold_tip: wp.array2d[wp.transform],
    joint_q: wp.array[float],
    joint_qd: wp.array[float],
    goal_world: wp.array[wp.vec3],
    theta: wp.array[float],
    qd_scale: float,
    err_scale: float,
    obs: wp.array2d[float],
    dist: wp.array2d[float],
):
    """fold_base, fold_tip [W, n] world; joint_q/qd [W*n*k]; goal_world [W]; theta [W*n*P] -> obs [W, G]:
    [goal, last tip, goal - tip, tanh((goal - tip) / err_scale)] in the mount frame (12), then per fold
    [tip in the mount frame, goal in the fold's base frame] (6n), q (nk), qd * qd_scale (nk), theta (nP);
    dist [W, 1] = last tip to goal [m]."""
    env = wp.tid()
    n = fold_base.shape[1]
    D = joint_q.shape[0] // fold_base.shape[0]
    T = theta.shape[0] // fold_base.shape[0]
    mount_inv = wp.transform_inverse(fold_base[env, 0])
    g = goal_world[env]
    goal = wp.transform_point(mount_inv, g)
    tip = wp.transform_point(mount_inv, wp.transform_get_translation(fold_tip[env, n - 1]))
    err = goal - tip
    for i in range(3):
        obs[env, i] = goal[i]
        obs[env, 3 + i] = tip[i]
        obs[env, 6 + i] = err[i]
        obs[env, 9 + i] = wp.tanh(err[i] / err_scale)
    for f in range(n):
        t = wp.transform_point(mount_inv, wp.transform_get_translation(fold_tip[env, f]))
        gb = wp.transform_point(wp.transform_inverse(fold_base[env, f]), g)
        for i in range(3):
            obs[env, 12 + 6 * f + i] = t[i]
            obs[env, 15 + 6 * f + i] = gb[i]
    c = 12 + 6 * n
    for j in range(D):
        obs[env, c + j] = joint_q[env * D + j]
        obs[env, c + D + j] = joint_qd[env * D + j] * qd_scale
    c = c + 2 * D
    for p in range(T):
        obs[env, c + p] = theta[env * T + p]
    dist[env, 0] = wp.length(err)


def launch_compute_global_observations(
    *,
    fold_base: wp.array2d,
    fold_tip: wp.array2d,
    joint_q: wp.array,
    joint_qd: wp.array,
    goal_world: wp.array,
    theta: wp.array,
    qd_scale: float,
    err_scale: float,
    obs: wp.array2d,
    dist: wp.array2d,
    device=None,
) -> None:
    """Fill the global observation ``obs`` [W, G] and the last tip's distance ``dist`` [W, 1]."""
    wp.launch(
        compute_global_observations,
        dim=fold_base.shape[0],
        inputs=[fold_base, fold_tip, joint_q, joint_qd, goal_world, theta, qd_scale, err_scale],
        outputs=[obs, dist],
        device=device or obs.device,
    )
