"""Serial-chain dynamics: Featherstone's articulated-body algorithm (ABA), one thread per chain, every substep
of a control step inside one launch.

Spatial vectors are (angular, linear) about a per-chain origin ``o`` (the root joint's anchor, so float32 keeps
its precision however far a world sits from the world origin), all in world axes. Motion vectors are
``(w, v_o)`` with ``v_o`` the velocity of the body point at ``o``; force vectors are ``(n_o, f)``. Working in
one frame means the inward pass adds 6x6 inertias without any frame change.

The PD drive, the passive joint spring/damper and an active limit spring/damper are integrated implicitly.
With ``qd' = qd + dt qdd`` and ``q' = q + dt qd + c dt^2 qdd`` a joint-space force ``ke (q* - q_e) + kd (qd* -
qd_e)`` evaluated on that step is linear in ``qdd``; its ``qdd`` slope moves to the diagonal of the mass matrix,
which in the ABA is the joint's ``D_i`` term beside the armature: an implicit drive costs nothing extra. The
integrators are the theta method on the drive and the positions: the drive acts at ``(1 - t) x + t x'`` and
``q' = q + dt ((1 - t) qd + t qd')``, so ``c = t`` (``scheme = (t, t^2, t)``). ``t = 1/2`` (``midpoint``) is the
trapezoidal rule on the stiff linear part, second order and A-stable but undamped: on 8 folds the coupled folds'
stiff modes ring; ``t = 1`` (``euler``) is backward Euler on the drive, semi-implicit Euler on the rest, like MuJoCo's
``implicitfast``: first order, damps stiff modes; ``theta`` (default ``t = 0.6``) damps them (``|R(inf)| = 2/3``)
at a small first-order error. The limit spring always acts at the step's end (it must damp, not ring). Gravity,
Coriolis forces and ``joint_f`` are explicit, taken at the step's start. Measured against Newton's MuJoCo solver
at 0.5 ms, 4 s of random targets, RMS joint error on 2 / 4 / 8 folds: theta 0.6 at 5 substeps 2.2 / 2.7 / 5.2
mrad, MuJoCo at its default 4 substeps 7.2 / 7.5 / 9.9 (docs/physics.md).
"""

from __future__ import annotations

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.func
def cross_motion(a: wp.spatial_vector, b: wp.spatial_vector) -> wp.spatial_vector:
    """a, b motion vectors (w, v): a x b = (wa x wb, wa x vb + va x wb)."""
    wa = wp.spatial_top(a)
    va = wp.spatial_bottom(a)
    wb = wp.spatial_top(b)
    vb = wp.spatial_bottom(b)
    return wp.spatial_vector(wp.cross(wa, wb), wp.cross(wa, vb) + wp.cross(va, wb))


@wp.func
def cross_force(a: wp.spatial_vector, f: wp.spatial_vector) -> wp.spatial_vector:
    """a motion (w, v), f force (n, f): a x* f = (w x n + v x f, w x f)."""
    w = wp.spatial_top(a)
    v = wp.spatial_bottom(a)
    n = wp.spatial_top(f)
    ff = wp.spatial_bottom(f)
    return wp.spatial_vector(wp.cross(w, n) + wp.cross(v, ff), wp.cross(w, ff))


@wp.func
def rigid_inertia(m: float, c: wp.vec3, Ic: wp.mat33) -> wp.spatial_matrix:
    """Spatial inertia about o of mass m [kg] with COM c (relative to o, world axes) and COM inertia Ic (world)."""
    C = wp.skew(c)
    tl = Ic - m * (C * C)
    mC = m * C
    out = wp.spatial_matrix()
    for r in range(3):
        for s in range(3):
            out[r, s] = tl[r, s]
            out[r, s + 3] = mC[r, s]
            out[r + 3, s] = -mC[r, s]
    out[3, 3] = m
    out[4, 4] = m
    out[5, 5] = m
    return out


@wp.func
def link_frame(T_joint: wp.transform, X_c: wp.transform, axis: wp.vec3, q: float) -> wp.transform:
    """World frame of a revolute link from its joint's world anchor frame T_joint: rotation q about axis, then
    the inverse of the child anchor X_c."""
    X_j = wp.transform(wp.vec3(0.0), wp.quat_from_axis_angle(axis, q))
    return T_joint * X_j * wp.transform_inverse(X_c)


