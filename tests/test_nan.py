"""NaN handling: NaN actions hold still, a diverged world is restarted and counted (others untouched), a NaN that
reaches the learner stops it, and Featherstone substep counts that go NaN are refused up front."""

import numpy as np
import pytest
import torch
import warp as wp
from numpy.testing import assert_allclose

from modsnake_warp import SnakeSpec, SpecError
from modsnake_warp.envs import LocalReachEnv
from modsnake_warp.kernels.health import launch_flag_diverged_worlds
from modsnake_warp.kernels.targets import launch_apply_fold_actions
from modsnake_warp.sim import Sim


def reference_actions(raw, command, clip, scale, low, high, delta):
    """The slow, obvious version of apply_fold_actions."""
    action, out = [], []
    for a, c in zip(raw, command):
        a = 0.0 if np.isnan(a) else min(max(a, -clip), clip)
        c = c + scale * a if delta else 0.5 * (low + high) + 0.5 * (high - low) * a / clip
        action.append(a)
        out.append(min(max(c, low), high))
    return np.array(action), np.array(out)


@pytest.mark.parametrize("delta", [True, False])
def test_apply_fold_actions_nan_is_zero_not_minus_clip(device, delta):
    rng = np.random.default_rng(4)
    raw = rng.uniform(-3.0, 3.0, size=48).astype(np.float32)
    raw[:5] = [np.nan, np.inf, -np.inf, -np.nan, 0.3]
    cmd = rng.uniform(-1.45, 1.45, size=48).astype(np.float32)
    action = wp.zeros(48, dtype=float, device=device)
    command = wp.array(cmd, dtype=float, device=device)
    launch_apply_fold_actions(raw_action=wp.array(raw, dtype=float, device=device), clip=1.0, scale=0.1,
                              low=-1.45, high=1.45, delta=delta, action=action, command=command, device=device)
    want_a, want_c = reference_actions(raw, cmd, 1.0, 0.1, -1.45, 1.45, delta)
    assert_allclose(action.numpy(), want_a, atol=1e-6)
    assert_allclose(command.numpy(), want_c, atol=1e-6)
    assert action.numpy()[0] == 0.0 and action.numpy()[3] == 0.0  # NaN -> no move


def test_flag_diverged_worlds_reference(device):
    rng = np.random.default_rng(5)
    W, D = 9, 6
    q = rng.normal(size=W * D).astype(np.float32)
    qd = rng.normal(size=W * D).astype(np.float32)
    rew = rng.normal(size=W).astype(np.float32)
    q[1 * D + 3] = np.nan
    qd[2 * D + 0] = np.inf
    qd[4 * D + 5] = -2e4  # past the rate bound
    qd[5 * D + 5] = 9e3  # within it
    rew[6] = np.nan
    q[7 * D + 2] = -np.inf
    out = wp.zeros(W, dtype=wp.int32, device=device)
    launch_flag_diverged_worlds(joint_q=wp.array(q, dtype=float, device=device),
                                joint_qd=wp.array(qd, dtype=float, device=device),
                                reward=wp.array(rew, dtype=float, device=device), dof=D, max_abs_qd=1e4,
                                diverged=out, device=device)
    want = [int(not np.isfinite(q[w * D:(w + 1) * D]).all() or not np.isfinite(qd[w * D:(w + 1) * D]).all()
                or np.abs(qd[w * D:(w + 1) * D]).max() > 1e4 or not np.isfinite(rew[w])) for w in range(W)]
    assert out.numpy().tolist() == want == [0, 1, 1, 0, 1, 0, 1, 1, 0]


