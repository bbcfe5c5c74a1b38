"""LocalReachEnv: the VecEnv contract, its kernels against NumPy references, and per-world goal streams."""

import numpy as np
import pytest
import torch
import warp as wp
from numpy.testing import assert_allclose
from reference import chain_frames, transform7_to_matrix

from modsnake_warp import SnakeSpec
from modsnake_warp.envs import LocalReachEnv, ReachConfig
from modsnake_warp.kernels.resets import launch_reset_reach_episodes
from modsnake_warp.kernels.rewards import REWARD_TERMS


def reference_obs(env, w, action):
    """Row w of the observation, rebuilt from the joint angles with the chain loop."""
    spec, cfg = env.spec, env.cfg
    q = env.sim.joint_q[w].cpu().numpy().astype(np.float64)
    qd = env.sim.joint_qd[w].cpu().numpy()
    _, tips, _ = chain_frames(spec, q)
    base = transform7_to_matrix(spec.base_pose)
    tip = (np.linalg.inv(base) @ tips[0])[:3, 3]
    goal = env.goal[w].cpu().numpy()
    err = goal - tip
    return np.concatenate([q, qd * cfg.qd_scale, tip, goal, err, np.tanh(err / cfg.err_scale), action]), tip, err


def test_contract_shapes_and_observation_reference(device):
    env = LocalReachEnv(SnakeSpec(), num_envs=8, device=device, seed=3)
    obs = env.get_observations()
    assert obs["policy"].shape == (8, 30) and obs["policy"].dtype == torch.float32
    assert env.num_actions == 6 and env.max_episode_length == 100
    gen = torch.Generator().manual_seed(0)
    for _ in range(5):
        a = torch.randn(8, 6, generator=gen).to(env.device)
        obs, rew, done, extras = env.step(a)
    assert rew.shape == (8,) and done.shape == (8,) and extras["time_outs"].shape == (8,)
    for key in [f"/reward/{t}" for t in REWARD_TERMS]:
        assert key in extras["log"]
    a = a.clamp(-1, 1).cpu().numpy()
    for w in range(8):
        want, tip, err = reference_obs(env, w, a[w])
        assert_allclose(obs["policy"][w].cpu().numpy(), want, atol=2e-5)
        assert_allclose(env.dist[w].item(), np.linalg.norm(err), atol=2e-5)
    assert torch.isfinite(obs["policy"]).all() and torch.isfinite(rew).all()


def test_reward_terms_reference():
    cfg = ReachConfig(w_progress=0.5, w_action_rate=0.01)
    env = LocalReachEnv(SnakeSpec(), cfg, num_envs=4, seed=1)
    gen = torch.Generator().manual_seed(1)
    a0 = torch.randn(4, 6, generator=gen)
    env.step(a0)
    d_prev = env.dist.clone()
    a1 = torch.randn(4, 6, generator=gen) * 2
    _, rew, _, extras = env.step(a1)
    d = env.dist
    rate = ((a1.clamp(-1, 1) - a0.clamp(-1, 1)) ** 2).sum(1)
    want = -d + (1 - torch.tanh(d / 0.01)) + 0.5 * (d_prev - d) - 0.01 * rate
    assert_allclose(rew.numpy(), want.numpy(), atol=1e-5)
    assert_allclose(extras["log"]["/reward/action_rate"].item(), (-0.01 * rate).mean().item(), atol=1e-6)


def test_actions_move_targets_by_scale_and_clip():
    env = LocalReachEnv(SnakeSpec(), num_envs=2, seed=0)
    before = env.sim.command.clone()
    a = torch.tensor([[0.5, -2.0, 0.0, 1.0, 0.2, -0.3]] * 2)
    env.step(a)
    want = (before + 0.1 * a.clamp(-1, 1)).clamp(env.spec.target_low, env.spec.target_high)
    assert_allclose(env.sim.command.numpy(), want.numpy(), atol=1e-6)


