"""Damped-least-squares inverse kinematics of the whole chain: the textbook controller and the reset-time plan.

Frames: joint angles ``q`` [W*D] of each world's chain of D = n*k revolute joints; points in the mount frame
(fold 0's base), where the chain is ``prod_j Rot(axis_j, q_j) * Trans(link_length, 0, 0)``, the convention of
:mod:`modsnake_warp.kernels.resets` and :mod:`modsnake_warp.kernels.fold_frames`. Only the tip's position is
controlled (3 of the D dimensions); the rest of the redundancy goes to the minimum-norm step.
"""

from __future__ import annotations

import warp as wp

from .resets import axis_vector

# Nothing differentiates through these kernels: skip generating their adjoints (faster compiles).
wp.set_module_options({"enable_backward": False})


@wp.func
def joint_frame(T: wp.transform, axis_code: int, angle: float):
    """T the frame a joint sits in -> that frame after the joint's rotation (the link frame)."""
    return T * wp.transform(wp.vec3(0.0), wp.quat_from_axis_angle(axis_vector(axis_code), angle))


@wp.func
def chain_tip(q: wp.array[float], q0: int, axes: wp.array[wp.int32], step: wp.transform):
    """q[q0 : q0 + D] rad -> the chain's tip (mount frame)."""
    T = wp.transform_identity()
    for j in range(axes.shape[0]):
        T = joint_frame(T, axes[j], q[q0 + j]) * step
    return wp.transform_get_translation(T)


@wp.func
def jacobian_column(L: wp.transform, axis_code: int, p_tip: wp.vec3):
    """L a link frame (mount frame), p_tip the tip -> the tip position's Jacobian column of that link's joint."""
    return wp.cross(wp.transform_vector(L, axis_vector(axis_code)), p_tip - wp.transform_get_translation(L))


@wp.kernel
def step_chain_ik(
    q_in: wp.array[float],
    axes: wp.array[wp.int32],
    goal: wp.array[wp.vec3],
    link_length: float,
    damping: float,
    max_error: float,
    gain: float,
    low: float,
    high: float,
    iterations: int,
    q_out: wp.array[float],
    tip: wp.array[wp.vec3],
):
    """q_in [W*D] rad, goal [W] mount frame -> q_out [W*D] after ``iterations`` damped-least-squares steps
    q += gain * J^T (J J^T + damping^2 I)^-1 e, e = goal - tip clipped to max_error [m], each q clamped to
    [low, high]; tip [W] mount frame at q_out. J [3, D] is the tip position's Jacobian."""
    env = wp.tid()
    D = axes.shape[0]
    q0 = env * D
    step = wp.transform(wp.vec3(link_length, 0.0, 0.0), wp.quat_identity())
    for j in range(D):
        q_out[q0 + j] = q_in[q0 + j]
    for _it in range(iterations):
        # Pass 1: the tip at the current angles.
        p_tip = chain_tip(q_out, q0, axes, step)
        e = goal[env] - p_tip
        d = wp.length(e)
        if d > max_error:
            e = e * (max_error / d)  # a step the linearisation can take
        # Pass 2: J J^T = sum_j c_j c_j^T, c_j = axis_j x (tip - pivot_j), the Jacobian's column j.
        A = wp.mat33(0.0)
        T = wp.transform_identity()
        for j in range(D):
            L = joint_frame(T, axes[j], q_out[q0 + j])
            c = jacobian_column(L, axes[j], p_tip)
            A += wp.outer(c, c)
            T = L * step
        y = wp.inverse(A + damping * damping * wp.identity(n=3, dtype=float)) * e
        # Pass 3: q_j += gain * c_j . y, the columns recomputed at the angles before this update (a kernel
        # cannot keep D of them: D is known only at launch).
        T = wp.transform_identity()
        for j in range(D):
            qj = q_out[q0 + j]
            L = joint_frame(T, axes[j], qj)
            q_out[q0 + j] = wp.clamp(qj + gain * wp.dot(jacobian_column(L, axes[j], p_tip), y), low, high)
            T = L * step
    tip[env] = chain_tip(q_out, q0, axes, step)


def launch_step_chain_ik(
    *,
    q_in: wp.array,
    axes: wp.array,
    goal: wp.array,
    link_length: float,
    damping: float,
    max_error: float,
    gain: float,
    low: float,
    high: float,
    iterations: int = 1,
    q_out: wp.array,
    tip: wp.array,
    device=None,
) -> None:
    """Run ``iterations`` damped-least-squares steps of every world's chain toward its goal (mount frame);
    ``q_out`` may be ``q_in`` (each world's thread reads its angles before it writes them)."""
    wp.launch(
        step_chain_ik,
        dim=goal.shape[0],
        inputs=[q_in, axes, goal, link_length, damping, max_error, gain, low, high, int(iterations)],
        outputs=[q_out, tip],
        device=device or q_out.device,
    )


@wp.kernel
def eval_fold_tips_of_angles(
    q: wp.array[float],
    axes: wp.array[wp.int32],
    k: int,
    link_length: float,
    in_fold: int,
    fold_tip: wp.array2d[wp.vec3],
):
    """q [W*D] rad -> fold_tip [W, n]: where each fold's tip is at these angles (n = D / k), in the mount frame
    (in_fold = 0) or in that fold's own base frame at these angles (in_fold = 1)."""
    env = wp.tid()
    D = axes.shape[0]
    step = wp.transform(wp.vec3(link_length, 0.0, 0.0), wp.quat_identity())
    T = wp.transform_identity()
    base = wp.transform_identity()
    for j in range(D):
        T = joint_frame(T, axes[j], q[env * D + j]) * step
        if (j + 1) % k == 0:
            p = wp.transform_get_translation(T)
            if in_fold != 0:
                p = wp.transform_point(wp.transform_inverse(base), p)
            fold_tip[env, j / k] = p
            base = T


def launch_eval_fold_tips_of_angles(
    *, q: wp.array, axes: wp.array, k: int, link_length: float, in_fold: bool = False, fold_tip: wp.array2d,
    device=None
) -> None:
    """Every fold's tip of every world's chain at the joint angles ``q`` (a plan's waypoints): in the mount frame,
    or with ``in_fold`` in each fold's own base frame at those angles."""
    wp.launch(
        eval_fold_tips_of_angles,
        dim=fold_tip.shape[0],
        inputs=[q, axes, int(k), link_length, int(in_fold)],
        outputs=[fold_tip],
        device=device or fold_tip.device,
    )
