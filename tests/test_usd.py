"""USD: the physics asset (written, checked in, loaded back by Newton) and rollout export (checked, read back).

CPU only: the rollouts are a few control steps of a handful of worlds.
"""

# pyright: reportAttributeAccessIssue=false
# (pxr (usd-core) ships compiled modules without type stubs: every attribute of theirs reads as unknown)

from __future__ import annotations

import argparse
import json
import math
import os
import re
import subprocess
import sys

import numpy as np
import pytest
import torch
from pxr import Usd, UsdGeom
from reference import chain_frames, link_mass, quat_to_matrix

from modsnake_warp.envs.config import ReachConfig
from modsnake_warp.spec import SnakeSpec
from modsnake_warp.usd import DEFAULT_ASSET, check_compliance
from modsnake_warp.usd.asset import build_asset_stage, write_asset
from modsnake_warp.usd.rollout import build_rollout_stage, write_rollout
from modsnake_warp.validate import ConfigError

# The fake policies are TorchScript, as `modsnake train` writes them; torch 2.13 calls that deprecated.
pytestmark = pytest.mark.filterwarnings("ignore:`torch.jit:DeprecationWarning")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _odd_spec() -> SnakeSpec:
    """A snake unlike the default: 3 folds of 4, all three axes, other sizes and gains, a tilted mount."""
    q = np.array([0.3, -0.2, 0.5, 0.8])
    q /= np.linalg.norm(q)
    return SnakeSpec(n=3, k=4, axis_pattern=("x", "y", "z"), link_length=0.12, link_radius=0.015,
                     limit_lower=-1.2, limit_upper=1.3, target_ke=150.0, target_kd=6.0, limit_ke=800.0,
                     limit_kd=12.0, armature=0.02, base_pose=(0.1, -0.2, 0.3, *q.tolist()))


def _both_models(spec, path, worlds=2):
    from modsnake_warp.builder import build_model, build_model_from_usd

    return build_model(spec, worlds, "cpu"), build_model_from_usd(spec, path, worlds, "cpu")


# ---------------------------------------------------------------------------------------------- the asset
@pytest.mark.parametrize("spec", [SnakeSpec(), _odd_spec()], ids=["2x6", "3x4-odd"])
def test_asset_loads_back_with_the_procedural_joints_bodies_and_fk(spec, tmp_path):
    import newton

    path = write_asset(spec, str(tmp_path / "snake.usda"))
    assert check_compliance(path) == []
    proc, usd = _both_models(spec, path)
    assert usd.joint_count == proc.joint_count == 2 * spec.dof
    assert usd.body_count == proc.body_count == 2 * spec.dof
    assert usd.articulation_count == proc.articulation_count == 2

    def same(name, **tol):
        np.testing.assert_allclose(getattr(usd, name).numpy(), getattr(proc, name).numpy(), err_msg=name, **tol)

    for name in ("joint_type", "joint_parent", "joint_child", "joint_axis", "joint_target_mode", "joint_q_start",
                 "joint_qd_start", "shape_body", "shape_type", "shape_flags", "articulation_start", "joint_world",
                 "body_world"):
        same(name, atol=0)
    for name in ("joint_X_p", "joint_X_c", "joint_limit_lower", "joint_limit_upper", "body_com", "shape_transform",
                 "shape_scale"):
        same(name, atol=1e-6)
    for name in ("joint_target_ke", "joint_target_kd", "joint_limit_ke", "joint_limit_kd", "joint_armature",
                 "joint_friction", "joint_effort_limit", "joint_velocity_limit", "body_mass"):
        same(name, rtol=2e-6, atol=1e-12)
    # The procedural capsule is rotated onto +x in float32, which leaves ~1e-11 off the diagonal.
    same("body_inertia", rtol=2e-6, atol=1e-9)
    assert np.allclose(usd.body_mass.numpy(), link_mass(spec), rtol=1e-6)  # pyright: ignore[reportOptionalMemberAccess]

    # Random joint angles: both models' forward kinematics agree with each other and the NumPy chain.
    rng = np.random.default_rng(7)
    for _ in range(3):
        q = rng.uniform(spec.limit_lower, spec.limit_upper, size=(2, spec.dof)).astype(np.float32)
        poses = []
        for model in (proc, usd):
            state = model.state()
            model.joint_q.assign(q.ravel())  # pyright: ignore[reportOptionalMemberAccess]  (newton: Optional arrays)
            newton.eval_fk(model, model.joint_q, model.joint_qd, state)
            poses.append(state.body_q.numpy().reshape(2, spec.dof, 7))  # pyright: ignore[reportOptionalMemberAccess]
        np.testing.assert_allclose(poses[1][:, :, :3], poses[0][:, :, :3], atol=1e-5)
        for w in range(2):
            _, _, links = chain_frames(spec, q[w])
            for j, T in enumerate(links):
                np.testing.assert_allclose(poses[1][w, j, :3], T[:3, 3], atol=1e-5)
                np.testing.assert_allclose(quat_to_matrix(poses[1][w, j, 3:]), T[:3, :3], atol=1e-5)


