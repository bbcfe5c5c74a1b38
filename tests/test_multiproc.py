"""ProcessVecEnv: worlds split over worker processes behave exactly like the single-process envs they hold."""

import pytest
import torch

from modsnake_warp import SnakeSpec
from modsnake_warp.envs import FlatEnv
from modsnake_warp.envs.multiproc import SEED_STRIDE, EnvFactory, ProcessVecEnv
from modsnake_warp.validate import ConfigError


def test_two_processes_equal_two_single_process_envs():
    spec = SnakeSpec()
    config = {"reach": {}}
    env = ProcessVecEnv(EnvFactory("flat", spec.to_dict(), config, seed=3), num_envs=5, processes=2)
    try:
        # Rank 0 holds worlds 0..2 with the env's seed, rank 1 worlds 3..4 with seed + SEED_STRIDE.
        refs = [FlatEnv(spec, num_envs=3, seed=3), FlatEnv(spec, num_envs=2, seed=3 + SEED_STRIDE)]
        assert env.num_actions == 12 and env.max_episode_length == refs[0].max_episode_length
        want = torch.cat([r.get_observations()["policy"] for r in refs])
        assert torch.equal(env.get_observations()["policy"], want)
        g = torch.Generator().manual_seed(0)
        for t in range(refs[0].max_episode_length + 2):  # through an episode end and its resets
            a = 2 * torch.rand(5, 12, generator=g) - 1
            obs, rew, done, extras = env.step(a)
            outs = [refs[0].step(a[:3]), refs[1].step(a[3:])]
            assert torch.equal(obs["policy"], torch.cat([o[0]["policy"] for o in outs])), t
            assert torch.equal(rew, torch.cat([o[1] for o in outs])) and torch.equal(done, torch.cat([o[2] for o in outs]))
            if bool(done.any()):
                ok = torch.cat([r.last_final_dist for r in refs]) < refs[0].cfg.success_threshold  # pyright: ignore[reportAttributeAccessIssue]
                assert float(extras["log"]["/success_rate"]) == pytest.approx(float(ok.float().mean()))
        assert torch.equal(env.episode_length_buf, torch.cat([r.episode_length_buf for r in refs]))
    finally:
        env.close()


def test_process_count_is_checked():
    with pytest.raises(ConfigError, match=r"processes: got 4, allowed: 2..3"):
        ProcessVecEnv(EnvFactory("flat", SnakeSpec().to_dict(), {"reach": {}}, seed=0), num_envs=3, processes=4)


def test_a_failing_worker_raises_with_its_traceback():
    # a config without its "reach" section: a KeyError inside the worker, not a setting it refuses
    with pytest.raises(RuntimeError, match="(?s)worker 0 failed.*KeyError: 'reach'"):
        ProcessVecEnv(EnvFactory("flat", SnakeSpec().to_dict(), {}, seed=0), num_envs=2, processes=2)


def test_a_bad_setting_in_a_worker_is_the_same_one_line_config_error():
    """A setting the env refuses when a worker builds it comes back as that ConfigError (its one line, as on one
    process), not as a worker's traceback."""
    from modsnake_warp.envs import ReachConfig

    with pytest.raises(ConfigError) as one:
        ReachConfig.from_dict({"episode_s": -1.0})
    with pytest.raises(ConfigError) as worker:
        ProcessVecEnv(EnvFactory("flat", SnakeSpec().to_dict(), {"reach": {"episode_s": -1.0}}, seed=0), num_envs=2,
                      processes=2)
    assert str(worker.value) == str(one.value) and "\n" not in str(worker.value)


def test_a_stage_trains_on_two_processes(tmp_path, capsys):
    import json
    import os

    from modsnake_warp.cli import main

    out = str(tmp_path / "flat2")
    argv = ["train", "flat", "--out", out, "--num-envs", "4", "--iterations", "2", "--set", "processes=2",
            "--set", "eval_episodes=4", "--set", "eval_every=0"]
    assert main(argv) == 0
    assert "4 worlds in 2 processes" in capsys.readouterr().out
    m = json.load(open(os.path.join(out, "metrics.json")))
    assert m["env_steps"] == 2 * 4 * 24 and m["eval_episodes"] == 4
    assert main([*argv[:-6], "--set", "processes=5"]) == 2
    assert "preset.processes: got 5, allowed: 1..4" in capsys.readouterr().err


@pytest.mark.parametrize("stage", ["flat", "global"])
def test_an_evaluation_env_on_two_processes_judges_the_one_process_goals(stage, tiny_local_dir):
    """An evaluation factory's workers draw slices of one goal stream: run_episodes on 2 processes gives the goals,
    and the final distances, of the single-process evaluation env (evaluate.run_episodes, a fixed linear policy;
    layer 2 runs the frozen fold in each worker on its own rows, equal to float rounding)."""
    from modsnake_warp.envs.stages import build_env
    from modsnake_warp.evaluate import run_episodes
    from modsnake_warp.policy_io import load_policy_dir
    from modsnake_warp.train.driver import resolve_preset

    spec = SnakeSpec(n=2)
    preset = resolve_preset(stage, {})
    config = {"reach": preset["reach"], **({"reuse": preset["reuse"]} if stage == "global" else {})}
    local = load_policy_dir(tiny_local_dir) if stage == "global" else None
    ref = build_env(stage, spec, config, 7, "cpu", 11, local, held_out=True)
    env = ProcessVecEnv(EnvFactory(stage, spec.to_dict(), config, seed=11, evaluation=True,
                                   local_dir=tiny_local_dir if local else None), num_envs=7, processes=2)
    try:
        w = torch.randn(ref.get_observations()["policy"].shape[1], ref.num_actions,
                        generator=torch.Generator().manual_seed(1))

        def act(obs):
            return torch.tanh(obs["policy"] @ w)

        got, want = run_episodes(env, act), run_episodes(ref, act)
        assert env.cfg == ref.cfg and env.spec == ref.spec
        assert torch.equal(env.restart()["policy"], ref.restart()["policy"])
        assert torch.equal(env.goal_in_mount(), ref.goal_in_mount())
        torch.testing.assert_close(torch.tensor(got["final_distance_m"]), torch.tensor(want["final_distance_m"]),
                                   atol=1e-5, rtol=0)
        assert got["success_rate"] == want["success_rate"]
    finally:
        env.close()
