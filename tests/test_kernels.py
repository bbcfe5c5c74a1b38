"""Every kernel against the NumPy loop references in reference.py, random inputs, every device, 1e-5."""


import newton
import numpy as np
import pytest
import warp as wp
from numpy.testing import assert_allclose
from reference import chain_frames, gravity_torques, link_mass, transform7_to_matrix

from modsnake_warp import SnakeSpec
from modsnake_warp.builder import build_model
from modsnake_warp.kernels import (
    launch_clip_joint_targets,
    launch_compensate_gravity,
    launch_eval_fold_frames,
    launch_express_points_in_folds,
    launch_express_tips_in_bases,
    launch_fold_points_to_world,
)

SHAPES = [(1, 1), (1, 6), (2, 6), (3, 4), (4, 6)]
WORLDS = 5


def tilted(seed):
    """A random mount pose, so fold 0's base is not the identity."""
    rng = np.random.default_rng(seed)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return tuple(rng.uniform(-0.5, 0.5, 3)) + tuple(q)


def posed(spec, device, seed):
    """A model of WORLDS snakes at random joint angles inside the limits, with its link frames evaluated."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(spec.limit_lower, spec.limit_upper, size=(WORLDS, spec.dof))
    model = build_model(spec, WORLDS, device)
    state = model.state()
    joint_q = wp.array(q.flatten().astype(np.float32), dtype=float, device=device)
    newton.eval_fk(model, joint_q, model.joint_qd, state)
    return model, state, q.astype(np.float32)


def fold_frames(spec, model, state, device):
    base = wp.zeros((WORLDS, spec.n), dtype=wp.transform, device=device)
    tip = wp.zeros_like(base)
    launch_eval_fold_frames(
        body_q=state.body_q, joint_X_p=model.joint_X_p, k=spec.k, link_length=spec.link_length,
        fold_base=base, fold_tip=tip, device=device,
    )
    return base, tip


def assert_frames_close(got7, want4):
    M = transform7_to_matrix(got7)
    assert_allclose(M[:3, 3], want4[:3, 3], atol=1e-5)
    assert_allclose(M[:3, :3], want4[:3, :3], atol=1e-5)


@pytest.mark.parametrize("n,k", SHAPES)
def test_fold_bases_and_tips_match_chain_loop(device, n, k):
    spec = SnakeSpec(n=n, k=k, base_pose=tilted(n * 10 + k))
    model, state, q = posed(spec, device, seed=n + 7 * k)
    base, tip = fold_frames(spec, model, state, device)
    base, tip = base.numpy(), tip.numpy()
    for w in range(WORLDS):
        want_bases, want_tips, _ = chain_frames(spec, q[w])
        for i in range(n):
            assert_frames_close(base[w, i], want_bases[i])
            assert_frames_close(tip[w, i], want_tips[i])


@pytest.mark.parametrize("n,k", SHAPES)
def test_points_in_every_fold_frame(device, n, k):
    spec = SnakeSpec(n=n, k=k, base_pose=tilted(k))
    model, state, q = posed(spec, device, seed=3 * n + k)
    base, _ = fold_frames(spec, model, state, device)
    pts = np.random.default_rng(1).uniform(-1.0, 1.0, size=(WORLDS, 3)).astype(np.float32)
    out = wp.zeros((WORLDS, n), dtype=wp.vec3, device=device)
    launch_express_points_in_folds(
        fold_base=base, points=wp.array(pts, dtype=wp.vec3, device=device), points_in_fold=out, device=device
    )
    out = out.numpy()
    for w in range(WORLDS):
        bases, _, _ = chain_frames(spec, q[w])
        for i in range(n):
            want = np.linalg.inv(bases[i]) @ np.append(pts[w], 1.0)
            assert_allclose(out[w, i], want[:3], atol=1e-5)


@pytest.mark.parametrize("n,k", SHAPES)
def test_tips_in_own_base_frame(device, n, k):
    spec = SnakeSpec(n=n, k=k, base_pose=tilted(n))
    model, state, q = posed(spec, device, seed=5 * n + k)
    base, tip = fold_frames(spec, model, state, device)
    out = wp.zeros_like(base)
    launch_express_tips_in_bases(fold_base=base, fold_tip=tip, tip_in_base=out, device=device)
    out = out.numpy()
    for w in range(WORLDS):
        bases, tips, _ = chain_frames(spec, q[w])
        for i in range(n):
            assert_frames_close(out[w, i], np.linalg.inv(bases[i]) @ tips[i])


def test_fold_tip_in_base_depends_only_on_own_joints(device):
    # What makes reuse possible: a fold's tip in its own base frame is the standalone fold's FK.
    spec = SnakeSpec(n=3, k=6)
    model, state, q = posed(spec, device, seed=11)
    base, tip = fold_frames(spec, model, state, device)
    out = wp.zeros_like(base)
    launch_express_tips_in_bases(fold_base=base, fold_tip=tip, tip_in_base=out, device=device)
    one = spec.replace(n=1, base_pose=(0, 0, 0, 0, 0, 0, 1))
    for i in range(spec.n):
        _, tips, _ = chain_frames(one, q[0, i * spec.k : (i + 1) * spec.k])
        assert_frames_close(out.numpy()[0, i], tips[0])


@pytest.mark.parametrize("n,k", [(1, 6), (4, 6)])
def test_fold_points_to_world(device, n, k):
    spec = SnakeSpec(n=n, k=k, base_pose=tilted(2))
    model, state, q = posed(spec, device, seed=n)
    base, _ = fold_frames(spec, model, state, device)
    local = np.random.default_rng(2).uniform(-0.5, 0.5, size=(WORLDS, n, 3)).astype(np.float32)
    out = wp.zeros((WORLDS, n), dtype=wp.vec3, device=device)
    launch_fold_points_to_world(
        fold_base=base, points_in_fold=wp.array(local, dtype=wp.vec3, device=device), points_world=out, device=device
    )
    for w in range(WORLDS):
        bases, _, _ = chain_frames(spec, q[w])
        for i in range(n):
            assert_allclose(out.numpy()[w, i], (bases[i] @ np.append(local[w, i], 1.0))[:3], atol=1e-5)


def test_clip_joint_targets(device):
    rng = np.random.default_rng(0)
    cmd = rng.uniform(-4.0, 4.0, size=64).astype(np.float32)
    cmd[:4] = [np.nan, np.inf, -np.inf, 1.0]
    prev = rng.uniform(-1.45, 1.45, size=64).astype(np.float32)
    target = wp.array(prev, dtype=float, device=device)
    launch_clip_joint_targets(
        command=wp.array(cmd, dtype=float, device=device), low=-1.45, high=1.45, max_delta=0.2,
        joint_target=target, device=device,
    )
    want = []
    for c, p in zip(cmd, prev):
        c = p if np.isnan(c) else min(max(c, -1.45), 1.45)
        want.append(min(max(c, p - 0.2), p + 0.2))
    assert_allclose(target.numpy(), want, atol=1e-6)


@pytest.mark.parametrize("n,k", [(1, 1), (2, 6), (4, 6)])
def test_gravity_compensation_torques(device, n, k):
    spec = SnakeSpec(n=n, k=k, base_pose=tilted(4))
    model, state, q = posed(spec, device, seed=k)
    assert_allclose(model.body_mass.numpy(), link_mass(spec), rtol=1e-5)  # pyright: ignore[reportOptionalMemberAccess]
    out = wp.zeros(WORLDS * spec.dof, dtype=float, device=device)
    launch_compensate_gravity(
        body_q=state.body_q, body_com=model.body_com, body_mass=model.body_mass, joint_axis=model.joint_axis,
        gravity=(0.0, 0.0, -9.81), num_worlds=WORLDS, links_per_world=spec.dof, joint_f=out, device=device,
    )
    out = out.numpy().reshape(WORLDS, spec.dof)
    for w in range(WORLDS):
        want = gravity_torques(spec, q[w])
        assert_allclose(out[w], want, atol=1e-4 * max(1.0, np.abs(want).max()))


@pytest.mark.parametrize("taper", [0.0, 0.2])
def test_modulate_local_actions_gain_taper_residual(device, taper):
    from modsnake_warp.kernels.theta import launch_modulate_local_actions

    rng = np.random.default_rng(4)
    W, n, k = 3, 4, 6
    local = rng.uniform(-1, 1, W * n * k).astype(np.float32)
    gain = rng.uniform(0.5, 1.5, (W, n)).astype(np.float32)
    residual = rng.uniform(-0.5, 0.5, W * n * k).astype(np.float32)
    dist = rng.uniform(0.0, 0.4, (W, n)).astype(np.float32)  # some folds inside the taper, some beyond it
    out = wp.zeros(W * n * k, dtype=float, device=device)
    launch_modulate_local_actions(
        local_action=wp.array(local, dtype=float, device=device), gain=wp.array(gain, dtype=float, device=device),
        residual=wp.array(residual, dtype=float, device=device), sub_dist=wp.array(dist, dtype=float, device=device),
        k=k, taper=taper, action=out, device=device,
    )
    want = np.empty_like(local)
    for w in range(W):
        for i in range(n):
            s = 1.0 if taper == 0.0 else min(1.0, dist[w, i] / taper)
            for j in range(k):
                t = (w * n + i) * k + j
                want[t] = gain[w, i] * s * local[t] + residual[t]
    assert_allclose(out.numpy(), want, atol=1e-6)
