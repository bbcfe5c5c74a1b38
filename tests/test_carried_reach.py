"""CarriedReachEnv (layer 1 on a moving base) against the chain loop and the carrier's swing formula."""

import math

import numpy as np
import pytest
import torch
from numpy.testing import assert_allclose
from reference import chain_frames, transform7_to_matrix

from modsnake_warp import SnakeSpec
from modsnake_warp.envs import LocalReachEnv, ReachConfig
from modsnake_warp.envs.carried_reach import CarriedReachEnv
from modsnake_warp.envs.episodes import CARRIER_FREQUENCY_RANGE
from modsnake_warp.envs.stages import build_env
from modsnake_warp.validate import ConfigError


def test_fold_base_and_goal_at_the_carriers_start_pose(device):
    # goal_q_scale = 0 pins the fold's goal angles at 0: the goal is the straight fold's tip from its start base.
    spec = SnakeSpec()
    env = CarriedReachEnv(spec, ReachConfig(base_motion=0.3, goal_q_scale=0.0), num_envs=6, device=device, seed=2)
    k, L = spec.k, spec.link_length
    wave = env.wave.cpu().numpy()
    for w in range(env.num_envs):
        q = env.sim.joint_q[w].cpu().numpy().astype(np.float64)
        assert_allclose(q[:k], wave[w, :, 0], atol=1e-7)  # the carrier starts at its drawn pose
        assert_allclose(q[k:], 0.0, atol=1e-7)  # init_q_scale 0: the fold starts straight
        bases, tips, _ = chain_frames(env.spec, q)
        assert_allclose(transform7_to_matrix(env.sim.fold_base[w, 1].cpu().numpy()), bases[1], atol=2e-5)
        assert_allclose(env.goal_world()[w].cpu().numpy(), tips[1][:3, 3], atol=2e-5)
        assert_allclose(env.goal_in_mount()[w].cpu().numpy(), [k * L, 0.0, 0.0], atol=2e-5)
    assert_allclose(env.dist.cpu().numpy(), 0.0, atol=2e-5)
    lo, hi = spec.target_low, spec.target_high
    assert np.all((wave[..., 0] >= lo) & (wave[..., 0] <= hi))
    assert np.all(np.abs(wave[..., 1]) <= 0.3)
    assert np.all((wave[..., 2] >= CARRIER_FREQUENCY_RANGE[0]) & (wave[..., 2] <= CARRIER_FREQUENCY_RANGE[1]))
    assert len({tuple(np.round(wave[w, :, 0], 6)) for w in range(env.num_envs)}) == env.num_envs


def test_carrier_follows_its_swing_then_returns():
    spec = SnakeSpec()
    cfg = ReachConfig(base_motion=0.3, base_motion_s=0.5)
    env = CarriedReachEnv(spec, cfg, num_envs=4, seed=5)
    k = spec.k
    wave = env.wave.numpy().astype(np.float64)
    q0, amp, freq, phase = (wave[..., i] for i in range(4))
    start = env.sim.fold_base[:, 1, :3].clone()
    moved = 0.0
    for step in range(1, 46):
        env.step(torch.zeros(env.num_envs, k))
        t = step / spec.control_hz
        fade = max(0.0, 1.0 - t / cfg.base_motion_s)
        ref = q0 + amp * fade * (np.sin(2 * math.pi * freq * t + phase) - np.sin(phase))
        ref = np.clip(ref, spec.target_low, spec.target_high)
        assert_allclose(env.sim.command.view(4, 2, k)[:, 0].numpy(), ref, atol=1e-5)
        moved = max(moved, float((env.sim.fold_base[:, 1, :3] - start).norm(dim=1).max()))
    assert moved > 0.01  # the base really moved...
    back = float((env.sim.fold_base[:, 1, :3] - start).norm(dim=1).max())
    assert back < 2e-3, back  # ...and is back at its start pose 0.4 s after the swing ended


def test_local_stage_trains_on_the_carrier_and_evaluates_grounded():
    spec = SnakeSpec().fold()
    config = {"reach": ReachConfig(base_motion=0.2).to_dict()}
    assert type(build_env("local", spec, config, 2, "cpu", 0)) is CarriedReachEnv
    assert type(build_env("local", spec, config, 2, "cpu", 0, held_out=True)) is LocalReachEnv
    assert type(build_env("local", spec, {"reach": {}}, 2, "cpu", 0)) is LocalReachEnv


def test_base_motion_only_for_the_local_stage():
    config = {"reach": ReachConfig(base_motion=0.2).to_dict(), "reuse": {}}
    for stage in ("flat", "a3c"):
        with pytest.raises(ConfigError, match=f"ReachConfig.base_motion: got 0.2 for stage '{stage}', allowed: 0"):
            build_env(stage, SnakeSpec(), config, 2, "cpu", 0)


@pytest.mark.parametrize("bad, field", [({"base_motion": -0.1}, "base_motion"), ({"base_motion": 2.0}, "base_motion"),
                                        ({"base_motion_s": 0.0}, "base_motion_s"),
                                        ({"base_motion": 0.3, "base_motion_s": 2.5}, "base_motion_s")])
def test_base_motion_errors(bad, field):
    with pytest.raises(ConfigError, match=f"ReachConfig.{field}: got .* allowed"):
        ReachConfig(**bad)
