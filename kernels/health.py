"""Simulation health: per-world checks that the state is still finite (a diverged world must not poison a batch)."""

from __future__ import annotations

import warp as wp


@wp.kernel
def flag_diverged_worlds(
    joint_q: wp.array[float],
    joint_qd: wp.array[float],
    reward: wp.array[float],
    dof: int,
    max_abs_qd: float,
    diverged: wp.array[wp.int32],
):
    """joint_q, joint_qd [W*dof] rad, rad/s; reward [W] -> diverged [W]: 1 where any of the world's joint angles or
    rates, or its reward, is not finite, or a rate exceeds max_abs_qd (the step before a blow-up), else 0."""
    world = wp.tid()
    bad = int(0)
    r = reward[world]
    if wp.isnan(r) or wp.isinf(r):
        bad = 1
    for j in range(dof):
        q = joint_q[world * dof + j]
        qd = joint_qd[world * dof + j]
        # abs(qd) > max is false for NaN, so NaN and inf are tested on their own.
        if wp.isnan(q) or wp.isinf(q) or wp.isnan(qd) or wp.isinf(qd) or wp.abs(qd) > max_abs_qd:
            bad = 1
    diverged[world] = bad


def launch_flag_diverged_worlds(
    *,
    joint_q: wp.array,
    joint_qd: wp.array,
    reward: wp.array,
    dof: int,
    max_abs_qd: float,
    diverged: wp.array,
    device=None,
) -> None:
    """Fill ``diverged`` [W] int32 with 1 for every world whose state or reward is not finite (see the kernel)."""
    wp.launch(
        flag_diverged_worlds,
        dim=diverged.shape[0],
        inputs=[joint_q, joint_qd, reward, dof, max_abs_qd],
        outputs=[diverged],
        device=device or diverged.device,
    )