def test_time_outs_and_reset_at_episode_end():
    env = LocalReachEnv(SnakeSpec(), ReachConfig(episode_s=0.2), num_envs=4, seed=0)
    assert env.max_episode_length == 10
    goals = env.goal.clone()
    for t in range(10):
        _, _, done, extras = env.step(torch.zeros(4, 6))
        assert bool(done.all()) == (t == 9) and torch.equal(done, extras["time_outs"])
    assert "/success_rate" in extras["log"]
    assert (env.episode_length_buf == 0).all()
    assert not torch.allclose(env.goal, goals), "a new episode draws new goals"
    assert torch.allclose(env.sim.joint_q, torch.zeros(4, 6)) and torch.allclose(env.sim.joint_qd, torch.zeros(4, 6))
    env.restart()
    assert torch.equal(env.goal, goals), "restart replays the same goal stream"


def test_goal_stream_of_a_world_ignores_batch_size():
    a = LocalReachEnv(SnakeSpec(), num_envs=1, seed=7)
    b = LocalReachEnv(SnakeSpec(), num_envs=16, seed=7)
    c = LocalReachEnv(SnakeSpec(), num_envs=16, seed=8)
    assert torch.equal(a.goal[0], b.goal[0])
    assert not torch.equal(b.goal[0], c.goal[0])
    assert len({tuple(g.tolist()) for g in b.goal}) == 16


def test_reset_kernel_goal_is_forward_kinematics(device):
    # A degenerate range pins every drawn angle, so the goal must be the chain loop's tip at that angle.
    spec = SnakeSpec(n=1, k=5, axis_pattern=("z", "y", "x"))
    W, k = 3, spec.k
    z = lambda *s: wp.zeros(s, dtype=float, device=device)  # noqa: E731
    goal = wp.zeros((W, 1), dtype=wp.vec3, device=device)
    goal_world = wp.zeros(W, dtype=wp.vec3, device=device)
    mount = (0.1, -0.2, 0.3, 0.0, 0.6, 0.0, 0.8)
    episode = wp.zeros(W, dtype=wp.int32, device=device)
    q = z(W * k)
    launch_reset_reach_episodes(
        done=wp.array([1, 0, 1], dtype=wp.int32, device=device), seed=0,
        axes=wp.array([2, 1, 0, 2, 1], dtype=wp.int32, device=device), link_length=spec.link_length,
        goal_range=(0.3, 0.3), init_range=(-0.2, -0.2),
        joint_X_p=wp.array([mount] * (W * k), dtype=wp.transform, device=device), episode=episode, joint_q=q, joint_qd=z(W * k),
        command=z(W * k), joint_target=z(W * k), goal_in_base=goal, goal_world=goal_world, action=z(W * k), prev_action=z(W * k),
        device=device,
    )
    _, tips, _ = chain_frames(spec.replace(base_pose=(0, 0, 0, 0, 0, 0, 1)), [0.3] * k)
    assert_allclose(goal.numpy()[0, 0], tips[0][:3, 3], atol=1e-5)
    _, tips_w, _ = chain_frames(spec.replace(base_pose=mount), [0.3] * k)
    assert_allclose(goal_world.numpy()[2], tips_w[0][:3, 3], atol=1e-5)
    assert_allclose(goal.numpy()[1, 0], 0.0)
    assert_allclose(q.numpy().reshape(W, k)[[0, 2]], -0.2, atol=1e-7)
    assert episode.numpy().tolist() == [1, 0, 1]


@pytest.mark.parametrize("bad, field", [({"episode_s": 0}, "episode_s"), ({"action_mode": "torque"}, "action_mode"),
                                        ({"init_q_scale": 1.5}, "init_q_scale"), ({"w_distance": -1}, "w_distance")])
def test_reach_config_errors(bad, field):
    from modsnake_warp.validate import ConfigError

    with pytest.raises(ConfigError, match=f"ReachConfig.{field}: got .* allowed"):
        ReachConfig(**bad)
