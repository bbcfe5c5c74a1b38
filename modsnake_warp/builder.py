"""Build the Newton articulation of a :class:`~modsnake_warp.spec.SnakeSpec`, replicated over worlds."""

from __future__ import annotations

import math
import os

import newton
import warp as wp

from .spec import SnakeSpec
from .validate import ConfigError

GRAVITY = 9.81  # [m/s^2], along world -z
_AXIS_VEC = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


def mount_transform(spec: SnakeSpec) -> wp.transform:
    """The grounded mount (the base frame of fold 0) in world coordinates."""
    p = spec.base_pose
    return wp.transform(wp.vec3(p[0], p[1], p[2]), wp.quat(p[3], p[4], p[5], p[6]))


def snake_builder(spec: SnakeSpec) -> newton.ModelBuilder:
    """A ModelBuilder holding one snake: ``n * k`` capsule links in one articulation.

    Link ``j``'s body frame sits on joint ``j``; the link extends ``link_length`` along its +x; joint ``j > 0``
    is placed at ``(link_length, 0, 0)`` in link ``j - 1``'s frame, joint 0 at the mount.
    """
    b = newton.ModelBuilder(gravity=(0.0, 0.0, -GRAVITY if spec.gravity else 0.0))
    L, r = spec.link_length, spec.link_radius
    # Links never touch anything in this task; no collision keeps both solvers on the articulation alone.
    cfg = newton.ModelBuilder.ShapeConfig(
        density=spec.link_density, has_shape_collision=False, has_particle_collision=False
    )
    along_x = wp.quat_from_axis_angle(wp.vec3(0.0, 1.0, 0.0), 0.5 * math.pi)  # capsule's z onto link's x
    joints = []
    parent = -1
    gains = spec.joint_gains()
    for j in range(spec.dof):
        link = b.add_link(label=f"fold{j // spec.k}_link{j % spec.k}")
        b.add_shape_capsule(
            link, xform=wp.transform(wp.vec3(0.5 * L, 0.0, 0.0), along_x), radius=r, half_height=0.5 * L, cfg=cfg
        )
        parent_xf = mount_transform(spec) if parent < 0 else wp.transform(wp.vec3(L, 0.0, 0.0), wp.quat_identity())
        joints.append(
            b.add_joint_revolute(
                parent=parent,
                child=link,
                parent_xform=parent_xf,
                child_xform=wp.transform_identity(),
                axis=wp.vec3(*_AXIS_VEC[spec.axis_of(j % spec.k)]),
                limit_lower=spec.limit_lower,
                limit_upper=spec.limit_upper,
                target_ke=gains[j][0],
                target_kd=gains[j][1],
                limit_ke=spec.limit_ke,
                limit_kd=spec.limit_kd,
                armature=gains[j][2],
                actuator_mode=newton.JointTargetMode.POSITION,
                label=f"fold{j // spec.k}_joint{j % spec.k}",
            )
        )
        parent = link
    b.add_articulation(joints, label="snake")
    return b


def build_model(spec: SnakeSpec, num_worlds: int = 1, device: str = "cpu", asset: str | None = None) -> newton.Model:
    """Finalize ``num_worlds`` independent copies of the snake (one world each, all at the origin) on ``device``.

    The snake comes from :func:`snake_builder`, or from the USD file ``asset`` when given
    (see :func:`build_model_from_usd`).
    """
    if asset is not None:
        return build_model_from_usd(spec, asset, num_worlds, device)
    _check_num_worlds(num_worlds)
    scene = newton.ModelBuilder(gravity=(0.0, 0.0, -GRAVITY if spec.gravity else 0.0))
    scene.replicate(snake_builder(spec), copy_count=num_worlds)
    return scene.finalize(device=device)


def _check_num_worlds(num_worlds) -> None:
    if isinstance(num_worlds, bool) or not isinstance(num_worlds, int) or num_worlds < 1:
        raise ConfigError(f"num_worlds: got {num_worlds!r}, allowed: an integer >= 1")


def usd_snake_builder(spec: SnakeSpec, path: str) -> newton.ModelBuilder:
    """A ModelBuilder holding one snake loaded from the USD asset at ``path`` (``modsnake export-asset``).

    The asset's links keep their capsules but lose shape collision, as in :func:`snake_builder`: nothing in
    the task touches, and the procedural and the loaded model are then the same. Raises ConfigError when the
    file is missing or its snake (recorded in the asset, or counted) does not have ``spec``'s folds and joints.
    """
    from .validate import ConfigError

    if not os.path.isfile(path):
        raise ConfigError(f"asset: {path} does not exist, allowed: a USD file written by 'modsnake export-asset'")
    from .usd.asset import read_asset_spec

    recorded = read_asset_spec(path)
    if recorded is not None:
        for name in ("n", "k", "link_length", "link_radius", "link_density", "axis_pattern", "limit_lower",
                     "limit_upper", "target_ke", "target_kd", "gain_profile", "limit_ke", "limit_kd", "armature", "base_pose"):
            if getattr(recorded, name) != getattr(spec, name):
                raise ConfigError(
                    f"asset {path}: SnakeSpec.{name} is {getattr(spec, name)!r} here but {getattr(recorded, name)!r} "
                    "in the asset; allowed: an asset written for this spec (modsnake export-asset)"
                )
    b = newton.ModelBuilder(gravity=(0.0, 0.0, -GRAVITY if spec.gravity else 0.0))
    b.add_usd(path, enable_self_collisions=False)
    if b.body_count != spec.dof or b.joint_count != spec.dof:
        raise ConfigError(
            f"asset {path}: {b.body_count} bodies and {b.joint_count} joints, allowed: {spec.dof} of each "
            f"(n={spec.n} folds x k={spec.k} joints)"
        )
    no_collision = ~(int(newton.ShapeFlags.COLLIDE_SHAPES) | int(newton.ShapeFlags.COLLIDE_PARTICLES))
    b.shape_flags = [int(f) & no_collision for f in b.shape_flags]
    return b


def build_model_from_usd(spec: SnakeSpec, path: str, num_worlds: int = 1, device: str = "cpu") -> newton.Model:
    """Like :func:`build_model`, with the snake loaded from the USD asset at ``path`` (``ModelBuilder.add_usd``)."""
    _check_num_worlds(num_worlds)
    scene = newton.ModelBuilder(gravity=(0.0, 0.0, -GRAVITY if spec.gravity else 0.0))
    scene.replicate(usd_snake_builder(spec, path), copy_count=num_worlds)
    return scene.finalize(device=device)
