"""Joint position targets: the commands the drives receive each control step."""

from __future__ import annotations

import warp as wp


@wp.kernel
def clip_joint_targets(
    command: wp.array[float],
    low: float,
    high: float,
    joint_target: wp.array[float],
):
    """command [W*n*k] rad, any value -> joint_target [W*n*k] rad, clipped to [low, high]; NaN becomes 0."""
    tid = wp.tid()
    c = command[tid]
    # NaN compares false everywhere: without this it would pass through the clip and poison the solver.
    if not wp.isfinite(c):
        if c > 0.0:
            c = high
        elif c < 0.0:
            c = low
        else:
            c = 0.0
    joint_target[tid] = wp.clamp(c, low, high)


def launch_clip_joint_targets(
    *, command: wp.array, low: float, high: float, joint_target: wp.array, device=None
) -> None:
    """Write ``command`` clipped to ``[low, high]`` into ``joint_target`` (both flat, length W*n*k)."""
    wp.launch(
        clip_joint_targets,
        dim=command.shape[0],
        inputs=[command, low, high],
        outputs=[joint_target],
        device=device or command.device,
    )
