"""Damped-least-squares inverse kinematics of the whole chain: the textbook controller and the reset-time plan.

Frames: joint angles ``q`` [W*D] of each world's chain of D = n*k revolute joints; points in the mount frame
(fold 0's base), where the chain is ``prod_j Rot(axis_j, q_j) * Trans(link_length, 0, 0)``, the convention of
:mod:`modsnake_warp.kernels.resets` and :mod:`modsnake_warp.kernels.fold_frames`. Only the tip's position is
controlled (3 of the D dimensions); the rest of the redundancy goes to the minimum-norm step, or, with a
preferred fold chord, partly to a null-space term that moves each fold's chord (its tip seen from its base) toward
that length without moving the chain's tip to first order.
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


@wp.func
def fold_chord_tip(q: wp.array[float], j0: int, T: wp.transform, axes: wp.array[wp.int32], a0: int, k: int,
                   step: wp.transform):
    """T the frame fold's first joint sits in, q[j0 : j0 + k] its angles -> the fold's tip (the frame of T)."""
    for m in range(k):
        T = joint_frame(T, axes[a0 + m], q[j0 + m]) * step
    return wp.transform_get_translation(T)


@wp.func
def chord_push(L: wp.transform, axis_code: int, base: wp.vec3, fold_tip: wp.vec3, chord: float, chord_gain: float):
    """-chord_gain * (|c| - chord) * d|c|/dq_j for the joint of link frame L inside a fold whose base is ``base`` and
    tip ``fold_tip`` (c = fold_tip - base): the gradient step of (|c| - chord)^2 / 2 on that joint. Joints below
    the fold move its base and tip rigidly together, so only the fold's own joints change |c|."""
    c = fold_tip - base
    length = wp.length(c)
    if length < 1.0e-9:
        return 0.0
    lever = wp.cross(wp.transform_vector(L, axis_vector(axis_code)), fold_tip - wp.transform_get_translation(L))
    return -chord_gain * (length - chord) * wp.dot(c, lever) / length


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
    k: int,
    chord: float,
    chord_gain: float,
    q_out: wp.array[float],
    tip: wp.array[wp.vec3],
):
    """q_in [W*D] rad, goal [W] mount frame -> q_out [W*D] after ``iterations`` damped-least-squares steps
    q += gain * J^+ e + (I - J^+ J) z, J^+ = J^T (J J^T + damping^2 I)^-1, e = goal - tip clipped to max_error
    [m], each q clamped to [low, high]; tip [W] mount frame at q_out. J [3, D] is the tip position's Jacobian;
    z [D] (0 when chord <= 0) pushes each k-joint fold's chord toward ``chord`` [m] (:func:`chord_push`)."""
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
        # Pass 2: J J^T = sum_j c_j c_j^T, c_j = axis_j x (tip - pivot_j), the Jacobian's column j; and J z.
        A = wp.mat33(0.0)
        Jz = wp.vec3(0.0)
        T = wp.transform_identity()
        base = wp.vec3(0.0)
        fold_tip = wp.vec3(0.0)
        for j in range(D):
            if chord > 0.0 and j % k == 0:
                base = wp.transform_get_translation(T)
                fold_tip = fold_chord_tip(q_out, q0 + j, T, axes, j, k, step)
            L = joint_frame(T, axes[j], q_out[q0 + j])
            c = jacobian_column(L, axes[j], p_tip)
            A += wp.outer(c, c)
            if chord > 0.0:
                Jz += c * chord_push(L, axes[j], base, fold_tip, chord, chord_gain)
            T = L * step
        M = wp.inverse(A + damping * damping * wp.identity(n=3, dtype=float))
        y = M * e
        w = M * Jz
        # Pass 3: q_j += gain * c_j . y + z_j - c_j . w, the columns (and fold tips) recomputed at the angles
        # before this update (a kernel cannot keep D of them: D is known only at launch).
        T = wp.transform_identity()
        for j in range(D):
            if chord > 0.0 and j % k == 0:
                base = wp.transform_get_translation(T)
                fold_tip = fold_chord_tip(q_out, q0 + j, T, axes, j, k, step)
            qj = q_out[q0 + j]
            L = joint_frame(T, axes[j], qj)
            c = jacobian_column(L, axes[j], p_tip)
            dq = gain * wp.dot(c, y)
            if chord > 0.0:
                dq += chord_push(L, axes[j], base, fold_tip, chord, chord_gain) - wp.dot(c, w)
            q_out[q0 + j] = wp.clamp(qj + dq, low, high)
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
    k: int = 1,
    chord: float = 0.0,
    chord_gain: float = 0.0,
    q_out: wp.array,
    tip: wp.array,
    device=None,
) -> None:
    """Run ``iterations`` damped-least-squares steps of every world's chain toward its goal (mount frame);
    ``q_out`` may be ``q_in`` (each world's thread reads its angles before it writes them). With ``chord`` > 0
    [m], a null-space term of gain ``chord_gain`` [rad/m^2] also moves each ``k``-joint fold's chord toward it."""
    if chord > 0.0 and axes.shape[0] % k:
        raise ValueError(f"launch_step_chain_ik: k = {k} does not divide the chain's {axes.shape[0]} joints")
    wp.launch(
        step_chain_ik,
        dim=goal.shape[0],
        inputs=[q_in, axes, goal, link_length, damping, max_error, gain, low, high, int(iterations), int(k),
                float(chord), float(chord_gain)],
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
