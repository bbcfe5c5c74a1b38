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
    axes: wp.array[wp.int32],
    link_length: float,
    goal_low: float,
    goal_high: float,
    init_low: float,
    init_high: float,
    near_fraction: float,
    near_radius: float,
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
):
    """done [W] -> for each done world: episode += 1, start pose q ~ U[init_low, init_high]^D at rest, and a
    goal at the chain's tip for joint angles ~ U[goal_low, goal_high]^D (D = len(axes), the world's whole
    chain): goal_in_base [W, 1] in the mount frame, goal_world [W] (mount = joint_X_p of the world's root).
    With probability near_fraction the goal is redrawn (up to 16 times) until it lies within near_radius of
    the mount: a curriculum for the folded-back goals that uniform angles rarely produce."""
    env = wp.tid()
    if done[env] == 0:
        return
    k = axes.shape[0]
    ep = episode[env] + 1
    episode[env] = ep
    rng = world_stream(seed, env, ep)
    step = wp.transform(wp.vec3(link_length, 0.0, 0.0), wp.quat_identity())
    tries = int(1)
    if near_fraction > 0.0:
        if wp.randf(rng) < near_fraction:
            tries = 16
    goal = wp.vec3(0.0)
    for t in range(tries):
        T = wp.transform_identity()
        for j in range(k):
            qg = wp.randf(rng, goal_low, goal_high)
            T = T * wp.transform(wp.vec3(0.0), wp.quat_from_axis_angle(axis_vector(axes[j]), qg)) * step
        goal = wp.transform_get_translation(T)
        if wp.length(goal) < near_radius:
            break
    goal_in_base[env, 0] = goal
    goal_world[env] = wp.transform_point(joint_X_p[env * k], goal)
    for j in range(k):
        q = wp.randf(rng, init_low, init_high)
        i = env * k + j
        joint_q[i] = q
        joint_qd[i] = 0.0
        command[i] = q
        joint_target[i] = q
        action[i] = 0.0
        prev_action[i] = 0.0


def launch_reset_reach_episodes(
    *,
    done: wp.array,
    seed: int,
    axes: wp.array,
    link_length: float,
    goal_range: tuple[float, float],
    init_range: tuple[float, float],
    joint_X_p: wp.array,
    near: tuple[float, float] = (0.0, 0.0),
    episode: wp.array,
    joint_q: wp.array,
    joint_qd: wp.array,
    command: wp.array,
    joint_target: wp.array,
    goal_in_base: wp.array2d,
    goal_world: wp.array,
    action: wp.array,
    prev_action: wp.array,
    device=None,
) -> None:
    """Start a new episode in every world whose ``done`` flag is set (one serial chain of len(axes) per world);
    ``near`` = (fraction, radius [m]) of the near-goal curriculum."""
    wp.launch(
        reset_reach_episodes,
        dim=done.shape[0],
        inputs=[done, seed, axes, link_length, *goal_range, *init_range, *near, joint_X_p],
        outputs=[episode, joint_q, joint_qd, command, joint_target, goal_in_base, goal_world, action, prev_action],
        device=device or joint_q.device,
    )
