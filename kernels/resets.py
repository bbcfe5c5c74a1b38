"""Episode resets of the reach tasks: per-world seeded draws of start poses and reachable goals."""

from __future__ import annotations

import warp as wp

# Nothing differentiates through these kernels: skip generating their adjoints (faster compiles).
wp.set_module_options({"enable_backward": False})


@wp.func
def axis_vector(code: int) -> wp.vec3:
    """0, 1, 2 -> unit x, y, z."""
    if code == 0:
        return wp.vec3(1.0, 0.0, 0.0)
    if code == 1:
        return wp.vec3(0.0, 1.0, 0.0)
    return wp.vec3(0.0, 0.0, 1.0)


@wp.func
def world_stream(seed: int, world: int, episode: int) -> wp.uint32:
    """A random stream that depends only on (seed, world, episode): world 0 ignores how many worlds exist."""
    s = wp.rand_init(seed, world)
    return wp.rand_init(wp.int32(wp.randi(s)), episode)


@wp.kernel
def reset_reach_episodes(
    done: wp.array[wp.int32],
    seed: int,
    first_world: int,
    axes: wp.array[wp.int32],
    link_length: float,
    goal_low: float,
    goal_high: float,
    init_low: float,
    init_high: float,
    near_fraction: float,
    near_radius: float,
    carried: int,
    carrier_low: float,
    carrier_high: float,
    motion_amp: float,
    motion_f_low: float,
    motion_f_high: float,
    joint_X_p: wp.array[wp.transform],
    episode: wp.array[wp.int32],
    joint_q: wp.array[float],
    joint_qd: wp.array[float],
    command: wp.array[float],
    joint_target: wp.array[float],
    goal_in_base: wp.array2d[wp.vec3],
    goal_world: wp.array[wp.vec3],
    action: wp.array[float],
    prev_action: wp.array[float],
    carrier_wave: wp.array[wp.vec4],
):
    """done [W] -> for each done world (world first_world + its index in the goal streams of seed): episode += 1,
    start pose q ~ U[init_low, init_high]^D at rest, and a
    goal at the chain's tip for joint angles ~ U[goal_low, goal_high]^D (D = len(axes), the world's whole
    chain): goal_in_base [W, 1] in the mount frame, goal_world [W] (mount = joint_X_p of the world's root).
    With probability near_fraction the goal is redrawn (up to 16 times) until it lies within near_radius of
    the reaching fold's base: a curriculum for the folded-back goals that uniform angles rarely produce.

    carried > 0: the first ``carried`` joints are a carrier under the reaching fold. They start at angles
    ~ U[carrier_low, carrier_high] (a second stream seeded by one draw of the world's, so carried = 0 draws as before),
    the goal is drawn for the remaining joints from that start, and carrier_wave [W*carried] gets each carrier
    joint's (start angle, amplitude ~ U[-motion_amp, motion_amp], frequency ~ U[motion_f_low, motion_f_high]
    Hz, phase ~ U[0, 2 pi)) for the env's scripted base motion."""
    env = wp.tid()
    if done[env] == 0:
        return
    k = axes.shape[0]
    ep = episode[env] + 1
    episode[env] = ep
    rng = world_stream(seed, first_world + env, ep)
    step = wp.transform(wp.vec3(link_length, 0.0, 0.0), wp.quat_identity())
    tries = int(1)
    if near_fraction > 0.0:
        if wp.randf(rng) < near_fraction:
            tries = 16
    # The carrier's start pose and motion, and the reaching fold's base at that pose (the mount if none).
    base = wp.transform_identity()
    if carried > 0:
        # Seeded from the world's stream (one draw), not from seed + constant: ProcessVecEnv's workers take
        # seed + multiples of a stride, so a constant offset would give one worker another's goal draws.
        crng = wp.rand_init(wp.int32(wp.randi(rng)))
        for j in range(carried):
            qc = wp.randf(crng, carrier_low, carrier_high)
            amp = wp.randf(crng, -motion_amp, motion_amp)
            freq = wp.randf(crng, motion_f_low, motion_f_high)
            phase = wp.randf(crng, 0.0, 2.0 * wp.pi)
            carrier_wave[env * carried + j] = wp.vec4(qc, amp, freq, phase)
            base = base * wp.transform(wp.vec3(0.0), wp.quat_from_axis_angle(axis_vector(axes[j]), qc)) * step
    goal = wp.vec3(0.0)
    for t in range(tries):
        T = base
        for j in range(carried, k):
            qg = wp.randf(rng, goal_low, goal_high)
            T = T * wp.transform(wp.vec3(0.0), wp.quat_from_axis_angle(axis_vector(axes[j]), qg)) * step
        goal = wp.transform_get_translation(T)
        if wp.length(goal - wp.transform_get_translation(base)) < near_radius:
            break
    goal_in_base[env, 0] = goal
    goal_world[env] = wp.transform_point(joint_X_p[env * k], goal)
    for j in range(k):
        i = env * k + j
        if j < carried:
            q = carrier_wave[env * carried + j][0]
        else:
            q = wp.randf(rng, init_low, init_high)
        joint_q[i] = q
        joint_qd[i] = 0.0
        command[i] = q
        joint_target[i] = q
        action[i] = 0.0
        prev_action[i] = 0.0


