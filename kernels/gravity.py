"""Gravity compensation: the joint torques that cancel the weight of the links beyond each joint.

A real arm's controller adds these feed-forward torques to its PD drive; without them a 12-link arm under
ke = 200 N m/rad sags ~0.04 rad at the base (measured), far more than the tracking a reach task needs.
"""

from __future__ import annotations

import warp as wp

# Nothing differentiates through these kernels: skip generating their adjoints (faster compiles).
wp.set_module_options({"enable_backward": False})


@wp.kernel
def compensate_gravity(
    body_q: wp.array[wp.transform],
    body_com: wp.array[wp.vec3],
    body_mass: wp.array[float],
    joint_axis: wp.array[wp.vec3],
    gravity: wp.vec3,
    links_per_world: int,
    joint_f: wp.array[float],
):
    """body_q [W*D] world link frames, body_com [W*D] link frame, joint_axis [W*D] link frame -> joint_f [W*D] N m."""
    env, j = wp.tid()
    first = env * links_per_world
    X = body_q[first + j]
    pivot = wp.transform_get_translation(X)
    axis = wp.transform_vector(X, joint_axis[first + j])
    tau = float(0.0)
    for link in range(j, links_per_world):
        com = wp.transform_point(body_q[first + link], body_com[first + link])
        tau += wp.dot(axis, wp.cross(com - pivot, body_mass[first + link] * gravity))
    joint_f[first + j] = -tau


def launch_compensate_gravity(
    *,
    body_q: wp.array,
    body_com: wp.array,
    body_mass: wp.array,
    joint_axis: wp.array,
    gravity: tuple[float, float, float],
    num_worlds: int,
    links_per_world: int,
    joint_f: wp.array,
    device=None,
) -> None:
    """Write into ``joint_f`` [W*D] the torques that hold every link's weight (one serial chain per world)."""
    wp.launch(
        compensate_gravity,
        dim=(num_worlds, links_per_world),
        inputs=[body_q, body_com, body_mass, joint_axis, wp.vec3(*gravity), links_per_world],
        outputs=[joint_f],
        device=device or joint_f.device,
    )
