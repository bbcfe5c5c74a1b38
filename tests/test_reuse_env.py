"""ReuseEnv: theta decoding and per-fold observations against NumPy references, one batched local call over
num_envs * n rows, n as a parameter, and a local policy that stays frozen through global training."""

import os

import numpy as np
import pytest
import torch
from numpy.testing import assert_allclose
from reference import chain_frames, dls_step_reference, mounted

from modsnake_warp import SnakeSpec
from modsnake_warp.envs import ReachConfig, ReuseConfig, ReuseEnv
from modsnake_warp.policy_io import load_policy_dir
from modsnake_warp.validate import ConfigError


class CountingPolicy(torch.nn.Module):
    """Wraps the frozen policy and records the batch shapes it is called with."""

    def __init__(self, inner):
        super().__init__()
        self.inner, self.shapes = inner, []

    def forward(self, x):
        self.shapes.append(tuple(x.shape))
        return self.inner(x)


def world_frames(env, w):
    q = env.sim.joint_q[w].cpu().numpy().astype(np.float64)
    return chain_frames(env.spec, q)


def anchor_reference(g, n, i, mode, segment, reach=0.57):
    """The sub-goal anchor of fold i (of n), for the goal g seen from its base, the slow obvious way."""
    m = n - i
    if mode == "split":
        a = g / m
    elif m == 1:
        a = g.copy()
    else:
        d = np.linalg.norm(g)
        u = g / d
        if d >= m * segment:
            a = g / m
        else:
            rest = (m - 1) * segment
            x = np.clip((d * d + segment**2 - rest**2) / (2 * d), -segment, segment)
            h = np.sqrt(max(segment**2 - x * x, 0.0))
            side = np.array([1.0, 0.0, 0.0]) - u * u[0]  # toward the fold's own forward (+x) axis
            a = x * u + h * side / np.linalg.norm(side)
    if np.linalg.norm(a) > reach:
        a *= reach / np.linalg.norm(a)
    return a


def plan_reference(goal_mount, offsets, i, segment, reach=0.57):
    """Fold i's "plan" waypoint in the mount frame: elbow steps chained from the mount, each fold's offset added."""
    n, w = len(offsets), np.zeros(3)
    for j in range(i + 1):
        w = w + anchor_reference(goal_mount - w, n, j, "elbow", segment, reach) + offsets[j]
    return w


def ik_plan_reference(spec, goal_mount, iterations=100):
    """The "ik" anchor's waypoints [n, 3] (mount frame): the DLS loop from the straight start pose, then the fold
    tips of its angles (the env's defaults: damping 0.05 m, steps of at most 0.1 m, full gain)."""
    q = np.zeros(spec.dof)
    for _ in range(iterations):
        q = dls_step_reference(spec, q, goal_mount, 0.05, 0.1, 1.0, spec.target_low, spec.target_high)
    return np.array([T[:3, 3] for T in chain_frames(mounted(spec), q)[1]])


@pytest.mark.parametrize("theta,anchor", [("subgoal", "split"), ("subgoal_gain_residual", "elbow"),
                                          ("subgoal_gain", "elbow"), ("subgoal_residual", "plan"),
                                          ("subgoal", "ik")])
