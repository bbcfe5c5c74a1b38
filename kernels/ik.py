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
def chord_push(axis_w: wp.vec3, pivot: wp.vec3, base: wp.vec3, fold_tip: wp.vec3, chord: float, chord_gain: float):
    """-chord_gain * (|c| - chord) * d|c|/dq_j for the joint of world axis ``axis_w`` at ``pivot`` inside a fold whose
    base is ``base`` and tip ``fold_tip`` (c = fold_tip - base): the gradient step of (|c| - chord)^2 / 2 on that
    joint. Joints below the fold move its base and tip rigidly together, so only the fold's own joints change |c|."""
    c = fold_tip - base
    length = wp.length(c)
    if length < 1.0e-9:
        return 0.0
    lever = wp.cross(axis_w, fold_tip - pivot)
    return -chord_gain * (length - chord) * wp.dot(c, lever) / length


@wp.func
def fold_tip_of(pivot: wp.array[wp.vec3], q0: int, j: int, k: int, D: int, p_tip: wp.vec3):
    """The tip of the k-joint fold whose first joint is j: the pivot of the next fold's first joint, or the chain's
    tip for the last fold (mount frame)."""
    if j + k < D:
        return pivot[q0 + j + k]
    return p_tip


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
    axis_w: wp.array[wp.vec3],
    pivot: wp.array[wp.vec3],
):
    """q_in [W*D] rad, goal [W] mount frame -> q_out [W*D] after ``iterations`` damped-least-squares steps
    q += gain * J^+ e + (I - J^+ J) z, J^+ = J^T (J J^T + damping^2 I)^-1, e = goal - tip clipped to max_error
    [m], each q clamped to [low, high]; tip [W] mount frame at q_out. J [3, D] is the tip position's Jacobian;
    z [D] (0 when chord <= 0) pushes each k-joint fold's chord toward ``chord`` [m] (:func:`chord_push`).
    axis_w, pivot [W*D]: scratch, each joint's world axis and position (mount frame) at the iteration's angles."""
    env = wp.tid()
    D = axes.shape[0]
    q0 = env * D
    step = wp.transform(wp.vec3(link_length, 0.0, 0.0), wp.quat_identity())
    for j in range(D):
        q_out[q0 + j] = q_in[q0 + j]
    for _it in range(iterations):
        # Pass 1: the chain's frames at the current angles, once: each joint's world axis and pivot, and the tip.
        T = wp.transform_identity()
        for j in range(D):
            L = joint_frame(T, axes[j], q_out[q0 + j])
            axis_w[q0 + j] = wp.transform_vector(L, axis_vector(axes[j]))
            pivot[q0 + j] = wp.transform_get_translation(L)
            T = L * step
        p_tip = wp.transform_get_translation(T)
        e = goal[env] - p_tip
        d = wp.length(e)
        if d > max_error:
            e = e * (max_error / d)  # a step the linearisation can take
        # Pass 2: J J^T = sum_j c_j c_j^T, c_j = axis_j x (tip - pivot_j), the Jacobian's column j; and J z.
        A = wp.mat33(0.0)
        Jz = wp.vec3(0.0)
        base = wp.vec3(0.0)
        fold_tip = wp.vec3(0.0)
        for j in range(D):
            if chord > 0.0 and j % k == 0:
                base = pivot[q0 + j]
                fold_tip = fold_tip_of(pivot, q0, j, k, D, p_tip)
            c = wp.cross(axis_w[q0 + j], p_tip - pivot[q0 + j])
            A += wp.outer(c, c)
            if chord > 0.0:
                Jz += c * chord_push(axis_w[q0 + j], pivot[q0 + j], base, fold_tip, chord, chord_gain)
        M = wp.inverse(A + damping * damping * wp.identity(n=3, dtype=float))
        y = M * e
        w = M * Jz
        # Pass 3: q_j += gain * c_j . y + z_j - c_j . w, every column (and fold tip) at the angles before this update.
        for j in range(D):
            if chord > 0.0 and j % k == 0:
                base = pivot[q0 + j]
                fold_tip = fold_tip_of(pivot, q0, j, k, D, p_tip)
            c = wp.cross(axis_w[q0 + j], p_tip - pivot[q0 + j])
            dq = gain * wp.dot(c, y)
            if chord > 0.0:
                dq += chord_push(axis_w[q0 + j], pivot[q0 + j], base, fold_tip, chord, chord_gain) - wp.dot(c, w)
            q_out[q0 + j] = wp.clamp(q_out[q0 + j] + dq, low, high)
    tip[env] = chain_tip(q_out, q0, axes, step)


def ik_scratch(size: int, device) -> tuple[wp.array, wp.array]:
    """The scratch arrays of :func:`launch_step_chain_ik` for ``size`` = worlds * D joints (allocate once, reuse)."""
    return wp.zeros(size, dtype=wp.vec3, device=device), wp.zeros(size, dtype=wp.vec3, device=device)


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
    scratch: tuple[wp.array, wp.array] | None = None,
    device=None,
) -> None:
    """Run ``iterations`` damped-least-squares steps of every world's chain toward its goal (mount frame);
    ``q_out`` may be ``q_in`` (each world's thread reads its angles before it writes them). With ``chord`` > 0
    [m], a null-space term of gain ``chord_gain`` [rad/m^2] also moves each ``k``-joint fold's chord toward it.
    ``scratch``: :func:`ik_scratch` of q_out's size, for callers that launch every control step (else allocated
    here)."""
    if chord > 0.0 and axes.shape[0] % k:
        raise ValueError(f"launch_step_chain_ik: k = {k} does not divide the chain's {axes.shape[0]} joints")
    device = device or q_out.device
    axis_w, pivot = scratch if scratch is not None else ik_scratch(q_out.shape[0], device)
    if axis_w.shape[0] != q_out.shape[0] or pivot.shape[0] != q_out.shape[0]:  # the kernel writes W*D of each
        raise ValueError(f"launch_step_chain_ik: scratch of {axis_w.shape[0]} / {pivot.shape[0]} joints, allowed: "
                         f"{q_out.shape[0]} (ik_scratch of q_out's size)")
    wp.launch(
        step_chain_ik,
        dim=goal.shape[0],
        inputs=[q_in, axes, goal, link_length, damping, max_error, gain, low, high, int(iterations), int(k),
                float(chord), float(chord_gain)],
        outputs=[q_out, tip, axis_w, pivot],
        device=device,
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