def test_checked_in_asset_is_what_export_asset_writes(tmp_path):
    assert os.path.abspath(DEFAULT_ASSET) == os.path.join(ROOT, "assets", "usd", "snake_2x6.usda")
    fresh = write_asset(SnakeSpec(), str(tmp_path / "snake_2x6.usda"))
    with open(DEFAULT_ASSET) as a, open(fresh) as b:
        assert a.read() == b.read(), "assets/usd/snake_2x6.usda is stale: rerun modsnake export-asset"
    assert check_compliance(DEFAULT_ASSET) == []


def test_sim_steps_the_same_from_either_source():
    """A few control steps of Featherstone on the loaded asset track the procedural model."""
    from modsnake_warp import sim

    spec = SnakeSpec()
    a = sim.Sim(spec, 2, "cpu")
    b = sim.Sim(spec, 2, "cpu", asset=DEFAULT_ASSET)
    g = torch.Generator().manual_seed(0)
    q = (torch.rand(2, spec.dof, generator=g) * 2 - 1) * 1.2
    a.reset([0, 1], q)
    b.reset([0, 1], q)
    for _ in range(10):
        cmd = (torch.rand(2, spec.dof, generator=g) * 2 - 1) * 1.2
        a.step(cmd)
        b.step(cmd)
    assert torch.isfinite(b.body_q).all()
    assert (a.body_q - b.body_q).abs().max().item() < 1e-5


def test_asset_for_another_spec_is_refused():
    from modsnake_warp.builder import build_model_from_usd

    with pytest.raises(ConfigError, match="SnakeSpec.k"):
        build_model_from_usd(SnakeSpec(k=5), DEFAULT_ASSET)
    with pytest.raises(ConfigError, match="does not exist"):
        build_model_from_usd(SnakeSpec(), "/nonexistent/snake.usda")


def test_asset_records_its_spec_and_fold_colours():
    from modsnake_warp.usd.asset import read_asset_spec

    assert read_asset_spec(DEFAULT_ASSET) == SnakeSpec()
    stage = build_asset_stage(SnakeSpec())
    c0 = UsdGeom.Gprim(stage.GetPrimAtPath("/snake/fold0_link0/collision")).GetDisplayColorAttr().Get()[0]
    c1 = UsdGeom.Gprim(stage.GetPrimAtPath("/snake/fold1_link0/collision")).GetDisplayColorAttr().Get()[0]
    assert c0 != c1


# ---------------------------------------------------------------------------------------------- rollouts
def _policy_dir(path, spec: SnakeSpec, reach: ReachConfig, stage: str = "local", in_dim: int | None = None) -> str:
    """A policy directory as `modsnake train` writes it, with a small random TorchScript policy; a global one
    holds its frozen local policy in ``local/``."""
    from modsnake_warp.envs.config import ReuseConfig
    from modsnake_warp.kernels.observations import fold_obs_dim, global_obs_dim

    os.makedirs(path, exist_ok=True)
    config = {"stage": stage, "reach": reach.to_dict()}
    if stage == "local":
        spec, dims = spec.fold(), (fold_obs_dim(spec.k), spec.k)
    else:
        reuse = ReuseConfig()
        config["reuse"] = reuse.to_dict()
        P = reuse.theta_per_fold(spec.k)
        dims = (global_obs_dim(spec.n, spec.k, P), spec.n * P)
        _policy_dir(os.path.join(path, "local"), spec, reach)
    with open(os.path.join(path, "spec.json"), "w") as f:
        json.dump(spec.to_dict(), f)
    with open(os.path.join(path, "config.json"), "w") as f:
        json.dump(config, f)
    torch.manual_seed(1)
    net = torch.nn.Sequential(torch.nn.Linear(in_dim or dims[0], dims[1]), torch.nn.Tanh())
    torch.jit.script(net).save(os.path.join(path, "policy.pt"))
    return str(path)