def test_theta_decoding_and_fold_observations_reference(tiny_local_dir, theta, anchor):
    local = load_policy_dir(tiny_local_dir)
    plan = {"plan_every": 0, "plan_iterations": 100} if anchor == "ik" else {}  # ik: one plan from the start pose
    cfg = ReuseConfig(theta=theta, decimation=1, anchor=anchor, segment=0.4, **plan)
    env = ReuseEnv(SnakeSpec(n=3), local, reuse=cfg, num_envs=4, seed=2)
    P = cfg.theta_per_fold(6)
    assert env.num_actions == 3 * P
    gen = torch.Generator().manual_seed(3)
    for _ in range(3):
        a = torch.randn(4, 3 * P, generator=gen) * 1.5
        env.step(a)
    # Decode the last theta again at the current pose (the env decodes every control step) and check the
    # kernel's sub-goals, gains and residuals against the NumPy reference at that pose.
    env.raw_theta.copy_(a)
    env._decode_theta(env._raw_theta)
    r = cfg
    th = a.clamp(-1, 1).numpy().reshape(4, 3, P)
    goal = env.goal_world().numpy()
    for w in range(4):
        bases, tips, _ = world_frames(env, w)
        for i in range(3):
            g = (np.linalg.inv(bases[i]) @ np.append(goal[w], 1.0))[:3]
            if anchor == "plan":  # the waypoint chained in the mount frame, seen from fold i's current base
                g0 = (np.linalg.inv(bases[0]) @ np.append(goal[w], 1.0))[:3]
                way = plan_reference(g0, r.subgoal_scale * th[w, :, :3], i, r.segment)
                want = (np.linalg.inv(bases[i]) @ bases[0] @ np.append(way, 1.0))[:3]
                if np.linalg.norm(want) > 0.57:  # pulled inside the fold's reach
                    want *= 0.57 / np.linalg.norm(want)
            elif anchor == "ik":  # the plan's fold tip, fixed in the world, seen from fold i's current base
                g0 = (np.linalg.inv(bases[0]) @ np.append(goal[w], 1.0))[:3]
                way = ik_plan_reference(env.spec, g0)[i]
                want = (np.linalg.inv(bases[i]) @ bases[0] @ np.append(way, 1.0))[:3]
                if np.linalg.norm(want) > 0.57:
                    want *= 0.57 / np.linalg.norm(want)
                want = want + r.subgoal_scale * th[w, i, :3]
            else:
                want = anchor_reference(g, 3, i, anchor, r.segment) + r.subgoal_scale * th[w, i, :3]
            assert_allclose(env.subgoal[w, i].numpy(), want, atol=1e-5 if anchor != "ik" else 2e-4)
            if r.has_gain:
                assert_allclose(env._gain.numpy()[w, i], 1 + r.gain_scale * th[w, i, 3], atol=1e-6)
            # Fold i's local observation: its joints, its tip and its sub-goal in its own base frame.
            env._observe_local()
            row = env.local_obs[w * 3 + i].numpy()
            tip = (np.linalg.inv(bases[i]) @ tips[i])[:3, 3]
            q = env.sim.joint_q[w, 6 * i: 6 * i + 6].numpy()
            assert_allclose(row[:6], q, atol=1e-6)
            assert_allclose(row[12:15], tip, atol=2e-5)
            assert_allclose(row[15:18], env.subgoal[w, i].numpy(), atol=1e-6)
            assert_allclose(row[18:21], env.subgoal[w, i].numpy() - tip, atol=2e-5)
    if r.has_residual:
        res = env._residual.numpy().reshape(4, 3, 6)
        assert_allclose(res, r.residual_scale * th[:, :, 3 + r.has_gain:], atol=1e-6)


def test_global_observation_reference(tiny_local_dir):
    env = ReuseEnv(SnakeSpec(), load_policy_dir(tiny_local_dir), num_envs=3, seed=1)
    env.step(torch.randn(3, env.num_actions))
    obs = env.get_observations()["policy"].numpy()
    goal_w = env.goal_world().numpy()
    for w in range(3):
        bases, tips, _ = world_frames(env, w)
        inv_mount = np.linalg.inv(bases[0])
        goal = (inv_mount @ np.append(goal_w[w], 1))[:3]
        tip = (inv_mount @ tips[-1])[:3, 3]
        assert_allclose(obs[w, :6], np.concatenate([goal, tip]), atol=2e-5)
        assert_allclose(obs[w, 6:9], goal - tip, atol=2e-5)
        assert_allclose(env.dist[w].item(), np.linalg.norm(goal - tip), atol=2e-5)
        for i in range(2):
            assert_allclose(obs[w, 12 + 6 * i: 15 + 6 * i], (inv_mount @ tips[i])[:3, 3], atol=2e-5)
            assert_allclose(obs[w, 15 + 6 * i: 18 + 6 * i], (np.linalg.inv(bases[i]) @ np.append(goal_w[w], 1))[:3],
                            atol=2e-5)


