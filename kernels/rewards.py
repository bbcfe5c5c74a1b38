"""Reach rewards: small named terms per (world, fold), weighted by config and summed."""

from __future__ import annotations

import warp as wp

# Nothing differentiates through these kernels: skip generating their adjoints (faster compiles).
wp.set_module_options({"enable_backward": False})

REWARD_TERMS = ("distance", "proximity", "progress", "action_rate")


@wp.kernel
def compute_reach_rewards(
    dist: wp.array2d[float],
    action: wp.array[float],
    k: int,
    w_distance: float,
    w_proximity: float,
    proximity_scale: float,
    w_progress: float,
    w_action_rate: float,
    roll_action: int,
    prev_dist: wp.array2d[float],
    prev_action: wp.array[float],
    reward: wp.array2d[float],
    terms: wp.array3d[float],
):
    """dist [W, n] m, action [W*n*k] -> reward [W, n], terms [W, n, 4] (weighted, order of REWARD_TERMS).

    prev_dist and prev_action are read, then overwritten with this step's dist and action (prev_action only if
    roll_action != 0: an action held over several control steps is compared with the one before it each time).
    """
    env, fold = wp.tid()
    n = dist.shape[1]
    j0 = (env * n + fold) * k
    d = dist[env, fold]
    rate = float(0.0)
    for j in range(k):
        da = action[j0 + j] - prev_action[j0 + j]
        rate += da * da
        if roll_action != 0:
            prev_action[j0 + j] = action[j0 + j]
    t_dist = -w_distance * d
    t_prox = w_proximity * (1.0 - wp.tanh(d / proximity_scale))
    t_prog = w_progress * (prev_dist[env, fold] - d)
    t_rate = -w_action_rate * rate
    prev_dist[env, fold] = d
    terms[env, fold, 0] = t_dist
    terms[env, fold, 1] = t_prox
    terms[env, fold, 2] = t_prog
    terms[env, fold, 3] = t_rate
    reward[env, fold] = t_dist + t_prox + t_prog + t_rate


def launch_compute_reach_rewards(
    *,
    dist: wp.array2d,
    action: wp.array,
    k: int,
    w_distance: float,
    w_proximity: float,
    proximity_scale: float,
    w_progress: float,
    w_action_rate: float,
    prev_dist: wp.array2d,
    prev_action: wp.array,
    reward: wp.array2d,
    terms: wp.array3d,
    roll_action: bool = True,
    device=None,
) -> None:
    """Fill ``reward`` [W, n] and ``terms`` [W, n, 4]; roll ``prev_dist`` (and, with ``roll_action``,
    ``prev_action``) forward. The caller of a held action passes ``roll_action=False`` and rolls it itself."""
    wp.launch(
        compute_reach_rewards,
        dim=dist.shape,
        inputs=[dist, action, k, w_distance, w_proximity, proximity_scale, w_progress, w_action_rate,
                int(roll_action)],
        outputs=[prev_dist, prev_action, reward, terms],
        device=device or reward.device,
    )