def _world_matrix(prim, t) -> np.ndarray:
    """4x4 local-to-world of ``prim`` at time code ``t``, column-vector convention."""
    m = UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(Usd.TimeCode(t))
    return np.array(m, dtype=np.float64).T  # Gf stores row vectors (translation in the last row)


@pytest.mark.parametrize("stage", ["local", "global"])
def test_rollout_stage_replays_the_simulator(stage, tmp_path):
    """Each link prim's world transform at time code t is the sim's body pose after t control steps."""
    from modsnake_warp.policy_io import load_policy_dir
    from modsnake_warp.train.driver import make_env
    from modsnake_warp.usd.cli import export_policy_rollout

    spec = SnakeSpec()
    reach = ReachConfig(episode_s=0.2)  # 2 folds: 20 control steps: the rollout crosses a reset, so the goal moves
    pol_dir = _policy_dir(tmp_path / "pol", spec, reach, stage)
    E, seconds, seed = 2, 0.5, 5
    out = export_policy_rollout(pol_dir, E, seconds, str(tmp_path / "roll.usda"), "cpu", seed)
    steps = round(seconds * spec.control_hz)
    assert check_compliance(out) == []

    stage_ = Usd.Stage.Open(out)
    assert UsdGeom.GetStageMetersPerUnit(stage_) == 1.0
    assert UsdGeom.GetStageUpAxis(stage_) == UsdGeom.Tokens.z
    assert stage_.GetTimeCodesPerSecond() == stage_.GetFramesPerSecond() == spec.control_hz
    assert (stage_.GetStartTimeCode(), stage_.GetEndTimeCode()) == (0.0, float(steps))
    duration = (stage_.GetEndTimeCode() - stage_.GetStartTimeCode()) / stage_.GetTimeCodesPerSecond()
    assert duration == pytest.approx(seconds)
    assert stage_.GetDefaultPrim().GetPath() == "/rollout"

    # The same rollout again, recorded here at every control step: CPU results are bit-identical across runs.
    pol = load_policy_dir(pol_dir)
    local = load_policy_dir(os.path.join(pol_dir, "local")) if stage == "global" else None
    sim_spec = spec.fold() if stage == "local" else spec
    env = make_env(stage, sim_spec, pol.config, E, "cpu", seed, local)
    body_q, goals = [env.sim.body_q.clone().numpy()], [env.goal_world().clone().numpy()]
    sim_step = env.sim.step

    def step_and_record(command=None):
        sim_step(command)
        body_q.append(env.sim.body_q.clone().numpy())
        goals.append(env.goal_world().clone().numpy())

    env.sim.step = step_and_record
    with torch.inference_mode():
        obs = env.get_observations()
        while len(body_q) <= steps:
            obs, _, _, _ = env.step(pol.policy(obs["policy"]))
    # Frame T ends the first episode (its goal; T = 10 control steps for a fold, 20 for 2 folds); frame T + 1 is
    # one step into the next (a new goal).
    T = env.max_episode_length
    assert T == (10 if stage == "local" else 20) and steps > T
    np.testing.assert_array_equal(goals[T - 1], goals[T])
    assert not np.allclose(goals[T], goals[T + 1])

    offsets = []
    for e in range(E):
        env_prim = stage_.GetPrimAtPath(f"/rollout/env_{e}")
        offset = _world_matrix(env_prim, 0)
        assert not UsdGeom.Xformable(env_prim).TransformMightBeTimeVarying()
        np.testing.assert_allclose(offset[:3, :3], np.eye(3), atol=1e-12)
        offsets.append(offset[:3, 3])
        k = sim_spec.k
        links = [stage_.GetPrimAtPath(f"/rollout/env_{e}/fold{j // k}_link{j % k}") for j in range(sim_spec.dof)]
        goal = stage_.GetPrimAtPath(f"/rollout/env_{e}/goal")
        assert goal.IsA(UsdGeom.Sphere) and UsdGeom.Xformable(goal).TransformMightBeTimeVarying()
        for link in links:
            assert link.GetChild("capsule").IsA(UsdGeom.Capsule)
            assert UsdGeom.Xformable(link).GetTimeSamples() == [float(t) for t in range(steps + 1)]
        for t in range(steps + 1):
            for j, link in enumerate(links):
                M = _world_matrix(link, t)
                np.testing.assert_allclose(M[:3, 3], offsets[e] + body_q[t][e, j, :3], atol=1e-5)
                np.testing.assert_allclose(M[:3, :3], quat_to_matrix(body_q[t][e, j, 3:]), atol=1e-5)
            np.testing.assert_allclose(_world_matrix(goal, t)[:3, 3], offsets[e] + goals[t][e], atol=1e-5)
    # Side by side along x, far enough apart that the arms never overlap.
    assert offsets[0][0] == 0.0 and offsets[1][0] > 2 * sim_spec.dof * sim_spec.link_length
    np.testing.assert_allclose(offsets[1][1:], 0.0)