def test_diverged_world_is_reset_and_counted_others_bit_identical():
    spec = SnakeSpec()
    clean, hit = LocalReachEnv(spec, num_envs=6, seed=2), LocalReachEnv(spec, num_envs=6, seed=2)
    gen = torch.Generator().manual_seed(0)
    for t in range(6):
        a = torch.randn(6, 6, generator=gen)
        if t == 3:
            hit.sim.joint_qd[4] = float("nan")  # world 4 blows up
        o1, r1, d1, e1 = clean.step(a)
        o2, r2, d2, e2 = hit.step(a)
        bad = t == 3
        assert float(e2["log"]["/diverged_worlds"]) == (1.0 if bad else 0.0)
        assert float(e1["log"]["/diverged_worlds"]) == 0.0
        assert torch.isfinite(o2["policy"]).all() and torch.isfinite(r2).all()
        keep = torch.arange(6) != 4
        assert torch.equal(o1["policy"][keep], o2["policy"][keep]) and torch.equal(r1[keep], r2[keep])
        assert bool(d2[4]) == bad and not bool(e2["time_outs"][4])  # done, never a time-out
        if bad:
            assert r2[4] == 0.0 and hit.episode_length_buf[4] == 0
    assert hit.diverged_total == 1 and clean.diverged_total == 0


def test_run_episodes_counts_a_diverged_world_as_a_failure():
    from modsnake_warp.evaluate import run_episodes

    env = LocalReachEnv(SnakeSpec(), num_envs=4, seed=1)
    calls = [0]

    def act(obs):
        calls[0] += 1
        if calls[0] == 10:
            env.sim.joint_q[2, 0] = float("inf")
        return torch.zeros(4, 6)

    res = run_episodes(env, act)
    assert res["episodes"] == 4 and res["diverged_episodes"] == 1
    assert res["final_distance_m"][2] == float("inf")
    assert all(np.isfinite(res["final_distance_m"][w]) for w in (0, 1, 3))


def test_ppo_loop_stops_on_nan_from_the_env():
    from modsnake_warp.train.ppo import PPOTrainer
    from modsnake_warp.train.presets import load_preset

    env = LocalReachEnv(SnakeSpec(), num_envs=8, seed=0)
    step = env.step

    def poisoned(actions):
        obs, rew, done, extras = step(actions)
        obs["policy"][0, 0] = float("nan")  # a NaN the env's own check does not see (not from the sim state)
        return obs, rew, done, extras

    env.step = poisoned
    runner = {**load_preset("local")["runner"], "num_steps_per_env": 2}
    with pytest.raises(ValueError, match="contains NaN"):
        PPOTrainer(env, runner).learn(1)


def test_featherstone_refuses_substeps_that_go_nan():
    # Measured (benchmarks/stability.py, docs/benchmarks.md): at the default spec 8 substeps went NaN.
    with pytest.raises(SpecError, match=r"SnakeSpec.substeps: 8 .*allowed: substeps >= 10"):
        SnakeSpec.variant("inertia_armature", substeps=8).check_explicit_stability("featherstone", 8)
    SnakeSpec.variant("inertia_armature").check_explicit_stability("featherstone", 10)
    SnakeSpec(n=1).check_explicit_stability("featherstone", 10)  # one servo fold: fine


def test_featherstone_refuses_the_servo_snake_of_several_folds():
    with pytest.raises(SpecError, match="SnakeSpec.solver: 'featherstone' applies the drives explicitly and goes NaN"):
        Sim(SnakeSpec(solver="featherstone"), num_worlds=1)


def test_nan_theta_is_zero_not_minus_one(tiny_local_dir):
    from modsnake_warp.envs import ReuseEnv
    from modsnake_warp.policy_io import load_policy_dir

    env = ReuseEnv(SnakeSpec(), load_policy_dir(tiny_local_dir), num_envs=3, seed=0)
    a = torch.full((3, env.num_actions), 0.5)
    a[1, :4] = float("nan")
    obs, rew, _, _ = env.step(a)
    want = a.clone()
    want[1, :4] = 0.0  # NaN -> 0 (the anchor itself), not the clamp's -1
    assert torch.equal(env.theta, want)
    assert torch.isfinite(obs["policy"]).all() and torch.isfinite(rew).all()