@wp.func
def chain_accelerations(
    first: int,
    count: int,
    slot0: int,
    slot_stride: int,
    joint_X_p: wp.array[wp.transform],
    joint_X_c: wp.array[wp.transform],
    joint_axis: wp.array[wp.vec3],
    joint_child: wp.array[int],
    body_mass: wp.array[float],
    body_com: wp.array[wp.vec3],
    body_inertia: wp.array[wp.mat33],
    joint_armature: wp.array[float],
    joint_target_ke: wp.array[float],
    joint_target_kd: wp.array[float],
    joint_damping: wp.array[float],
    joint_stiffness: wp.array[float],
    joint_rest_q: wp.array[float],
    joint_limit_lower: wp.array[float],
    joint_limit_upper: wp.array[float],
    joint_limit_ke: wp.array[float],
    joint_limit_kd: wp.array[float],
    gravity: wp.vec3,
    joint_q: wp.array[float],
    joint_qd: wp.array[float],
    joint_target_q: wp.array[float],
    joint_target_qd: wp.array[float],
    joint_f: wp.array[float],
    dt: float,
    scheme: wp.vec3,
    s_S: wp.array[wp.spatial_vector],
    s_c: wp.array[wp.spatial_vector],
    s_p: wp.array[wp.spatial_vector],
    s_Ic: wp.array[wp.mat33],
    s_mc: wp.array[wp.vec4],
    s_U: wp.array[wp.spatial_vector],
    s_Du: wp.array[wp.vec2],
    qdd: wp.array[float],
):
    """Joint accelerations qdd [count] of the chain joints first..first+count-1 (joint index = dof = coord index)
    with the drives implicit over dt (dt = 0: the plain forward dynamics). s_* are per-link scratch slots."""
    o = wp.transform_get_translation(joint_X_p[first])
    T = wp.transform_identity()
    v = wp.spatial_vector()
    # Outward: link frames, motion subspaces S, velocities, velocity-product accelerations c, rigid inertias,
    # bias forces p = v x* I v.
    for i in range(count):
        j = first + i
        b = joint_child[j]
        T_joint = T * joint_X_p[j]
        T = link_frame(T_joint, joint_X_c[j], joint_axis[j], joint_q[j])
        a_w = wp.quat_rotate(wp.transform_get_rotation(T_joint), joint_axis[j])
        p = wp.transform_get_translation(T_joint) - o
        S = wp.spatial_vector(a_w, wp.cross(p, a_w))
        vJ = S * joint_qd[j]
        v = v + vJ
        R = wp.quat_to_matrix(wp.transform_get_rotation(T))
        m = body_mass[b]
        c = wp.transform_point(T, body_com[b]) - o
        Ic = R * body_inertia[b] * wp.transpose(R)
        w = wp.spatial_top(v)
        P = m * (wp.spatial_bottom(v) + wp.cross(w, c))
        h = wp.spatial_vector(Ic * w + wp.cross(c, P), P)
        slot = slot0 + i * slot_stride
        s_S[slot] = S
        s_c[slot] = cross_motion(v, vJ)
        s_p[slot] = cross_force(v, h)
        s_Ic[slot] = Ic  # the 6x6 inertia is rebuilt inward: 13 floats through memory instead of 36
        s_mc[slot] = wp.vec4(m, c[0], c[1], c[2])
    # Inward: articulated inertias IA and bias forces pA; D_i carries armature and the implicit drive terms.
    IA = wp.spatial_matrix()
    pA = wp.spatial_vector()
    for r in range(count):
        i = count - 1 - r
        j = first + i
        slot = slot0 + i * slot_stride
        mc = s_mc[slot]
        IA = IA + rigid_inertia(mc[0], wp.vec3(mc[1], mc[2], mc[3]), s_Ic[slot])
        pA = pA + s_p[slot]
        S = s_S[slot]
        q = joint_q[j]
        qd = joint_qd[j]
        ke = joint_target_ke[j]
        kd = joint_target_kd[j]
        ks = joint_stiffness[j]
        kv = joint_damping[j]
        # Drive and passive spring at q + a1 dt qd + a2 dt^2 qdd, velocity qd + a1 dt qdd (scheme = a1, a2, c2
        # with q' = q + dt qd + c2 dt^2 qdd). The limit spring acts at the end of the step, q'.
        a1 = scheme[0]
        a2 = scheme[1]
        c2 = scheme[2]
        q_eval = q + a1 * dt * qd
        tau = joint_f[j] + ke * (joint_target_q[j] - q_eval) + kd * (joint_target_qd[j] - qd)
        tau += ks * (joint_rest_q[j] - q_eval) - kv * qd
        extra = joint_armature[j] + a2 * dt * dt * (ke + ks) + a1 * dt * (kd + kv)
        lo = joint_limit_lower[j]
        hi = joint_limit_upper[j]
        if q < lo or q > hi:
            lim = wp.where(q < lo, lo, hi)
            lke = joint_limit_ke[j]
            lkd = joint_limit_kd[j]
            tau += lke * (lim - q - dt * qd) - lkd * qd
            extra += c2 * dt * dt * lke + dt * lkd
        U = IA * S
        D = wp.dot(S, U) + extra
        u = tau - wp.dot(S, pA)
        s_U[slot] = U
        s_Du[slot] = wp.vec2(D, u)
        if i > 0:
            inv_D = 1.0 / D
            Ia = IA - wp.outer(U, U * inv_D)  # one division, not 36
            pA = pA + Ia * s_c[slot] + U * (u * inv_D)
            IA = Ia
    # Outward: accelerations. Gravity enters as an upward acceleration of the fixed base.
    acc = wp.spatial_vector(wp.vec3(0.0), -gravity)
    for i in range(count):
        j = first + i
        slot = slot0 + i * slot_stride
        acc1 = acc + s_c[slot]
        Du = s_Du[slot]
        x = (Du[1] - wp.dot(s_U[slot], acc1)) / Du[0]
        qdd[j] = x
        acc = acc1 + s_S[slot] * x


