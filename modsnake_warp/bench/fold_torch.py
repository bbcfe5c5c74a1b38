"""The per-control-step fold work in plain torch, as the reference our Warp kernels are timed against:
fold frames from the link frames, then every fold's observation row in its own base frame (what
``eval_fold_frames`` + ``compute_fold_observations`` compute). Transforms are Warp's layout [p (3), q xyzw (4)]."""

from __future__ import annotations

import torch


def quat_rotate(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate v [..., 3] by unit quaternions q [..., 4] (xyzw)."""
    w, u = q[..., 3:], q[..., :3]
    t = 2.0 * torch.cross(u, v, dim=-1)
    return v + w * t + torch.cross(u, t, dim=-1)


def quat_conj(q: torch.Tensor) -> torch.Tensor:
    """The conjugate (inverse of a unit quaternion), xyzw."""
    return torch.cat([-q[..., :3], q[..., 3:]], dim=-1)


def fold_observations_torch(body_q, mount, joint_q, joint_qd, goal_in_base, action, n: int, k: int,
                            link_length: float, qd_scale: float, err_scale: float):
    """body_q [W*n*k, 7] world link frames, mount [W, 7] (fold 0's base), joint_q/qd/action [W*n*k],
    goal_in_base [W, n, 3] -> (obs [W*n, 3k+12], dist [W, n])."""
    W = mount.shape[0]
    links = body_q.view(W, n, k, 7)
    last = links[:, :, k - 1]
    along = torch.zeros_like(last[..., :3])
    along[..., 0] = link_length
    tip_p = last[..., :3] + quat_rotate(last[..., 3:], along)  # [W, n, 3]
    tip_q = last[..., 3:]
    base_p = torch.cat([mount[:, None, :3], tip_p[:, :-1]], dim=1)
    base_q = torch.cat([mount[:, None, 3:], tip_q[:, :-1]], dim=1)
    tip = quat_rotate(quat_conj(base_q), tip_p - base_p)
    err = goal_in_base - tip
    rows = W * n
    obs = torch.cat([joint_q.view(rows, k), joint_qd.view(rows, k) * qd_scale, tip.view(rows, 3),
                     goal_in_base.reshape(rows, 3), err.view(rows, 3), torch.tanh(err / err_scale).view(rows, 3),
                     action.view(rows, k)], dim=1)
    return obs, err.norm(dim=-1)
