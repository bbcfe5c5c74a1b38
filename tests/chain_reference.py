"""A slow NumPy reference of serial-chain dynamics, written from the Lagrangian, not from the ABA.

Mass matrix from the body Jacobians (sum of m Jv^T Jv + Jw^T I Jw, plus armature), gravity from the COM
Jacobians, Coriolis and centrifugal forces from the Lagrangian identity
``b = dM/dt qd - 1/2 d(qd^T M qd)/dq`` with dM/dq by central finite differences: nothing here shares a line
with the kernel's recursions. Float64 throughout.
"""

from __future__ import annotations

import numpy as np
from reference import quat_to_matrix, rotation


def _transform(t) -> np.ndarray:
    t = np.asarray(t, dtype=np.float64)
    T = np.eye(4)
    T[:3, :3] = quat_to_matrix(t[3:])
    T[:3, 3] = t[:3]
    return T


class ChainReference:
    """One serial revolute chain read from a Newton model's arrays (joints ``first .. first + count - 1``)."""

    def __init__(self, model, first: int, count: int):
        def take(name):
            return getattr(model, name).numpy().astype(np.float64)

        js = slice(first, first + count)
        child = model.joint_child.numpy()[js]
        self.Xp = [_transform(t) for t in take("joint_X_p")[js]]
        self.Xc_inv = [np.linalg.inv(_transform(t)) for t in take("joint_X_c")[js]]
        self.axis = take("joint_axis")[js]
        self.mass = take("body_mass")[child]
        self.com = take("body_com")[child]
        self.inertia = take("body_inertia")[child]
        self.armature = take("joint_armature")[js]
        self.n = count

    def frames(self, q):
        """(link frames [n] 4x4, joint axes in world [n, 3], joint points in world [n, 3])."""
        T = np.eye(4)
        links, axes, points = [], [], []
        for i in range(self.n):
            Tj = T @ self.Xp[i]
            a = Tj[:3, :3] @ self.axis[i]
            R = np.eye(4)
            R[:3, :3] = rotation(self.axis[i] / np.linalg.norm(self.axis[i]), q[i])
            T = Tj @ R @ self.Xc_inv[i]
            links.append(T)
            axes.append(a)
            points.append(Tj[:3, 3])
        return links, np.array(axes), np.array(points)

    def jacobians(self, q):
        """Per body: (COM position [3], COM Jacobian Jv [3, n], angular Jacobian Jw [3, n], world inertia [3, 3])."""
        links, axes, points = self.frames(q)
        out = []
        for b in range(self.n):
            c = links[b][:3, :3] @ self.com[b] + links[b][:3, 3]
            Jv = np.zeros((3, self.n))
            Jw = np.zeros((3, self.n))
            for j in range(b + 1):
                Jw[:, j] = axes[j]
                Jv[:, j] = np.cross(axes[j], c - points[j])
            R = links[b][:3, :3]
            out.append((c, Jv, Jw, R @ self.inertia[b] @ R.T))
        return out

    def mass_matrix(self, q) -> np.ndarray:
        """M(q) [n, n], armature on the diagonal."""
        M = np.diag(self.armature)
        for b, (_, Jv, Jw, inertia) in enumerate(self.jacobians(q)):
            M = M + self.mass[b] * Jv.T @ Jv + Jw.T @ inertia @ Jw
        return M

    def gravity_force(self, q, g) -> np.ndarray:
        """Generalized gravity force [n] for gravity ``g`` [3]."""
        return sum(self.mass[b] * Jv.T @ np.asarray(g) for b, (_, Jv, _, _) in enumerate(self.jacobians(q)))  # pyright: ignore[reportReturnType]

    def bias(self, q, qd, h: float = 1e-6) -> np.ndarray:
        """Coriolis + centrifugal forces C(q, qd) qd [n] (Lagrangian identity, central differences)."""
        dM = []
        for k in range(self.n):
            e = np.zeros(self.n)
            e[k] = h
            dM.append((self.mass_matrix(q + e) - self.mass_matrix(q - e)) / (2 * h))
        Mdot = sum(dM[k] * qd[k] for k in range(self.n))
        grad = np.array([0.5 * qd @ dM[k] @ qd for k in range(self.n)])
        return Mdot @ qd - grad

    def qdd(self, q, qd, tau, g, extra_diag) -> np.ndarray:
        """Solve (M + diag(extra_diag)) qdd = tau + G(q) - C(q, qd) qd."""
        M = self.mass_matrix(q) + np.diag(extra_diag)
        return np.linalg.solve(M, tau + self.gravity_force(q, g) - self.bias(q, qd))


def drive_terms(q, qd, dt, target_q, target_qd, joint_f, ke, kd, lower, upper, limit_ke, limit_kd, theta=0.5):
    """(explicit torque [n], diagonal [n]) of the PD drive and limit springs, implicit over ``dt`` (no passive
    spring/damper). With ``q' = q + dt ((1 - theta) qd + theta qd')`` and ``qd' = qd + dt qdd`` (theta = 1/2
    midpoint, 1 Euler), the drive acts at ``(1 - theta) x + theta x'`` of the step's start and end, the limit
    spring at its end. Each force is split into its qdd-free part and its qdd slope."""
    c = theta  # q' = q + dt qd + c dt^2 qdd
    w = theta  # where in the step the drive acts
    # drive at q + w (q' - q) = q + w dt qd + w c dt^2 qdd, qd + w dt qdd
    tau = joint_f + ke * (target_q - (q + w * dt * qd)) + kd * (target_qd - qd)
    diag = w * c * dt * dt * ke + w * dt * kd
    below, above = q < lower, q > upper
    lim = np.where(below, lower, upper)
    active = below | above
    tau = tau + np.where(active, limit_ke * (lim - q - dt * qd) - limit_kd * qd, 0.0)
    diag = diag + np.where(active, c * dt * dt * limit_ke + dt * limit_kd, 0.0)
    return tau, diag