@wp.func
def write_chain_bodies(
    first: int,
    count: int,
    joint_X_p: wp.array[wp.transform],
    joint_X_c: wp.array[wp.transform],
    joint_axis: wp.array[wp.vec3],
    joint_child: wp.array[int],
    body_com: wp.array[wp.vec3],
    joint_q: wp.array[float],
    joint_qd: wp.array[float],
    body_q: wp.array[wp.transform],
    body_qd: wp.array[wp.spatial_vector],
):
    """Forward kinematics of one chain: body_q (world frames) and body_qd in Newton's convention
    (linear velocity of the COM, angular velocity; world axes)."""
    T = wp.transform_identity()
    w = wp.vec3(0.0)
    v0 = wp.vec3(0.0)  # velocity of the body point at the world origin
    for i in range(count):
        j = first + i
        b = joint_child[j]
        T_joint = T * joint_X_p[j]
        T = link_frame(T_joint, joint_X_c[j], joint_axis[j], joint_q[j])
        a_w = wp.quat_rotate(wp.transform_get_rotation(T_joint), joint_axis[j])
        qd = joint_qd[j]
        w = w + a_w * qd
        v0 = v0 + wp.cross(wp.transform_get_translation(T_joint), a_w) * qd
        c = wp.transform_point(T, body_com[b])
        body_q[b] = T
        body_qd[b] = wp.spatial_vector(v0 + wp.cross(w, c), w)


@wp.func
def chain_gravity(gravity: wp.array[wp.vec3], world: int) -> wp.vec3:
    """Gravity of a world; global world -1 is the last entry (Newton's layout)."""
    g = world
    if g < 0 or g >= gravity.shape[0]:
        g = gravity.shape[0] - 1
    return gravity[g]


@wp.kernel
def step_chains(
    chain_start: wp.array[int],
    substeps: int,
    dt: float,
    scheme: wp.vec3,
    slot_chain: int,
    slot_link: int,
    joint_X_p: wp.array[wp.transform],
    joint_X_c: wp.array[wp.transform],
    joint_axis: wp.array[wp.vec3],
    joint_child: wp.array[int],
    body_world: wp.array[int],
    body_mass: wp.array[float],
    body_com: wp.array[wp.vec3],
    body_inertia: wp.array[wp.mat33],
    joint_armature: wp.array[float],
    joint_target_ke: wp.array[float],
    joint_target_kd: wp.array[float],
    joint_damping: wp.array[float],
    joint_stiffness: wp.array[float],
    joint_rest_q: wp.array[float],
    joint_limit_lower: wp.array[float],
    joint_limit_upper: wp.array[float],
    joint_limit_ke: wp.array[float],
    joint_limit_kd: wp.array[float],
    gravity: wp.array[wp.vec3],
    joint_q_in: wp.array[float],
    joint_qd_in: wp.array[float],
    joint_target_q: wp.array[float],
    joint_target_qd: wp.array[float],
    joint_f: wp.array[float],
    s_S: wp.array[wp.spatial_vector],
    s_c: wp.array[wp.spatial_vector],
    s_p: wp.array[wp.spatial_vector],
    s_Ic: wp.array[wp.mat33],
    s_mc: wp.array[wp.vec4],
    s_U: wp.array[wp.spatial_vector],
    s_Du: wp.array[wp.vec2],
    qdd: wp.array[float],
    joint_q: wp.array[float],
    joint_qd: wp.array[float],
    body_q: wp.array[wp.transform],
    body_qd: wp.array[wp.spatial_vector],
):
    """chain_start [C+1] joint ranges; joint_q/qd_in [J] -> joint_q/qd [J] after substeps * dt (may alias the
    inputs), body_q/body_qd [B] world frames / COM twists; scratch slot = chain * slot_chain + link * slot_link.
    substeps = 0: only qdd [J] at the input state (the accelerations a step of dt would use), nothing else written."""
    chain = wp.tid()
    first = chain_start[chain]
    count = chain_start[chain + 1] - first
    for i in range(count):
        joint_q[first + i] = joint_q_in[first + i]
        joint_qd[first + i] = joint_qd_in[first + i]
    g = chain_gravity(gravity, body_world[joint_child[first]])
    for s in range(wp.max(substeps, 1)):
        chain_accelerations(
            first, count, chain * slot_chain, slot_link,
            joint_X_p, joint_X_c, joint_axis, joint_child, body_mass, body_com, body_inertia,
            joint_armature, joint_target_ke, joint_target_kd, joint_damping, joint_stiffness, joint_rest_q,
            joint_limit_lower, joint_limit_upper, joint_limit_ke, joint_limit_kd, g,
            joint_q, joint_qd, joint_target_q, joint_target_qd, joint_f, dt, scheme,
            s_S, s_c, s_p, s_Ic, s_mc, s_U, s_Du, qdd,
        )  # fmt: skip
        if substeps == 0:  # accelerations only
            return
        # The position update the implicit terms assumed: q' = q + dt qd + c2 dt^2 qdd (c2 = 1: symplectic
        # Euler, q' = q + dt qd'; c2 = 1/2: trapezoid, q' = q + dt (qd + qd') / 2).
        c2 = scheme[2]
        for i in range(count):
            j = first + i
            x = qdd[j]
            qd0 = joint_qd[j]
            joint_qd[j] = qd0 + dt * x
            joint_q[j] = joint_q[j] + dt * qd0 + c2 * dt * dt * x
    write_chain_bodies(first, count, joint_X_p, joint_X_c, joint_axis, joint_child, body_com, joint_q, joint_qd,
                       body_q, body_qd)  # fmt: skip