@pytest.mark.parametrize("n", [2, 3, 4])
def test_one_batched_local_call_over_all_folds(tiny_local_dir, n, device):
    local = load_policy_dir(tiny_local_dir, device)
    local.policy = CountingPolicy(local.policy)  # pyright: ignore[reportAttributeAccessIssue]  (a counting wrapper)
    env = ReuseEnv(SnakeSpec(n=n), local, reuse=ReuseConfig(decimation=5), num_envs=7, device=device, seed=0)
    obs, rew, done, extras = env.step(torch.zeros(7, env.num_actions, device=env.device))
    assert local.policy.shapes == [(7 * n, 30)] * 5
    assert obs["policy"].shape == (7, env.obs_dim) and rew.shape == (7,) and torch.isfinite(rew).all()
    assert env.max_episode_length == 20 * n and env.control_steps_per_step == 5  # 2 s per fold, 5 steps a theta
    assert "/reward/local_distance" in extras["log"] and "/subgoal_distance" in extras["log"]


def test_reuse_refuses_mismatched_fold_and_bad_decimation(tiny_local_dir):
    local = load_policy_dir(tiny_local_dir)
    with pytest.raises(ConfigError, match="SnakeSpec.k is 5 here"):
        ReuseEnv(SnakeSpec(k=5), local, num_envs=2)
    with pytest.raises(ConfigError, match="ReuseConfig.decimation: 7 does not divide the episode's 200"):
        ReuseEnv(SnakeSpec(), local, reuse=ReuseConfig(decimation=7), num_envs=2)
    with pytest.raises(ConfigError, match="ReuseConfig.theta: got 'gain'"):
        ReuseConfig(theta="gain")


def test_local_policy_stays_frozen_through_global_training(tiny_local_dir, tmp_path):
    from modsnake_warp.train.ppo import PPOTrainer
    from modsnake_warp.train.presets import load_preset

    local = load_policy_dir(tiny_local_dir)
    with open(os.path.join(tiny_local_dir, "policy.pt"), "rb") as f:
        file_before = f.read()
    before = {k: v.clone() for k, v in local.policy.state_dict().items()}
    env = ReuseEnv(SnakeSpec(), local, num_envs=16, seed=0)
    preset = load_preset("global")
    trainer = PPOTrainer(env, {**preset["runner"], "num_steps_per_env": 4})
    actor_before = [p.clone() for p in trainer.alg.actor.parameters()]
    trainer.learn(3)
    after = local.policy.state_dict()
    assert before.keys() == after.keys() and all(torch.equal(before[k], after[k]) for k in before)
    frozen = {id(p) for p in local.policy.parameters()}
    held = {id(p) for group in trainer.alg.optimizer.param_groups for p in group["params"]}
    assert frozen and not (frozen & held), "the global optimizer holds local-policy weights"
    assert any(not torch.equal(a, b) for a, b in zip(actor_before, trainer.alg.actor.parameters())), "global did not learn"
    assert not any(p.requires_grad for p in local.policy.parameters())
    # The policy file on disk is unchanged too, byte for byte.
    with open(os.path.join(tiny_local_dir, "policy.pt"), "rb") as f:
        assert f.read() == file_before and len(file_before) > 0


def test_theta_action_rate_acts_with_its_configured_weight(tiny_local_dir):
    from modsnake_warp.envs import ReachConfig

    # Only the global action-rate term: the reward of a global step is -w * |theta - theta_prev|^2, whatever
    # the decimation (theta is held over the global step's control steps; it was w / decimation before).
    task = ReachConfig(w_distance=0.0, w_proximity=0.0, w_progress=0.0, w_action_rate=0.3)
    cfg = ReuseConfig(decimation=5, w_local=0.0)
    env = ReuseEnv(SnakeSpec(), load_policy_dir(tiny_local_dir), task=task, reuse=cfg, num_envs=3, seed=0)
    gen = torch.Generator().manual_seed(1)
    prev = np.zeros((3, env.num_actions))
    for _ in range(3):
        a = torch.randn(3, env.num_actions, generator=gen) * 0.8
        _, rew, _, extras = env.step(a)
        th = a.clamp(-1, 1).numpy().astype(np.float64)
        want = -0.3 * ((th - prev) ** 2).sum(1)
        assert_allclose(rew.numpy(), want, rtol=1e-5, atol=1e-6)
        assert_allclose(float(extras["log"]["/reward/action_rate"]), want.mean(), rtol=1e-5)
        prev = th


