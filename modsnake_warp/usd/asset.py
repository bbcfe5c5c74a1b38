"""Write a :class:`~modsnake_warp.spec.SnakeSpec` as a UsdPhysics articulation asset.

Layout of the asset (``/snake`` is the default prim)::

    /snake                      Xform, PhysicsArticulationRootAPI + NewtonArticulationRootAPI (self collision off)
        fold{i}_link{j}         Xform, PhysicsRigidBodyAPI + PhysicsMassAPI; pose at q = 0
            collision           Capsule along +x from the joint to the next joint, PhysicsCollisionAPI
        joints/fold{i}_joint{j} PhysicsRevoluteJoint, limits, angular PhysicsDriveAPI, NewtonJointAPI

It mirrors :func:`modsnake_warp.builder.snake_builder` one to one: link ``j``'s frame sits on joint ``j``, its
capsule extends ``link_length`` along +x, joint ``j > 0`` is at ``(link_length, 0, 0)`` of link ``j - 1``, and
joint 0 is at the spec's mount (``base_pose``) in world. UsdPhysics states angles in degrees, so limits,
drive gains and limit gains are converted; armature, masses and inertias are SI. Mass, centre of mass and
inertia are authored explicitly (the values Newton computes for a solid capsule), so any consumer gets the
same bodies, and the spec itself rides along as ``customData["modsnake:spec"]`` (JSON).

Gravity and solver settings are simulation choices, not part of the asset: there is no PhysicsScene.
"""

# pyright: reportAttributeAccessIssue=false
# (pxr (usd-core) ships compiled modules without type stubs: every attribute of theirs reads as unknown)

from __future__ import annotations

import json
import math

from ..spec import SnakeSpec
from . import check_out_path, save_stage_atomically

RAD2DEG = 180.0 / math.pi
#: Drive torque limit [N m]: Newton's ModelBuilder default, which the procedural builder uses too.
EFFORT_LIMIT = 1.0e6
#: One display colour per fold, cycled (linear RGB).
FOLD_COLORS = ((0.10, 0.45, 0.85), (0.90, 0.45, 0.10), (0.20, 0.70, 0.30), (0.75, 0.20, 0.60),
               (0.85, 0.75, 0.10), (0.15, 0.70, 0.75))


def fold_color(i: int) -> tuple[float, float, float]:
    """The display colour of fold ``i``."""
    return FOLD_COLORS[i % len(FOLD_COLORS)]


def link_name(spec: SnakeSpec, j: int) -> str:
    """Prim name of link ``j`` (0 .. n*k-1), the same label the procedural builder uses."""
    return f"fold{j // spec.k}_link{j % spec.k}"


def joint_name(spec: SnakeSpec, j: int) -> str:
    """Prim name of joint ``j`` (0 .. n*k-1)."""
    return f"fold{j // spec.k}_joint{j % spec.k}"


def capsule_mass_properties(spec: SnakeSpec) -> tuple[float, tuple, tuple]:
    """Mass [kg], centre of mass in the link frame [m] and principal inertia about it (x, y, z) [kg m^2]
    of one solid capsule link; the formula Newton uses for capsule shapes (cylinder plus two half-spheres)."""
    r, h = spec.link_radius, spec.link_length
    ms = spec.link_density * 4.0 / 3.0 * math.pi * r**3
    mc = spec.link_density * math.pi * r * r * h
    bend = mc * (0.25 * r * r + h * h / 12.0) + ms * (0.4 * r * r + 0.375 * r * h + 0.25 * h * h)
    roll = (0.5 * mc + 0.4 * ms) * r * r
    return ms + mc, (0.5 * h, 0.0, 0.0), (roll, bend, bend)


def _quat(q7):
    from pxr import Gf

    return Gf.Quatf(float(q7[6]), Gf.Vec3f(float(q7[3]), float(q7[4]), float(q7[5])))


def _rest_pose(spec: SnakeSpec, j: int):
    """World position and rotation of link ``j`` at q = 0: the mount, then ``j`` links straight along +x."""
    from pxr import Gf

    p = spec.base_pose
    rot = Gf.Rotation(Gf.Quatd(p[6], Gf.Vec3d(p[3], p[4], p[5])))
    pos = Gf.Vec3d(p[0], p[1], p[2]) + rot.TransformDir(Gf.Vec3d(j * spec.link_length, 0.0, 0.0))
    pos = Gf.Vec3d(*(0.0 if abs(c) < 1e-12 else c for c in pos))  # no 2e-17 round-off in the file
    return pos, Gf.Quatd(p[6], Gf.Vec3d(p[3], p[4], p[5]))