def test_rollout_stage_colours_folds_and_takes_only_arrays():
    spec = SnakeSpec()  # two folds
    T, E = 3, 2
    poses = np.zeros((T, E, spec.dof, 7))
    poses[..., 6] = 1.0
    stage = build_rollout_stage(poses, np.zeros((T, E, 3)), spec, 25.0, spacing=2.0)
    color = lambda i: UsdGeom.Gprim(stage.GetPrimAtPath(f"/rollout/env_0/fold{i}_link0/capsule")).GetDisplayColorAttr().Get()[0]  # noqa: E731
    assert color(0) != color(1)
    assert stage.GetTimeCodesPerSecond() == 25.0 and stage.GetEndTimeCode() == T - 1
    assert check_compliance(stage) == []
    with pytest.raises(ConfigError, match="link poses have shape"):
        build_rollout_stage(poses[:, :, :5], np.zeros((T, E, 3)), spec, 25.0)
    with pytest.raises(ConfigError, match="goals have shape"):
        build_rollout_stage(poses, np.zeros((T, E + 1, 3)), spec, 25.0)
    bad = poses.copy()
    bad[1, 0, 0, 0] = math.nan
    with pytest.raises(ConfigError, match="NaN"):
        build_rollout_stage(bad, np.zeros((T, E, 3)), spec, 25.0)


def test_only_the_usd_package_imports_pxr_and_rollout_needs_no_physics():
    code = ("import sys, modsnake_warp.usd.rollout; "
            "bad = [m for m in ('newton', 'warp', 'modsnake_warp.sim') if m in sys.modules]; "
            "sys.exit(f'rollout imported {bad}' if bad else 0)")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)
    offenders = []
    for top in ("modsnake_warp", "kernels", "train"):
        for folder, _, files in os.walk(os.path.join(ROOT, top)):
            if os.path.join("modsnake_warp", "usd") in folder:
                continue
            for name in files:
                if name.endswith(".py"):
                    with open(os.path.join(folder, name)) as f:
                        if any(line.lstrip().startswith(("import pxr", "from pxr")) for line in f):
                            offenders.append(os.path.join(folder, name))
    assert offenders == []


# ---------------------------------------------------------------------------------------------- the CLI
def _cli(argv) -> int:
    """What `modsnake` does with the USD subcommands (its main catches ConfigError as a one-line error)."""
    from modsnake_warp.usd.cli import add_usd_commands

    p = argparse.ArgumentParser(prog="modsnake")
    add_usd_commands(p.add_subparsers(dest="command", required=True))
    args = p.parse_args(argv)
    return args.func(args)