_NO_CARRIER: dict[str, wp.array] = {}  # the unused carrier_wave input of resets without a carrier, per device


def launch_reset_reach_episodes(
    *,
    done: wp.array,
    seed: int,
    first_world: int = 0,
    axes: wp.array,
    link_length: float,
    goal_range: tuple[float, float],
    init_range: tuple[float, float],
    joint_X_p: wp.array,
    near: tuple[float, float] = (0.0, 0.0),
    carrier: tuple[int, float, float] = (0, 0.0, 0.0),
    motion: tuple[float, float, float] = (0.0, 0.0, 0.0),
    episode: wp.array,
    joint_q: wp.array,
    joint_qd: wp.array,
    command: wp.array,
    joint_target: wp.array,
    goal_in_base: wp.array2d,
    goal_world: wp.array,
    action: wp.array,
    prev_action: wp.array,
    carrier_wave: wp.array | None = None,
    device=None,
) -> None:
    """Start a new episode in every world whose ``done`` flag is set (one serial chain of len(axes) per world);
    ``near`` = (fraction, radius [m]) of the near-goal curriculum; ``carrier`` = (joints, low, high [rad]) of a
    carrier under the reaching fold and ``motion`` = (amplitude [rad], lowest and highest frequency [Hz]) of its
    scripted motion, written to ``carrier_wave`` [W*joints] vec4 (needed when joints > 0). ``first_world``: the
    index of world 0 in the goal streams of ``seed`` (a slice of a larger batch draws that batch's goals)."""
    device = device or joint_q.device
    if carrier[0] and carrier_wave is not None and carrier_wave.shape[0] < done.shape[0] * carrier[0]:
        raise ValueError(f"launch_reset_reach_episodes: carrier_wave has {carrier_wave.shape[0]} rows, allowed: at "
                         f"least worlds * carrier joints = {done.shape[0] * carrier[0]}")
    if carrier_wave is None:
        if carrier[0]:
            raise ValueError("launch_reset_reach_episodes: carrier joints > 0 need a carrier_wave array")
        key = str(device)
        if key not in _NO_CARRIER:  # allocated once per device, not on every reset
            _NO_CARRIER[key] = wp.zeros(1, dtype=wp.vec4, device=device)
        carrier_wave = _NO_CARRIER[key]
    wp.launch(
        reset_reach_episodes,
        dim=done.shape[0],
        inputs=[done, seed, first_world, axes, link_length, *goal_range, *init_range, *near, *carrier, *motion,
                joint_X_p],
        outputs=[episode, joint_q, joint_qd, command, joint_target, goal_in_base, goal_world, action, prev_action,
                 carrier_wave],
        device=device,
    )
