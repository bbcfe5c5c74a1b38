"""`modsnake bench`: the torch reference computes what the fold kernels compute, and the command reports
every part it promises (rates, ratios to plain MuJoCo, a profile that adds up)."""

import json

import numpy as np
import pytest
import torch
import warp as wp

from modsnake_warp import SnakeSpec
from modsnake_warp.bench.fold_torch import fold_observations_torch, quat_rotate
from modsnake_warp.cli import main


def test_quat_rotate_matches_rotation_matrix():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(5, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    v = rng.normal(size=(5, 3))
    x, y, z, w = q.T
    R = np.stack([  # xyzw quaternion -> rotation matrix, written out
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], 1)
    np.testing.assert_allclose(quat_rotate(torch.tensor(q), torch.tensor(v)).numpy(), np.einsum("bij,bj->bi", R, v),
                               atol=1e-12)


def test_torch_fold_observations_equal_the_kernels(device):
    from modsnake_warp.envs import LocalReachEnv  # noqa: F401  (imports the env kernels' module chain)
    from modsnake_warp.kernels.observations import fold_obs_dim, launch_compute_fold_observations
    from modsnake_warp.sim import Sim

    spec = SnakeSpec(n=3, k=4)
    W = 5
    sim = Sim(spec, W, device)
    g = torch.Generator().manual_seed(0)
    sim.command.copy_((2 * torch.rand(W, spec.dof, generator=g) - 1).to(sim.command))
    for _ in range(15):
        sim.step()
    goal = (torch.rand(W, 3, 3, generator=g) - 0.5).to(sim.joint_q.device)
    action = (torch.rand(W * spec.dof, generator=g) - 0.5).to(sim.joint_q.device)
    obs = wp.zeros((W * 3, fold_obs_dim(4)), dtype=float, device=sim.device)
    tip = wp.zeros((W, 3), dtype=wp.vec3, device=sim.device)
    dist = wp.zeros((W, 3), dtype=float, device=sim.device)
    s = sim.state_0
    launch_compute_fold_observations(
        fold_base=sim.fold_base_wp, fold_tip=sim.fold_tip_wp, joint_q=s.joint_q, joint_qd=s.joint_qd,
        goal_in_base=wp.from_torch(goal.contiguous(), dtype=wp.vec3), action=wp.from_torch(action), k=4,
        qd_scale=0.1, err_scale=0.03, obs=obs, tip_in_base=tip, dist=dist, device=sim.device)
    mount = wp.to_torch(sim.model.joint_X_p).view(W, spec.dof, 7)[:, 0]
    got, got_dist = fold_observations_torch(wp.to_torch(s.body_q), mount, wp.to_torch(s.joint_q),
                                            wp.to_torch(s.joint_qd), goal, action, 3, 4, spec.link_length, 0.1, 0.03)
    np.testing.assert_allclose(got.cpu().numpy(), wp.to_torch(obs).cpu().numpy(), atol=2e-5)
    np.testing.assert_allclose(got_dist.cpu().numpy(), wp.to_torch(dist).cpu().numpy(), atol=2e-5)


def test_bench_reports_rates_ratios_and_a_profile_that_adds_up(tmp_path, capsys):
    out = tmp_path / "bench.json"
    argv = ["bench", "--worlds", "4", "--seconds", "0.05", "--solvers", "featherstone", "--snake", "inertia_armature",
            "--no-training",
            "--json", "--out", str(out)]
    assert main(argv) == 0
    res = json.loads(capsys.readouterr().out)
    assert json.load(open(out)) == res
    rows = {r["kind"]: r for r in res["env"]}
    assert set(rows) == {"sim", "local", "reuse", "flat"}
    assert all(r["control_steps_per_s"] > 0 for r in rows.values())
    plain = res["plain_mujoco"]["rollout"]["4"]
    assert plain > 0
    for kind in ("sim", "reuse", "flat"):
        assert rows[kind]["over_plain_mujoco"] == pytest.approx(rows[kind]["control_steps_per_s"] / plain)
    assert "over_plain_mujoco" not in rows["local"]  # one fold is not the chain MuJoCo steps
    assert res["fold_kernels"]["max_abs_diff"] < 1e-4 and res["fold_kernels"]["kernel_us"] > 0
    for p in res["profile"]:
        assert sum(p["fraction"].values()) == pytest.approx(1.0, abs=1e-6)
        assert p["launches_per_env_step"]["capture_launch"] == p["control_steps_per_env_step"]  # one graph each
        assert sum(p["physics_launches_per_control_step_uncaptured"].values()) > 10
    reuse = next(p for p in res["profile"] if p["env"] == "ReuseEnv")
    assert reuse["ms_per_env_step"]["local policy (torch)"] > 0


def test_bench_rejects_bad_flags(capsys):
    assert main(["bench", "--envs", "sim", "walk"]) == 2
    assert "--envs: got ['walk'], allowed: any of ['sim', 'local', 'reuse', 'flat']" in capsys.readouterr().err
    assert main(["bench", "--seconds", "0"]) == 2
    assert "--seconds: got 0.0, allowed: > 0" in capsys.readouterr().err


@pytest.mark.parametrize("variant", ["servo", "inertia_armature"])
def test_plain_mujoco_mjcf_is_the_newton_model_joint_by_joint(variant):
    """The bench's reference (plain MuJoCo, compiled from its own MJCF) against the Newton model the envs step:
    every joint's armature, drive kp / kv, axis and range, every link's mass and principal inertias."""
    mujoco = pytest.importorskip("mujoco")
    from modsnake_warp.bench.mujoco_ref import snake_mjcf
    from modsnake_warp.builder import build_model

    spec = SnakeSpec.variant(variant, n=2)
    m = mujoco.MjModel.from_xml_string(snake_mjcf(spec))
    model = build_model(spec, 1, "cpu")
    assert m.njnt == model.joint_count == spec.dof and m.nu == spec.dof
    np.testing.assert_allclose(m.dof_armature, model.joint_armature.numpy(), rtol=1e-5)
    np.testing.assert_allclose(m.actuator_gainprm[:, 0], model.joint_target_ke.numpy(), rtol=1e-5)  # kp
    np.testing.assert_allclose(-m.actuator_biasprm[:, 2], model.joint_target_kd.numpy(), rtol=1e-5)  # kv
    assert len(set(np.round(m.actuator_gainprm[:, 0], 6))) > 1  # the servo profile's gains differ per joint
    limits = np.stack([model.joint_limit_lower.numpy(), model.joint_limit_upper.numpy()], 1)
    np.testing.assert_allclose(m.jnt_range, limits, rtol=1e-5)
    axes = model.joint_axis.numpy()
    np.testing.assert_allclose(m.jnt_axis, axes, atol=1e-6)  # both in the child link's frame along +x
    np.testing.assert_allclose(m.body_mass[1:], model.body_mass.numpy(), rtol=1e-5)
    newton_principal = np.sort(np.linalg.eigvalsh(model.body_inertia.numpy().astype(np.float64)), axis=1)
    np.testing.assert_allclose(np.sort(m.body_inertia[1:], axis=1), newton_principal, rtol=1e-4)


def test_sim_split_over_processes_steps_the_same_worlds_as_one_sim():
    """The two-process sim bench steps what one Sim of all the worlds steps: each process its slice of the worlds
    and of the targets, in order (5 worlds over 2 processes: slices of 3 and 2)."""
    from modsnake_warp.bench.mujoco_ref import random_targets
    from modsnake_warp.bench.process_sim import split_sim_run
    from modsnake_warp.sim import Sim

    spec = SnakeSpec.variant("servo", n=2)
    W, steps = 5, 12
    sim = Sim(spec, W, "cpu")
    sim.command.copy_(torch.as_tensor(random_targets(spec, W, 3), dtype=sim.command.dtype))
    for _ in range(steps):
        sim.step()
    res = split_sim_run(spec, W, 2, steps=steps, seed=3)
    assert res["processes"] == 2 and res["worlds"] == W and res["control_steps_per_s"] > 0
    assert np.abs(sim.joint_q.numpy()).max() > 0.05  # the worlds moved
    np.testing.assert_allclose(res["joint_q"], sim.joint_q.numpy(), rtol=0, atol=1e-6)


def test_sim_split_rejects_more_processes_than_worlds(capsys):
    assert main(["bench", "--envs", "sim", "--worlds", "2", "--processes", "3", "--solvers", "chain", "--no-mujoco",
                 "--no-training", "--no-profile", "--seconds", "0.05"]) == 2
    assert "--processes: got 3 for 2 worlds, allowed: 1..2" in capsys.readouterr().err
