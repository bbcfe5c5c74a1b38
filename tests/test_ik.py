"""The whole-chain damped-least-squares IK kernel against a NumPy loop (one step, several steps, limits)."""

import numpy as np
import pytest
import warp as wp
from numpy.testing import assert_allclose
from reference import chain_frames, dls_step_reference, fold_chords, mounted

from modsnake_warp import SnakeSpec
from modsnake_warp.kernels.ik import ik_scratch, launch_step_chain_ik

DEVICES = ["cpu"] + (["cuda:0"] if wp.is_cuda_available() else [])
AXIS_CODE = {"x": 0, "y": 1, "z": 2}


def run_kernel(spec, q, goals, device, iterations, damping=0.05, max_error=0.1, gain=1.0, chord=0.0, chord_gain=0.0):
    W = q.shape[0]
    axes = wp.array([AXIS_CODE[spec.axis_of(j % spec.k)] for j in range(spec.dof)], dtype=wp.int32, device=device)
    q_wp = wp.array(q.astype(np.float32).ravel(), dtype=float, device=device)
    goal_wp = wp.array(goals.astype(np.float32), dtype=wp.vec3, device=device)
    tip = wp.zeros(W, dtype=wp.vec3, device=device)
    out = wp.zeros_like(q_wp)
    launch_step_chain_ik(q_in=q_wp, axes=axes, goal=goal_wp, link_length=spec.link_length, damping=damping,
                         max_error=max_error, gain=gain, low=spec.target_low, high=spec.target_high,
                         iterations=iterations, k=spec.k, chord=chord, chord_gain=chord_gain, q_out=out, tip=tip,
                         device=device)
    return out.numpy().reshape(W, -1), tip.numpy()


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("n,k", [(1, 6), (2, 6), (3, 4)])
def test_one_step_matches_numpy(device, n, k):
    spec = SnakeSpec(n=n, k=k)
    rng = np.random.default_rng(n * 10 + k)
    W = 6
    q = rng.uniform(-1.2, 1.2, size=(W, spec.dof))
    goals = rng.uniform(-0.3, 0.3, size=(W, 3)) + np.array([spec.dof * spec.link_length * 0.5, 0.0, 0.0])
    got, tip = run_kernel(spec, q, goals, device, iterations=1, damping=0.05, max_error=0.08, gain=0.7)
    for w in range(W):
        want = dls_step_reference(spec, q[w], goals[w], 0.05, 0.08, 0.7, spec.target_low, spec.target_high)
        assert_allclose(got[w], want, atol=2e-5)
        assert_allclose(tip[w], chain_frames(mounted(spec), got[w].astype(np.float64))[1][-1][:3, 3], atol=1e-5)


@pytest.mark.parametrize("device", DEVICES)
def test_iterations_compose_and_converge(device):
    """Three launched iterations equal three reference steps; many reach a reachable goal (an analytic fact:
    the goal is the tip of a pose inside the limits)."""
    spec = SnakeSpec(n=2, k=6)
    rng = np.random.default_rng(3)
    W = 8
    pose = rng.uniform(spec.target_low, spec.target_high, size=(W, spec.dof)) * 0.6
    goals = np.stack([chain_frames(mounted(spec), p)[1][-1][:3, 3] for p in pose])
    q0 = np.zeros((W, spec.dof)) + 0.1
    got, _ = run_kernel(spec, q0, goals, device, iterations=3)
    for w in range(W):
        want = q0[w]
        for _ in range(3):
            want = dls_step_reference(spec, want, goals[w], 0.05, 0.1, 1.0, spec.target_low, spec.target_high)
        assert_allclose(got[w], want, atol=1e-4)
    q, tip = run_kernel(spec, q0, goals, device, iterations=200)
    assert np.all(np.linalg.norm(tip - goals, axis=1) < 2e-3)
    assert np.all(q >= spec.target_low - 1e-6) and np.all(q <= spec.target_high + 1e-6)


@pytest.mark.parametrize("device", DEVICES)
def test_joint_limits_hold_where_the_goal_asks_past_them(device):
    """A goal just behind the base of one fold needs more bend than the limits allow: the angles stop at the
    target range's bounds, and a step from there still matches the clipped reference."""
    spec = SnakeSpec(n=1, k=6)
    goals = np.array([[-0.05, 0.0, 0.02], [-0.1, 0.05, 0.0]])
    q0 = np.full((2, spec.dof), 0.3)
    q, _ = run_kernel(spec, q0, goals, device, iterations=300)
    assert np.all(q >= spec.target_low - 1e-6) and np.all(q <= spec.target_high + 1e-6)
    assert np.any(np.isclose(np.abs(q), spec.target_high, atol=1e-6))  # some joint is held at its bound
    got, _ = run_kernel(spec, q.astype(np.float64), goals, device, iterations=1)
    for w in range(2):
        want = dls_step_reference(spec, q[w].astype(np.float64), goals[w], 0.05, 0.1, 1.0, spec.target_low,
                                  spec.target_high)
        assert_allclose(got[w], want, atol=2e-5)