def test_reuse_config_saved_before_taper_loads_without_it():
    old = ReuseConfig().to_dict()
    del old["taper"]
    assert ReuseConfig.from_saved(old).taper == 0.0  # what that run trained with, not today's default
    assert ReuseConfig.from_saved(ReuseConfig().to_dict()).taper == ReuseConfig().taper
    # A preset's partial "reuse" section gets today's defaults, taper included (a run saves it in full).
    assert ReuseConfig.from_dict({}).taper == ReuseConfig().taper > 0
    with pytest.raises(ConfigError, match="ReuseConfig.taper"):
        ReuseConfig(taper=-0.1)


class RecordingPolicy(torch.nn.Module):
    """Wraps the frozen policy and keeps its last input and output."""

    def __init__(self, inner):
        super().__init__()
        self.inner = inner

    def forward(self, x):
        self.x, self.y = x.clone(), self.inner(x).clone()
        return self.y


def test_env_applies_gain_taper_and_residual_to_the_local_action(tiny_local_dir):
    local = load_policy_dir(tiny_local_dir)
    cfg = ReuseConfig(theta="subgoal_gain_residual", taper=1.0)  # wide: the tiny policy's folds lie on both sides
    rec = RecordingPolicy(local.policy)
    local.policy = rec  # pyright: ignore[reportAttributeAccessIssue]  (a recording wrapper)
    env = ReuseEnv(SnakeSpec(n=3), local, reuse=cfg, num_envs=4, seed=5)
    gen = torch.Generator().manual_seed(6)
    for _ in range(3):
        a = torch.randn(4, env.num_actions, generator=gen)
        env.step(a)
    # The fold's distance to its sub-goal as the local policy saw it (its observation: tip 12:15, sub-goal 15:18).
    d = (rec.x[:, 15:18] - rec.x[:, 12:15]).norm(dim=1).numpy()
    th = a.clamp(-1, 1).numpy().reshape(4 * 3, -1)
    gain = 1 + cfg.gain_scale * th[:, 3]
    want = gain[:, None] * np.minimum(1.0, d / cfg.taper)[:, None] * rec.y.numpy() + cfg.residual_scale * th[:, 4:]
    assert (d < cfg.taper).any() and (d > cfg.taper).any()  # both sides of the taper are checked
    assert_allclose(env._raw_action.numpy().reshape(12, 6), want, atol=1e-5)


def plan_chords_reference(spec, q, goal_mount, iterations):
    """The ik_local anchor's plan: the DLS loop from ``q``, then each fold's tip in its own planned base frame."""
    for _ in range(iterations):
        q = dls_step_reference(spec, q, goal_mount, 0.05, 0.1, 1.0, spec.target_low, spec.target_high)
    bases, tips, _ = chain_frames(mounted(spec), q)
    return np.array([(np.linalg.inv(b) @ t)[:3, 3] for b, t in zip(bases, tips)])


def test_ik_local_anchor_replans_from_the_measured_angles(tiny_local_dir):
    """plan_every=1: after each control step the waypoints are the plan from the angles measured before it; the
    sub-goals are those chords (the last fold's: the goal seen from its current base) plus theta's offsets."""
    local = load_policy_dir(tiny_local_dir)
    cfg = ReuseConfig(theta="subgoal", anchor="ik_local", plan_every=1, plan_iterations=4)
    env = ReuseEnv(SnakeSpec(n=3), local, reuse=cfg, num_envs=3, seed=5)
    gen = torch.Generator().manual_seed(1)
    for _ in range(3):
        q_before = env.sim.joint_q.clone().double().numpy()
        a = torch.randn(3, env.num_actions, generator=gen)
        env.step(a)
    th = a.clamp(-1, 1).numpy().reshape(3, 3, 3)
    goal = env.goal_world().numpy()
    for w in range(3):
        bases, _, _ = chain_frames(env.spec, q_before[w])
        g0 = (np.linalg.inv(bases[0]) @ np.append(goal[w], 1.0))[:3]
        want_chords = plan_chords_reference(env.spec, q_before[w], g0, 4)
        assert_allclose(env.waypoint[w].numpy(), want_chords, atol=2e-4)
        # The sub-goals the last step's observations saw, decoded at the pose before its physics.
        for i in range(3):
            a_i = want_chords[i]
            if i == 2:
                a_i = (np.linalg.inv(bases[i]) @ np.append(goal[w], 1.0))[:3]
            if np.linalg.norm(a_i) > 0.57:
                a_i = a_i * 0.57 / np.linalg.norm(a_i)
            assert_allclose(env.subgoal[w, i].numpy(), a_i + cfg.subgoal_scale * th[w, i], atol=2e-4)