def test_cli_exports_asset_and_random_rollout(tmp_path, capsys):
    assert _cli(["export-asset", "--folds", "1", "--joints", "3", "--out", str(tmp_path / "a.usdc")]) == 0
    assert "1 folds x 3 joints" in capsys.readouterr().out
    stage = Usd.Stage.Open(str(tmp_path / "a.usdc"))
    assert len([p for p in stage.Traverse() if p.GetTypeName() == "PhysicsRevoluteJoint"]) == 3
    out = tmp_path / "r.usda"
    assert _cli(["export-usd", "--random", "--envs", "3", "--seconds", "0.1", "--out", str(out)]) == 0
    assert str(out) in capsys.readouterr().out
    stage = Usd.Stage.Open(str(out))
    assert stage.GetEndTimeCode() == 5 and len(stage.GetPrimAtPath("/rollout").GetChildren()) == 3
    assert check_compliance(str(out)) == []
    assert sorted(os.listdir(tmp_path)) == ["a.usdc", "r.usda"]  # no temp files left


def test_bad_input_is_a_clear_error_and_leaves_no_file(tmp_path):
    spec = SnakeSpec()
    pol_dir = _policy_dir(tmp_path / "pol", spec, ReachConfig())
    wrong_dir = _policy_dir(tmp_path / "wrong", spec, ReachConfig(), in_dim=7)
    global_dir = _policy_dir(tmp_path / "global", spec, ReachConfig(), "global")
    out = tmp_path / "out"
    out.mkdir()
    keep = out / "keep.usda"
    keep.write_text("#usda 1.0\n")
    lit = re.escape
    cases = [  # (arguments after `export-usd`, regex the one-line message must match)
        (["--random", "--out", str(out / "x.txt")], lit("--out: extension '.txt'")),
        (["--random", "--out", str(out / "x")], lit("--out: extension '(none)'")),
        (["--random", "--out", str(out / "missing" / "x.usda")], "--out: folder .* does not exist"),
        (["--random", "--out", "/proc/modsnake_test.usda"], "--out: could not write"),
        (["--random", "--envs", "0", "--out", str(out / "x.usda")], lit("--envs: got 0, allowed: an integer >= 1")),
        (["--random", "--seconds", "0", "--out", str(out / "x.usda")], lit("--seconds: got 0.0, allowed")),
        (["--random", "--seconds", "0.001", "--out", str(out / "x.usda")], lit("--seconds: got 0.001, allowed")),
        (["--random", "--joints", "0", "--out", str(out / "x.usda")], lit("--joints: got 0")),
        (["--random", "--stage", "bogus", "--out", str(out / "x.usda")], lit("allowed stages: ['flat', 'global', 'local']")),
        (["--random", "--stage", "global", "--out", str(out / "x.usda")], lit("'global' needs --policy")),
        (["--policy", pol_dir, "--joints", "5", "--out", str(out / "x.usda")], lit("SnakeSpec.k is 5")),
        (["--policy", wrong_dir, "--out", str(keep)], "policy: .*wrong/policy.pt does not fit its spec.json"),
        (["--policy", str(tmp_path / "nope"), "--out", str(out / "x.usda")], "--policy: .* is not a directory"),
        (["--policy", global_dir, "--folds", "3", "--out", str(out / "x.usda")], "--folds: got 3 .*allowed: 2"),
        (["--policy", pol_dir, "--stage", "global", "--out", str(out / "x.usda")], lit("--stage: got 'global'")),
    ]
    for argv, pattern in cases:
        argv = ["export-usd", *argv] if "--seconds" in argv else ["export-usd", "--seconds", "0.1", *argv]
        with pytest.raises(ConfigError, match=pattern) as err:
            _cli(argv)
        assert "\n" not in str(err.value)
        assert sorted(os.listdir(out)) == ["keep.usda"], argv
    assert keep.read_text() == "#usda 1.0\n"
    with pytest.raises(ConfigError, match="--out: extension '.txt'"):
        _cli(["export-asset", "--out", str(out / "a.txt")])
    with pytest.raises(ConfigError, match="--folds: got 0"):
        _cli(["export-asset", "--folds", "0", "--out", str(out / "a.usda")])
    with pytest.raises(ConfigError, match="rollout: control_hz"):
        write_rollout(str(out / "y.usda"), np.zeros((2, 1, 6, 7)), np.zeros((2, 1, 3)), spec.fold(), 0.0)
    assert sorted(os.listdir(out)) == ["keep.usda"]