def test_ik_settings_and_controller_refuse_bad_input():
    from modsnake_warp.controllers import IKConfig, ResolvedRateIK
    from modsnake_warp.envs import FlatEnv
    from modsnake_warp.validate import ConfigError

    for bad in ({"damping": 0.0}, {"max_error": -1.0}, {"gain": 3.0}, {"iterations": 0}):
        with pytest.raises(ConfigError, match=f"IKConfig.{next(iter(bad))}"):
            IKConfig(**bad)
    with pytest.raises(ConfigError, match="ReachConfig.action_mode"):
        ResolvedRateIK(FlatEnv(SnakeSpec(n=1), num_envs=1))


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("n,k", [(2, 6), (3, 4)])
def test_chord_term_matches_numpy(device, n, k):
    """One step with the fold-chord null-space term against the reference (its gradient by finite differences of
    the chords over every joint, so also checking that joints below a fold leave its chord alone)."""
    spec = SnakeSpec(n=n, k=k)
    rng = np.random.default_rng(7 * n + k)
    W = 5
    q = rng.uniform(-1.0, 1.0, size=(W, spec.dof))
    goals = rng.uniform(-0.3, 0.3, size=(W, 3)) + np.array([spec.dof * spec.link_length * 0.5, 0.0, 0.0])
    got, _ = run_kernel(spec, q, goals, device, iterations=1, max_error=0.08, gain=0.7, chord=0.3, chord_gain=2.0)
    for w in range(W):
        want = dls_step_reference(spec, q[w], goals[w], 0.05, 0.08, 0.7, spec.target_low, spec.target_high,
                                  chord=0.3, chord_gain=2.0)
        assert_allclose(got[w], want, atol=3e-5)


@pytest.mark.parametrize("device", DEVICES)
def test_chord_term_moves_chords_not_the_tip(device):
    """Iterated toward a reachable goal, the plan with the chord term still reaches it and its fold chords end
    nearer the preferred length than the minimum-norm plan's (the redundancy spent on them)."""
    spec = SnakeSpec(n=2, k=6)
    rng = np.random.default_rng(11)
    W = 8
    # Tips of poses inside the limits that two 0.42 m chords can span (0.45-0.75 m from the mount).
    goals = []
    while len(goals) < W:
        tip = chain_frames(mounted(spec), rng.uniform(spec.target_low, spec.target_high, size=spec.dof) * 0.6)[1][-1]
        if 0.45 < np.linalg.norm(tip[:3, 3]) < 0.75:
            goals.append(tip[:3, 3])
    goals = np.stack(goals)
    q0 = np.zeros((W, spec.dof)) + 0.05
    q_min, tip_min = run_kernel(spec, q0, goals, device, iterations=200)
    q_ch, tip_ch = run_kernel(spec, q0, goals, device, iterations=200, chord=0.42, chord_gain=2.0)
    assert np.all(np.linalg.norm(tip_min - goals, axis=1) < 2e-3)
    # The damped step trades a few mm of the tip for the chords (measured 2.6 mm at gain 2); the task's threshold
    # is 2 cm, and the reuse stack's last fold is given the goal itself.
    assert np.all(np.linalg.norm(tip_ch - goals, axis=1) < 5e-3)
    err_min = np.array([np.abs(fold_chords(spec, x.astype(np.float64)) - 0.42).mean() for x in q_min])
    err_ch = np.array([np.abs(fold_chords(spec, x.astype(np.float64)) - 0.42).mean() for x in q_ch])
    assert err_ch.mean() < 0.5 * err_min.mean()


def test_scratch_of_the_wrong_size_is_refused():
    spec = SnakeSpec(n=2, k=6)
    q = wp.zeros(3 * spec.dof, dtype=float)
    with pytest.raises(ValueError, match="scratch of 12 / 12 joints, allowed: 36"):
        launch_step_chain_ik(q_in=q, axes=wp.zeros(spec.dof, dtype=wp.int32), goal=wp.zeros(3, dtype=wp.vec3),
                             link_length=0.1, damping=0.05, max_error=0.1, gain=1.0, low=-1.0, high=1.0, q_out=q,
                             tip=wp.zeros(3, dtype=wp.vec3), scratch=ik_scratch(spec.dof, "cpu"))