def build_asset_stage(spec: SnakeSpec, root_name: str = "snake"):
    """An in-memory ``Usd.Stage`` holding the snake of ``spec`` as a physics articulation."""
    try:  # registers the Newton API schemas with USD where installed (newton[importers] brings it)
        import newton_usd_schemas  # noqa: F401
    except ImportError:
        pass
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdPhysics

    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdPhysics.SetStageKilogramsPerUnit(stage, 1.0)
    root = UsdGeom.Xform.Define(stage, f"/{root_name}")
    stage.SetDefaultPrim(root.GetPrim())
    Usd.ModelAPI(root.GetPrim()).SetKind("component")
    root.GetPrim().SetCustomDataByKey("modsnake:spec", json.dumps(spec.to_dict(), sort_keys=True))
    root.GetPrim().SetDocumentation(
        f"modsnake_warp snake: {spec.n} folds x {spec.k} revolute joints, capsule links along +x"
    )
    UsdPhysics.ArticulationRootAPI.Apply(root.GetPrim())
    root.GetPrim().AddAppliedSchema("NewtonArticulationRootAPI")
    # The task never lets links touch anything (the procedural builder has no collision either).
    root.GetPrim().CreateAttribute("newton:selfCollisionEnabled", Sdf.ValueTypeNames.Bool, custom=False).Set(False)

    mass, com, inertia = capsule_mass_properties(spec)
    L, r = spec.link_length, spec.link_radius
    links = []
    for j in range(spec.dof):
        link = UsdGeom.Xform.Define(stage, f"/{root_name}/{link_name(spec, j)}")
        pos, rot = _rest_pose(spec, j)
        link.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble).Set(pos)
        link.AddOrientOp(UsdGeom.XformOp.PrecisionDouble).Set(rot)
        prim = link.GetPrim()
        UsdPhysics.RigidBodyAPI.Apply(prim)
        m = UsdPhysics.MassAPI.Apply(prim)
        m.CreateMassAttr(mass)
        m.CreateCenterOfMassAttr(Gf.Vec3f(*com))
        m.CreateDiagonalInertiaAttr(Gf.Vec3f(*inertia))
        m.CreatePrincipalAxesAttr(Gf.Quatf(1.0, 0.0, 0.0, 0.0))

        cap = UsdGeom.Capsule.Define(stage, prim.GetPath().AppendChild("collision"))
        cap.CreateAxisAttr(UsdGeom.Tokens.x)
        cap.CreateHeightAttr(L)  # the cylinder between the two half-spheres
        cap.CreateRadiusAttr(r)
        cap.CreateExtentAttr([Gf.Vec3f(-0.5 * L - r, -r, -r), Gf.Vec3f(0.5 * L + r, r, r)])
        cap.AddTranslateOp().Set(Gf.Vec3d(0.5 * L, 0.0, 0.0))
        cap.CreateDisplayColorAttr([Gf.Vec3f(*fold_color(j // spec.k))])
        UsdPhysics.CollisionAPI.Apply(cap.GetPrim())
        links.append(prim)

    UsdGeom.Scope.Define(stage, f"/{root_name}/joints")
    axis_token = {"x": UsdPhysics.Tokens.x, "y": UsdPhysics.Tokens.y, "z": UsdPhysics.Tokens.z}
    gains = spec.joint_gains()  # per joint (the inertia profile scales them)
    for j in range(spec.dof):
        joint = UsdPhysics.RevoluteJoint.Define(stage, f"/{root_name}/joints/{joint_name(spec, j)}")
        if j == 0:  # body0 unset = the world: joint 0 is grounded at the mount
            p = spec.base_pose
            joint.CreateLocalPos0Attr(Gf.Vec3f(float(p[0]), float(p[1]), float(p[2])))
            joint.CreateLocalRot0Attr(_quat(p))
        else:
            joint.CreateBody0Rel().SetTargets([links[j - 1].GetPath()])
            joint.CreateLocalPos0Attr(Gf.Vec3f(L, 0.0, 0.0))
            joint.CreateLocalRot0Attr(Gf.Quatf(1.0, 0.0, 0.0, 0.0))
        joint.CreateBody1Rel().SetTargets([links[j].GetPath()])
        joint.CreateLocalPos1Attr(Gf.Vec3f(0.0, 0.0, 0.0))
        joint.CreateLocalRot1Attr(Gf.Quatf(1.0, 0.0, 0.0, 0.0))
        joint.CreateAxisAttr(axis_token[spec.axis_of(j % spec.k)])
        joint.CreateLowerLimitAttr(spec.limit_lower * RAD2DEG)
        joint.CreateUpperLimitAttr(spec.limit_upper * RAD2DEG)
        drive = UsdPhysics.DriveAPI.Apply(joint.GetPrim(), UsdPhysics.Tokens.angular)
        drive.CreateTypeAttr(UsdPhysics.Tokens.force)
        drive.CreateTargetPositionAttr(0.0)
        ke, kd, armature = gains[j]
        drive.CreateStiffnessAttr(ke / RAD2DEG)  # [N m / deg]
        drive.CreateDampingAttr(kd / RAD2DEG)  # [N m s / deg]
        drive.CreateMaxForceAttr(EFFORT_LIMIT)  # [N m]; unauthored reads as unlimited
        jp = joint.GetPrim()
        jp.AddAppliedSchema("NewtonJointAPI")
        # NewtonJointAPI attributes (schema-defined, hence not custom); angular gains per degree.
        for name, value in (("newton:armature", armature),  # [kg m^2]
                            ("newton:limitStiffness", spec.limit_ke / RAD2DEG),  # [N m / deg]
                            ("newton:limitDamping", spec.limit_kd / RAD2DEG)):  # [N m s / deg]
            jp.CreateAttribute(name, Sdf.ValueTypeNames.Float, custom=False).Set(value)
    return stage


def write_asset(spec: SnakeSpec, out: str, flag: str = "--out") -> str:
    """Write the asset of ``spec`` to ``out`` (.usda / .usdc / .usd) atomically; returns the absolute path."""
    path = check_out_path(flag, out)
    save_stage_atomically(build_asset_stage(spec), path, flag)
    return path


def read_asset_spec(path: str) -> SnakeSpec | None:
    """The SnakeSpec recorded in an asset written by :func:`write_asset`, or None if it has none."""
    from pxr import Usd

    stage = Usd.Stage.Open(path)
    prim = stage.GetDefaultPrim() if stage else None
    raw = prim.GetCustomDataByKey("modsnake:spec") if prim else None
    return SnakeSpec.from_dict(json.loads(raw)) if raw else None
