"""Write a recorded rollout as a time-sampled USD stage. Arrays in, file out: no physics, no Newton.

Stage layout (``/rollout`` is the default prim; one time code per control step, time code 0 = the state
before the first step)::

    /rollout                    Xform (kind "assembly"), customData: spec, control rate, whatever the caller adds
        env_{e}                 Xform, static translate (e * spacing, 0, 0): environments side by side
            fold{i}_link{j}     Xform, time-sampled translate + orient = the link frame in the sim's world
                capsule         Capsule along +x, coloured by fold
            goal                Sphere, time-sampled translate = the goal in the sim's world

So a link's world transform at time code t is ``env offset * body pose at step t``.
Stage metadata: ``metersPerUnit = 1``, ``upAxis = Z``, ``timeCodesPerSecond = framesPerSecond =`` the control
rate, ``startTimeCode = 0``, ``endTimeCode = T - 1``.
"""

# pyright: reportAttributeAccessIssue=false
# (pxr (usd-core) ships compiled modules without type stubs: every attribute of theirs reads as unknown)

from __future__ import annotations

import json

import numpy as np

from ..spec import SnakeSpec
from ..validate import ConfigError
from . import check_out_path, save_stage_atomically
from .asset import fold_color, link_name

GOAL_COLOR = (0.90, 0.10, 0.10)
GOAL_RADIUS = 0.015  # [m]


def default_spacing(spec: SnakeSpec) -> float:
    """Distance between neighbouring environments [m]: two full reaches and a gap, so arms never overlap."""
    return round(2.0 * spec.dof * spec.link_length + 0.3, 3)


def _check_arrays(link_poses, goals, spec: SnakeSpec, control_hz) -> tuple[np.ndarray, np.ndarray]:
    poses = np.asarray(link_poses, dtype=np.float64)
    goal = np.asarray(goals, dtype=np.float64)
    if poses.ndim != 4 or poses.shape[2] != spec.dof or poses.shape[3] != 7 or poses.shape[0] < 1 or poses.shape[1] < 1:
        raise ConfigError(
            f"rollout: link poses have shape {poses.shape}, allowed: [T >= 1, E >= 1, {spec.dof}, 7] "
            "(px py pz qx qy qz qw per link)"
        )
    if goal.shape != poses.shape[:2] + (3,):
        raise ConfigError(f"rollout: goals have shape {goal.shape}, allowed: {poses.shape[:2] + (3,)} ([T, E, 3])")
    if not (np.isfinite(poses).all() and np.isfinite(goal).all()):
        raise ConfigError("rollout: link poses or goals contain NaN/inf, allowed: finite values (did the sim blow up?)")
    if isinstance(control_hz, bool) or not isinstance(control_hz, (int, float)) or not control_hz > 0:
        raise ConfigError(f"rollout: control_hz is {control_hz!r}, allowed: > 0")
    return poses, goal


def build_rollout_stage(link_poses, goals, spec: SnakeSpec, control_hz: float, *, spacing: float | None = None,
                        metadata: dict | None = None):
    """An in-memory ``Usd.Stage`` of a rollout.

    Args:
        link_poses: [T, E, D, 7] link frames (px py pz qx qy qz qw) in each env's sim world, D = ``spec.dof``;
            index t is time code t (t = 0 before the first control step).
        goals: [T, E, 3] goal positions in each env's sim world [m].
        spec: the simulated snake (its link sizes and fold count shape and colour the prims).
        control_hz: the control rate: time codes and frames per second [Hz].
        spacing: distance between neighbouring envs along world x [m]; default :func:`default_spacing`.
        metadata: JSON-able extra facts stored in the root prim's customData under ``modsnake:rollout``.
    """
    from pxr import Gf, Usd, UsdGeom, Vt

    poses, goal = _check_arrays(link_poses, goals, spec, control_hz)
    T, E, D, _ = poses.shape
    spacing = default_spacing(spec) if spacing is None else float(spacing)

    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetTimeCodesPerSecond(float(control_hz))
    stage.SetFramesPerSecond(float(control_hz))
    stage.SetStartTimeCode(0.0)
    stage.SetEndTimeCode(float(T - 1))
    root = UsdGeom.Xform.Define(stage, "/rollout")
    stage.SetDefaultPrim(root.GetPrim())
    Usd.ModelAPI(root.GetPrim()).SetKind("assembly")
    info = {"spec": spec.to_dict(), "control_hz": float(control_hz), "steps": T - 1, "envs": E, "spacing_m": spacing}
    info.update(metadata or {})
    root.GetPrim().SetCustomDataByKey("modsnake:rollout", json.dumps(info, sort_keys=True))

    L, r = spec.link_length, spec.link_radius
    times = [Usd.TimeCode(float(t)) for t in range(T)]
    for e in range(E):
        env = UsdGeom.Xform.Define(stage, f"/rollout/env_{e}")
        Usd.ModelAPI(env.GetPrim()).SetKind("group")
        env.AddTranslateOp().Set(Gf.Vec3d(e * spacing, 0.0, 0.0))
        for j in range(D):
            link = UsdGeom.Xform.Define(stage, env.GetPath().AppendChild(link_name(spec, j)))
            translate = link.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble).GetAttr()
            orient = link.AddOrientOp(UsdGeom.XformOp.PrecisionFloat).GetAttr()
            p = poses[:, e, j]
            for t in range(T):
                translate.Set(Gf.Vec3d(*p[t, :3]), times[t])
                orient.Set(Gf.Quatf(float(p[t, 6]), float(p[t, 3]), float(p[t, 4]), float(p[t, 5])), times[t])
            cap = UsdGeom.Capsule.Define(stage, link.GetPath().AppendChild("capsule"))
            cap.CreateAxisAttr(UsdGeom.Tokens.x)
            cap.CreateHeightAttr(L)
            cap.CreateRadiusAttr(r)
            cap.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(-0.5 * L - r, -r, -r), Gf.Vec3f(0.5 * L + r, r, r)]))
            cap.AddTranslateOp().Set(Gf.Vec3d(0.5 * L, 0.0, 0.0))
            cap.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(*fold_color(j // spec.k))]))
        sphere = UsdGeom.Sphere.Define(stage, env.GetPath().AppendChild("goal"))
        sphere.CreateRadiusAttr(GOAL_RADIUS)
        sphere.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(-GOAL_RADIUS), Gf.Vec3f(GOAL_RADIUS)]))
        sphere.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(*GOAL_COLOR)]))
        goal_attr = sphere.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble).GetAttr()
        for t in range(T):
            goal_attr.Set(Gf.Vec3d(*goal[t, e]), times[t])
    return stage


def write_rollout(out: str, link_poses, goals, spec: SnakeSpec, control_hz: float, *, spacing: float | None = None,
                  metadata: dict | None = None, flag: str = "--out") -> str:
    """Write a rollout stage (see :func:`build_rollout_stage`) to ``out`` (.usda / .usdc / .usd).

    The path is checked before anything is built and the file is written to a temp file, then renamed: an
    error leaves nothing behind. Returns the absolute path.
    """
    path = check_out_path(flag, out)
    stage = build_rollout_stage(link_poses, goals, spec, control_hz, spacing=spacing, metadata=metadata)
    save_stage_atomically(stage, path, flag)
    return path