def test_ik_local_plan_every_counts_from_each_episode_start_and_masks_keep_other_worlds(tiny_local_dir):
    """plan_every=3: planned at the reset (step 0) and before control steps 3, 6, ...; not in between. A partial
    re-plan leaves the other worlds' plans as they were."""
    local = load_policy_dir(tiny_local_dir)
    cfg = ReuseConfig(theta="subgoal", anchor="ik_local", plan_every=3, plan_iterations=3)
    env = ReuseEnv(SnakeSpec(n=2), local, reuse=cfg, num_envs=2, seed=4)
    goal0 = [(np.linalg.inv(chain_frames(env.spec, np.zeros(12))[0][0]) @ np.append(g, 1.0))[:3]
             for g in env.goal_world().numpy()]
    gen = torch.Generator().manual_seed(2)
    q_at = []
    for t in range(5):
        q_at.append(env.sim.joint_q.clone().double().numpy())
        env.step(torch.randn(2, env.num_actions, generator=gen))
        planned_from = q_at[3] if t >= 3 else np.zeros((2, 12))  # the start pose is straight
        for w in range(2):
            want = plan_chords_reference(env.spec, planned_from[w], goal0[w], 3)
            assert_allclose(env.waypoint[w].numpy(), want, atol=2e-4)
    before = env.waypoint.clone()
    env._plan(torch.tensor([False, True]))
    assert torch.equal(env.waypoint[0], before[0])
    want = plan_chords_reference(env.spec, env.sim.joint_q[1].double().numpy(), goal0[1], 3)
    assert_allclose(env.waypoint[1].numpy(), want, atol=2e-4)


def test_plan_settings_and_the_taper_over_absolute_actions_are_refused(tmp_path):
    from modsnake_warp.train.driver import train_local

    for bad in ({"plan_every": -1}, {"plan_iterations": 0}, {"plan_every": 1.5}):
        with pytest.raises(ConfigError, match=f"ReuseConfig.{next(iter(bad))}"):
            ReuseConfig(**bad)
    out = str(tmp_path / "abs")
    train_local(out, overrides={"num_envs": 8, "iterations": 1, "eval_every": 0, "eval_episodes": 8,
                                "reach": {"action_mode": "absolute"}}, quiet=True)
    local = load_policy_dir(out)
    with pytest.raises(ConfigError, match="ReuseConfig.taper"):
        ReuseEnv(SnakeSpec(n=2), local, reuse=ReuseConfig(taper=0.2), num_envs=2)
    ReuseEnv(SnakeSpec(n=2), local, reuse=ReuseConfig(taper=0.0), num_envs=2)  # allowed without it


def test_theta_folds_steers_only_the_last_folds(tiny_local_dir):
    """theta_folds = 1 on 3 folds: an action of P numbers drives the snake exactly as the full theta [0, 0, a]."""
    local = load_policy_dir(tiny_local_dir)
    spec = SnakeSpec(n=3)
    last = ReuseEnv(spec, local, reuse=ReuseConfig(theta_folds=1), num_envs=4, seed=3)
    full = ReuseEnv(spec, local, num_envs=4, seed=3)
    P = full.num_actions // 3
    assert last.num_actions == P
    gen = torch.Generator().manual_seed(0)
    for _ in range(5):
        a = torch.rand(4, P, generator=gen) * 2 - 1
        obs_l, rew_l, _, _ = last.step(a)
        obs_f, rew_f, _, _ = full.step(torch.cat([torch.zeros(4, 2 * P), a], 1))
        assert torch.equal(obs_l["policy"], obs_f["policy"]) and torch.equal(rew_l, rew_f)
    assert torch.equal(last.theta[:, :2 * P], torch.zeros(4, 2 * P))
    with pytest.raises(ConfigError, match=r"ReuseConfig.theta_folds: got 4 on 3 folds, allowed: 0..3"):
        ReuseEnv(spec, local, reuse=ReuseConfig(theta_folds=4), num_envs=2)


