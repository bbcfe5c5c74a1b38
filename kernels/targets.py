"""Joint position targets: the commands the drives receive each control step."""

from __future__ import annotations

import warp as wp


@wp.kernel
def clip_joint_targets(
    command: wp.array[float],
    low: float,
    high: float,
    max_delta: float,
    joint_target: wp.array[float],
):
    """command [W*n*k] rad, any value -> joint_target [W*n*k] rad: clipped to [low, high], then moved at most
    max_delta from its previous value (a slew-rate limit); NaN commands hold the previous target."""
    tid = wp.tid()
    c = command[tid]
    prev = joint_target[tid]
    if wp.isnan(c):
        c = prev
    c = wp.clamp(c, low, high)  # +-inf clip to the bounds
    joint_target[tid] = wp.clamp(c, prev - max_delta, prev + max_delta)


def launch_clip_joint_targets(
    *, command: wp.array, low: float, high: float, max_delta: float, joint_target: wp.array, device=None
) -> None:
    """Move ``joint_target`` toward ``command`` clipped to ``[low, high]``, by at most ``max_delta`` (flat, W*n*k)."""
    wp.launch(
        clip_joint_targets,
        dim=command.shape[0],
        inputs=[command, low, high, max_delta],
        outputs=[joint_target],
        device=device or command.device,
    )
