"""Joint position targets: the commands the drives receive each control step."""

from __future__ import annotations

import warp as wp

# Nothing differentiates through these kernels: skip generating their adjoints (faster compiles).
wp.set_module_options({"enable_backward": False})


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


@wp.kernel
def apply_fold_actions(
    raw_action: wp.array[float],
    clip: float,
    scale: float,
    low: float,
    high: float,
    delta: int,
    action: wp.array[float],
    command: wp.array[float],
):
    """raw_action [W*n*k] policy output -> action [W*n*k] clipped to +-clip (NaN -> 0), command [W*n*k] rad:
    delta=1: command += scale * action, else command = mid + action / clip * half-range; both kept in [low, high]."""
    tid = wp.tid()
    a = raw_action[tid]
    # Test NaN before clamping: clamp(NaN) returns a bound (-clip), which would turn a NaN into a full move.
    if wp.isnan(a):
        a = 0.0
    a = wp.clamp(a, -clip, clip)
    action[tid] = a
    if delta != 0:
        c = command[tid] + scale * a
    else:
        c = 0.5 * (low + high) + 0.5 * (high - low) * a / clip
    command[tid] = wp.clamp(c, low, high)


def launch_apply_fold_actions(
    *,
    raw_action: wp.array,
    clip: float,
    scale: float,
    low: float,
    high: float,
    delta: bool,
    action: wp.array,
    command: wp.array,
    device=None,
) -> None:
    """Turn policy outputs into joint commands for every fold (flat arrays of length W*n*k)."""
    wp.launch(
        apply_fold_actions,
        dim=raw_action.shape[0],
        inputs=[raw_action, clip, scale, low, high, int(delta)],
        outputs=[action, command],
        device=device or command.device,
    )