_MODEL_INPUTS = (
    "joint_X_p", "joint_X_c", "joint_axis", "joint_child", "body_world", "body_mass", "body_com", "body_inertia",
    "joint_armature", "joint_target_ke", "joint_target_kd", "joint_damping", "joint_stiffness", "joint_rest_q",
    "joint_limit_lower", "joint_limit_upper", "joint_limit_ke", "joint_limit_kd", "gravity",
)  # fmt: skip


class ChainScratch:
    """Per-link work slots of every chain: ``num_chains * max_links`` of each, laid out link-major on CUDA
    (neighbouring threads read neighbouring slots) and chain-major on the CPU (one thread's slots in a row)."""

    def __init__(self, num_chains: int, max_links: int, device):
        """Allocate the slots on ``device``."""
        size = max(1, num_chains * max_links)
        self.S = wp.zeros(size, dtype=wp.spatial_vector, device=device)
        self.c = wp.zeros(size, dtype=wp.spatial_vector, device=device)
        self.p = wp.zeros(size, dtype=wp.spatial_vector, device=device)
        self.Ic = wp.zeros(size, dtype=wp.mat33, device=device)
        self.mc = wp.zeros(size, dtype=wp.vec4, device=device)
        self.U = wp.zeros(size, dtype=wp.spatial_vector, device=device)
        self.Du = wp.zeros(size, dtype=wp.vec2, device=device)
        if wp.get_device(device).is_cuda:
            self.slot_chain, self.slot_link = 1, num_chains
        else:
            self.slot_chain, self.slot_link = max_links, 1

    def arrays(self) -> list:
        """The slot arrays in kernel argument order."""
        return [self.S, self.c, self.p, self.Ic, self.mc, self.U, self.Du]


def launch_step_chains(
    *,
    model,
    chain_start: wp.array,
    scratch: ChainScratch,
    substeps: int,
    dt: float,
    scheme: tuple[float, float, float],
    joint_q_in: wp.array,
    joint_qd_in: wp.array,
    joint_target_q: wp.array,
    joint_target_qd: wp.array,
    joint_f: wp.array,
    qdd: wp.array,
    joint_q: wp.array,
    joint_qd: wp.array,
    body_q: wp.array,
    body_qd: wp.array,
) -> None:
    """Advance every chain of ``model`` (a Newton Model) by ``substeps`` steps of ``dt`` [s] (0: only ``qdd`` at
    the input state, the accelerations a step of ``dt`` would use; nothing else written): reads the state
    (``joint_q_in``, ``joint_qd_in``) and control, writes ``joint_q``, ``joint_qd`` (may be the inputs),
    ``body_q`` and ``body_qd``; ``qdd`` [J] is left holding the last substep's accelerations."""
    wp.launch(
        step_chains,
        dim=chain_start.shape[0] - 1,
        inputs=[chain_start, int(substeps), float(dt), wp.vec3(*scheme), scratch.slot_chain, scratch.slot_link]
        + [getattr(model, name) for name in _MODEL_INPUTS]
        + [joint_q_in, joint_qd_in, joint_target_q, joint_target_qd, joint_f],
        outputs=scratch.arrays() + [qdd, joint_q, joint_qd, body_q, body_qd],
        device=chain_start.device,
    )