def test_theta_last_from_steers_the_last_fold_from_that_many_folds_on(tiny_local_dir):
    """theta_last_from = 3: on 3 folds theta is the last fold's P numbers and drives the snake exactly as
    theta_folds = 1; on 2 folds it is every fold's; an explicit theta_folds wins."""
    local = load_policy_dir(tiny_local_dir)
    auto3 = ReuseEnv(SnakeSpec(n=3), local, reuse=ReuseConfig(theta_last_from=3), num_envs=4, seed=3)
    last3 = ReuseEnv(SnakeSpec(n=3), local, reuse=ReuseConfig(theta_folds=1), num_envs=4, seed=3)
    auto2 = ReuseEnv(SnakeSpec(n=2), local, reuse=ReuseConfig(theta_last_from=3), num_envs=4, seed=3)
    P = last3.num_actions
    assert auto3.num_actions == P and auto2.num_actions == 2 * P
    gen = torch.Generator().manual_seed(1)
    for _ in range(4):
        a = torch.rand(4, P, generator=gen) * 2 - 1
        obs_a, rew_a, _, _ = auto3.step(a)
        obs_l, rew_l, _, _ = last3.step(a)
        assert torch.equal(obs_a["policy"], obs_l["policy"]) and torch.equal(rew_a, rew_l)
    assert ReuseConfig(theta_folds=2, theta_last_from=3).steered_folds(3) == 2
    assert ReuseConfig(theta_last_from=4).steered_folds(3) == 3 and ReuseConfig().steered_folds(8) == 8
    with pytest.raises(ConfigError, match=r"ReuseConfig.theta_last_from: got -1, allowed: an integer in \[0, 1000\]"):
        ReuseConfig(theta_last_from=-1)


def test_theta_until_lets_theta_act_only_at_the_start_of_each_episode(tiny_local_dir):
    """theta_until = 3/16 of a 16-step episode: a theta held through the episode drives the snake exactly as the same
    theta for the first 3 control steps of each world's own episode and zero after, stepped by an env without the
    setting; world 0 restarts out of step with the others; with decimation 2 a global step straddling step 3 lets
    theta act in its first control step only."""
    local = load_policy_dir(tiny_local_dir)
    spec = SnakeSpec(n=2)
    task = ReachConfig(episode_s=0.16)  # 0.16 s per fold: 16 control steps at 50 Hz, the episodes restart below
    plain = ReuseEnv(spec, local, task=task, num_envs=3, seed=5)
    first = torch.tensor([True, False, False])
    for dec in (1, 2):
        early = ReuseEnv(spec, local, task=task, reuse=ReuseConfig(theta_until=3 / 16, decimation=dec), num_envs=3, seed=5)
        plain.restart()
        gen = torch.Generator().manual_seed(1)
        count = torch.zeros(3, dtype=torch.long)  # control steps of each world's own episode so far
        for t in range(early.max_episode_length + 3):
            if t == 2:  # world 0 starts a new episode in both envs, out of step with worlds 1 and 2
                early._reset(first)
                plain._reset(first)
                count[first] = 0
            a = torch.rand(3, early.num_actions, generator=gen) * 2 - 1
            obs_e, rew_e, _, _ = early.step(a)
            for _ in range(dec):
                obs_p, rew_p, _, _ = plain.step(torch.where((count < 3).unsqueeze(1), a, torch.zeros_like(a)))
                count += 1
            count[count >= 16] = 0  # the time-out restarts the episode
            assert torch.equal(obs_e["policy"], obs_p["policy"]), (dec, t)
            if dec == 1:
                assert torch.equal(rew_e, rew_p), t
    for bad in (0.0, 1.5):
        with pytest.raises(ConfigError, match=r"ReuseConfig.theta_until"):
            ReuseConfig(theta_until=bad)
    with pytest.raises(ConfigError, match=r"ReuseConfig.theta_until: got 0.01, less than one of the episode's 16"):
        ReuseEnv(spec, local, task=task, reuse=ReuseConfig(theta_until=0.01), num_envs=2)
