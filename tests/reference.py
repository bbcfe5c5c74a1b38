"""Slow, obvious NumPy references for the kernels: plain loops of joint rotations along the chain.

Nothing here calls a kernel or Newton; everything is rebuilt from the SnakeSpec and the joint angles.
"""

from __future__ import annotations

import math

import numpy as np

AXES = {"x": np.array([1.0, 0.0, 0.0]), "y": np.array([0.0, 1.0, 0.0]), "z": np.array([0.0, 0.0, 1.0])}


def rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """3x3 rotation about the unit ``axis`` by ``angle`` (Rodrigues)."""
    x, y, z = axis
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


def quat_to_matrix(q) -> np.ndarray:
    """3x3 matrix of a quaternion given as (x, y, z, w)."""
    x, y, z, w = (float(v) for v in q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def homogeneous(R=None, p=None) -> np.ndarray:
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if p is not None:
        T[:3, 3] = p
    return T


def transform7_to_matrix(t) -> np.ndarray:
    """4x4 matrix of a (px, py, pz, qx, qy, qz, qw) transform."""
    t = np.asarray(t, dtype=np.float64)
    return homogeneous(quat_to_matrix(t[3:]), t[:3])


def chain_frames(spec, q):
    """World frames of one snake for joint angles ``q`` [n*k].

    Returns (fold_bases [n], fold_tips [n], links [n*k]) as lists of 4x4 matrices: a fold's base is where its
    first joint sits (the mount for fold 0), a link frame is its joint frame after the rotation, a tip is the
    end of the fold's last link.
    """
    T = transform7_to_matrix(spec.base_pose)
    to_next = homogeneous(p=[spec.link_length, 0.0, 0.0])
    bases, tips, links = [], [], []
    for i in range(spec.n):
        bases.append(T.copy())
        for j in range(spec.k):
            T = T @ homogeneous(rotation(AXES[spec.axis_of(j)], float(q[i * spec.k + j])))
            links.append(T.copy())
            T = T @ to_next
        tips.append(T.copy())
    return bases, tips, links


def link_mass(spec) -> float:
    """Mass of one capsule link of length L (cylinder of length L plus two half-spheres) [kg]."""
    r, L = spec.link_radius, spec.link_length
    return spec.link_density * (math.pi * r * r * L + 4.0 / 3.0 * math.pi * r**3)


def gravity_torques(spec, q, g=9.81):
    """Joint torques [n*k] that hold every link's weight at joint angles ``q``: -sum over outer links of
    axis . ((com - pivot) x m g)."""
    _, _, links = chain_frames(spec, q)
    m = link_mass(spec)
    weight = np.array([0.0, 0.0, -g]) * m
    com = [T[:3, :3] @ np.array([0.5 * spec.link_length, 0.0, 0.0]) + T[:3, 3] for T in links]
    tau = np.zeros(spec.dof)
    for j, Tj in enumerate(links):
        axis = Tj[:3, :3] @ AXES[spec.axis_of(j % spec.k)]
        for link in range(j, spec.dof):
            tau[j] -= axis @ np.cross(com[link] - Tj[:3, 3], weight)
    return tau


def mounted(spec):
    """The spec with its mount at the identity: the kernel works in the mount frame."""
    return spec.replace(base_pose=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0))


def fold_chords(spec, q):
    """Each fold's chord length [n]: its tip's distance from its base at the joint angles ``q``."""
    bases, tips, _ = chain_frames(mounted(spec), q)
    return np.array([np.linalg.norm(t[:3, 3] - b[:3, 3]) for b, t in zip(bases, tips)])


def dls_step_reference(spec, q, goal, damping, max_error, gain, low, high, chord=0.0, chord_gain=0.0):
    """One damped-least-squares step, the slow way: the Jacobian column by column from the chain's frames; with
    ``chord`` > 0 plus the null-space projection of z = -chord_gain * grad_q sum_i (|c_i| - chord)^2 / 2, the
    gradient by central differences of the fold chords over every joint."""
    _, tips, links = chain_frames(mounted(spec), q)
    tip = tips[-1][:3, 3]
    e = goal - tip
    if np.linalg.norm(e) > max_error:
        e = e * max_error / np.linalg.norm(e)
    J = np.zeros((3, spec.dof))
    for j, L in enumerate(links):
        axis = L[:3, :3] @ AXES[spec.axis_of(j % spec.k)]
        J[:, j] = np.cross(axis, tip - L[:3, 3])
    pinv = J.T @ np.linalg.inv(J @ J.T + damping**2 * np.eye(3))
    dq = gain * pinv @ e
    if chord > 0.0:
        err = fold_chords(spec, q) - chord
        z = np.zeros(spec.dof)
        for j in range(spec.dof):
            h = np.zeros(spec.dof)
            h[j] = 1e-6
            grad = (fold_chords(spec, q + h) - fold_chords(spec, q - h)) / 2e-6
            z[j] = -chord_gain * float(err @ grad)
        dq = dq + z - pinv @ (J @ z)
    return np.clip(q + dq, low, high)
