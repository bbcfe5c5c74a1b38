"""The Gymnasium interface (modsnake_warp.envs.gym): Gymnasium's own env checker on a one-world view, a
fixed-seed rollout equal to the rsl-rl env's step for step, truncation vs termination, seeding, the ids."""

import numpy as np
import pytest
import torch

gym = pytest.importorskip("gymnasium")
snake_gym = pytest.importorskip("modsnake_warp.envs.gym")

from modsnake_warp import SnakeSpec  # noqa: E402
from modsnake_warp.envs import FlatEnv, LocalReachEnv, ReachConfig  # noqa: E402
from modsnake_warp.train.presets import load_preset  # noqa: E402

SHORT = {"episode_s": 0.2}  # 10 control steps per episode of one fold, 20 of two


@pytest.mark.parametrize("stage", ["local", "flat", "global"])
def test_gymnasium_env_checker_passes_on_one_world(stage, tiny_local_dir):
    from gymnasium.utils.env_checker import check_env

    kw = {"reach": SHORT, "spec": {"n": 2} if stage != "local" else {}}
    if stage == "global":  # theta every control step: the preset's 1 s hold does not divide this short episode
        kw.update(local=tiny_local_dir, reuse={"decimation": 1})
    env = snake_gym.SnakeEnv(stage, **kw)
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=3)
    T = 10 if stage == "local" else 20  # 0.2 s per fold
    for t in range(T):
        obs, rew, term, trunc, info = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs) and isinstance(rew, float)
        assert trunc == (t == T - 1) and not term
    assert set(info) == {"success", "final_distance"}  # the task's time-out
    env.close()


def test_a_fixed_seed_rollout_equals_the_rsl_rl_envs_step_for_step():
    reach = ReachConfig.from_dict({**load_preset("local")["reach"], **SHORT})
    ref = LocalReachEnv(SnakeSpec(n=1), reach, num_envs=8, seed=11)
    vec = snake_gym.SnakeVectorEnv("local", 8, reach=SHORT, seed=11)
    obs, _ = vec.reset()
    ref_obs = ref.get_observations()["policy"].numpy()
    np.testing.assert_array_equal(obs, ref_obs)
    g = torch.Generator().manual_seed(0)
    for t in range(25):  # two and a half episodes, through two auto-resets
        a = torch.randn(8, 6, generator=g)
        o1, r1, d1, e1 = ref.step(a.clone())
        o2, r2, term, trunc, infos = vec.step(a.numpy())
        np.testing.assert_array_equal(o2, o1["policy"].numpy())
        np.testing.assert_array_equal(r2, r1.numpy().astype(np.float64))
        np.testing.assert_array_equal(trunc, e1["time_outs"].numpy())
        np.testing.assert_array_equal(term | trunc, d1.numpy())
        if (t + 1) % 10 == 0:
            assert trunc.all() and not term.any()
            fin = infos["final_info"]
            np.testing.assert_array_equal(fin["success"], ref.last_final_dist.numpy() < reach.success_threshold)
            assert infos["final_obs"].shape == (8, vec.single_observation_space.shape[0])
            assert not np.array_equal(infos["final_obs"], o2)  # the ended episode's last obs, not the new first
        else:
            assert "final_obs" not in infos


def test_seeding_reproduces_goals_and_none_moves_on():
    vec = snake_gym.SnakeVectorEnv("flat", 4, spec={"n": 2}, reach=SHORT)
    a, _ = vec.reset(seed=5)
    b, _ = vec.reset(seed=5)
    c, _ = vec.reset(seed=6)
    d, _ = vec.reset()
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c) and not np.array_equal(c, d)
    ref = FlatEnv(SnakeSpec(n=2), ReachConfig.from_dict({**load_preset("flat")["reach"], **SHORT}), num_envs=4, seed=5)
    np.testing.assert_array_equal(a, ref.get_observations()["policy"].numpy())


def test_registered_ids_and_their_kwargs(tiny_local_dir):
    gym.register_envs(snake_gym)
    assert set(snake_gym.IDS) <= set(gym.registry)
    vec = gym.make_vec("ModSnake-Reach-Reuse-v0", num_envs=3, vectorization_mode="vector_entry_point",
                       local=tiny_local_dir, spec={"n": 3}, reuse={"theta": "subgoal"}, torch_arrays=True)
    obs, _ = vec.reset(seed=0)
    assert isinstance(obs, torch.Tensor) and obs.shape == (3, vec.single_observation_space.shape[0])
    # the global preset's task: theta (3 numbers, a sub-goal) on each of the 3 folds
    assert vec.single_action_space.shape == (9,) and vec.single_action_space.high.max() == 1.0
    env = gym.make("ModSnake-Reach-Fold-v0")
    assert env.action_space.shape == (6,)
    from modsnake_warp.validate import ConfigError

    with pytest.raises(ConfigError, match=r"local: missing"):
        gym.make("ModSnake-Reach-Reuse-v0")
    with pytest.raises(ConfigError, match=r"ReuseConfig.decimation: 25 does not divide the episode's 20 control"):
        gym.make("ModSnake-Reach-Reuse-v0", local=tiny_local_dir, reach=SHORT)  # one line, not a traceback
    with pytest.raises(ConfigError, match=r"ReachConfig.episode_s"):
        gym.make("ModSnake-Reach-Fold-v0", reach={"episode_s": -1.0})
