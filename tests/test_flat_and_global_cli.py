"""FlatEnv (the single-policy baseline) and the global / flat stages through the CLI."""

import dataclasses
import json
import os

import pytest
import torch
from numpy.testing import assert_allclose

from modsnake_warp import SnakeSpec
from modsnake_warp.cli import main
from modsnake_warp.envs import FlatEnv, ReuseConfig, ReuseEnv
from modsnake_warp.envs.stages import policy_env
from modsnake_warp.policy_io import load_policy_dir

TINY = ["--num-envs", "8", "--iterations", "2", "--set", "eval_episodes=8", "--set", "eval_every=1"]


def test_flat_env_contract_and_same_goals_as_reuse(tiny_local_dir, device):
    flat = FlatEnv(SnakeSpec(), num_envs=6, device=device, seed=4)
    reuse = ReuseEnv(SnakeSpec(), load_policy_dir(tiny_local_dir, device), num_envs=6, device=device, seed=4)
    assert torch.equal(flat.goal_world(), reuse.goal_world()), "same goal stream for both methods"
    assert flat.num_actions == 12 and flat.max_episode_length == 200  # 2 s per fold
    before = flat.sim.command.clone().cpu()
    a = torch.randn(6, 12, generator=torch.Generator().manual_seed(0)) * 2
    obs, rew, done, extras = flat.step(a.to(flat.device))
    want = (before + 0.1 * a.clamp(-1, 1)).clamp(-1.45, 1.45)
    assert_allclose(flat.sim.command.cpu().numpy(), want.numpy(), atol=1e-6)
    # The previous action sits in the observation's last n*k slots.
    assert_allclose(obs["policy"][:, -12:].cpu().numpy(), a.clamp(-1, 1).numpy(), atol=1e-6)
    assert obs["policy"].shape == (6, flat.obs_dim) and rew.shape == (6,) and torch.isfinite(rew).all()
    assert "/reward/distance" in extras["log"]


def test_episode_length_grows_per_fold_alike_for_flat_and_reuse(tiny_local_dir):
    """An n-fold episode lasts episode_s * (1 + (n - 1) * episode_fold_scale) for every method; the step that reaches it
    ends the episode (a time-out), and not one step earlier."""
    from modsnake_warp.envs import ReachConfig

    task = ReachConfig(episode_s=0.2, episode_fold_scale=0.5)  # 3 folds: 0.4 s = 20 control steps at 50 Hz
    flat = FlatEnv(SnakeSpec(n=3), task=task, num_envs=2, seed=0)
    reuse = ReuseEnv(SnakeSpec(n=3), load_policy_dir(tiny_local_dir), task=task, num_envs=2, seed=0)
    for env in (flat, reuse):
        assert env.max_episode_length == 20
        for t in range(20):
            _, _, done, extras = env.step(torch.zeros(2, env.num_actions))
            assert bool(done.any()) == (t == 19) and bool(extras["time_outs"].all()) == (t == 19)
    assert task.episode_steps(50.0) == 10 and task.episode_steps(50.0, 2) == 15  # one fold: episode_s
    old = ReachConfig().to_dict()
    del old["episode_fold_scale"]
    assert ReachConfig.from_saved(old).episode_fold_scale == 0.0  # runs saved before it: fixed episodes


@pytest.fixture(scope="module")
def global_dir(tiny_local_dir, tmp_path_factory):
    out = str(tmp_path_factory.mktemp("global"))
    assert main(["train", "global", "--local", tiny_local_dir, "--out", out, *TINY]) == 0
    return out


def test_global_dir_is_self_contained_and_evaluates(global_dir, capsys):
    for name in ("model.pt", "policy.pt", "spec.json", "config.json", "metrics.json", "local/policy.pt"):
        assert os.path.isfile(os.path.join(global_dir, name)), name
    m = json.load(open(os.path.join(global_dir, "metrics.json")))
    # Env steps are simulator control steps: worlds x steps per env x decimation per iteration (the global preset
    # on 2 folds: 8 steps of 25 control steps).
    assert m["stage"] == "global" and m["env_steps"] == 2 * 8 * 8 * 25 and m["local_env_steps"] == 2 * 16 * 24
    # The run trained with today's defaults (the taper among them; the global preset's detour theta: every fold
    # below 4 folds, the last from 4 on, held 25 control steps below 8 folds, the first 3/4 of the episode) and says
    # so in full in its config.json.
    saved = json.load(open(os.path.join(global_dir, "config.json")))["reuse"]
    assert saved == {**ReuseConfig().to_dict(), "theta_folds": 0, "theta_last_from": 4, "decimation": 25,
                     "theta_until": 0.75}
    capsys.readouterr()
    assert main(["eval", "--policy", global_dir, "--episodes", "6", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["stage"] == "global" and res["episodes"] == 6


def test_global_validates_its_start_which_is_theta_zero(global_dir, tiny_local_dir):
    """The first validation (iteration 0, before any update) is theta = 0's: the same final distances as an episode
    of the env stepped with zero actions on the validation goals."""
    from modsnake_warp.evaluate import VALIDATION_SEED, run_episodes

    first = json.load(open(os.path.join(global_dir, "metrics.json")))["history"][0]
    assert (first["iteration"], first["env_steps"]) == (0, 0)
    env = ReuseEnv(SnakeSpec(), load_policy_dir(tiny_local_dir), num_envs=8, seed=VALIDATION_SEED)
    zero = run_episodes(env, lambda obs: torch.zeros(8, env.num_actions))
    assert first["success_rate"] == zero["success_rate"]
    assert first["mean_final_distance_m"] == pytest.approx(zero["mean_final_distance_m"], rel=1e-6)


def test_global_eval_refuses_other_n(global_dir, capsys):
    assert main(["eval", "--policy", global_dir, "--set", "spec.n=3"]) == 2
    assert "SnakeSpec.n is 3 here but the policy was trained for n=2" in capsys.readouterr().err


def test_same_local_policy_serves_n_3_and_4(tiny_local_dir, tmp_path):
    for n in (3, 4):
        out = str(tmp_path / f"g{n}")
        assert main(["train", "global", "--local", tiny_local_dir, "--out", out, "--set", f"spec.n={n}", *TINY]) == 0
        assert json.load(open(os.path.join(out, "spec.json")))["n"] == n


def test_flat_stage_trains_and_bad_local_flags(tmp_path, tiny_local_dir, capsys):
    out = str(tmp_path / "flat")
    assert main(["train", "flat", "--out", out, *TINY]) == 0
    m = json.load(open(os.path.join(out, "metrics.json")))
    assert m["stage"] == "flat" and m["env_steps"] == 2 * 8 * 24
    capsys.readouterr()
    assert main(["train", "flat", "--local", tiny_local_dir, "--out", out]) == 2
    assert "--local: only for 'train global'" in capsys.readouterr().err
    assert main(["train", "global", "--out", str(tmp_path / "g")]) == 2
    assert "--local: missing" in capsys.readouterr().err
    assert main(["train", "global", "--local", out, "--out", str(tmp_path / "g2")]) == 2
    assert "holds a 'flat' policy" in capsys.readouterr().err


def test_a_run_saved_before_the_taper_evaluates_and_resumes_as_it_trained(global_dir, tmp_path, capsys):
    import shutil

    old = str(tmp_path / "old")
    shutil.copytree(global_dir, old)
    path = os.path.join(old, "config.json")
    config = json.load(open(path))
    del config["reuse"]["taper"]  # what every run wrote before the taper existed
    json.dump(config, open(path, "w"))
    pol = load_policy_dir(old)
    env = policy_env(pol, pol.spec, 2, "cpu", 0)  # what eval, export-usd and render run it in
    assert env.reuse.taper == 0.0  # as it trained, not today's default
    capsys.readouterr()
    local = os.path.join(old, "local")
    assert main(["train", "global", "--local", local, "--out", old, "--resume", *TINY]) == 2
    err = capsys.readouterr().err
    assert "--resume" in err and "reuse.taper=0.2" in err and "--set reuse.taper=0.0" in err
    assert main(["train", "global", "--local", local, "--out", old, "--resume", *TINY,
                 "--set", "reuse.taper=0.0"]) == 0


def test_a_run_saved_before_mixed_precision_resumes_as_it_trained(global_dir, tmp_path, capsys):
    """runner.algorithm.use_mixed_precision joined the presets after runs were saved: such a run resumes (it trained
    in float32, today's default), and a resume that turns it on is refused in one line naming the key."""
    import shutil

    old = str(tmp_path / "old")
    shutil.copytree(global_dir, old)
    path = os.path.join(old, "config.json")
    config = json.load(open(path))
    del config["preset"]["runner"]["algorithm"]["use_mixed_precision"]  # what every run wrote before it existed
    json.dump(config, open(path, "w"))
    local = os.path.join(old, "local")
    capsys.readouterr()
    assert main(["train", "global", "--local", local, "--out", old, "--resume", *TINY,
                 "--set", "runner.algorithm.use_mixed_precision=true"]) == 2
    assert "runner.algorithm.use_mixed_precision=False" in capsys.readouterr().err
    assert main(["train", "global", "--local", local, "--out", old, "--resume", *TINY]) == 0


def test_layer2_records_the_processes_auto_chose_and_old_runs_resume_on_one(global_dir, tmp_path, capsys):
    """The global preset's processes "auto": config.json records the number the run stepped its worlds on (the
    usable cores, at most 2, counted here on their own); a run saved with 1 process resumes under "auto" on 1."""
    import shutil

    want = min(2, len(os.sched_getaffinity(0)), 8)
    assert json.load(open(os.path.join(global_dir, "config.json")))["preset"]["processes"] == want
    old = str(tmp_path / "one")
    shutil.copytree(global_dir, old)
    path = os.path.join(old, "config.json")
    config = json.load(open(path))
    config["preset"]["processes"] = 1  # what every layer-2 run wrote before "auto"
    json.dump(config, open(path, "w"))
    capsys.readouterr()
    assert main(["train", "global", "--local", os.path.join(old, "local"), "--out", old, "--resume", *TINY]) == 0
    assert " in 2 processes" not in capsys.readouterr().out
    assert json.load(open(path))["preset"]["processes"] == 1


def test_replay_missed_restarts_worlds_on_goals_they_missed_in_both_frames():
    """ReachConfig.replay_missed = 1: after a time-out in which every world missed (straight arm, zero actions),
    each world's new goal is one of the missed goals, in the mount and the world frame together; without it the
    goal stream goes on to new goals. Held-out evaluation never replays; a share outside 0..1, or one on the one-fold
    stage (which has no such replay), is refused."""
    from modsnake_warp.envs import ReachConfig
    from modsnake_warp.validate import ConfigError

    task = ReachConfig(episode_s=0.1)  # 2 folds: 0.2 s = 10 control steps
    envs = {p: FlatEnv(SnakeSpec(), task=dataclasses.replace(task, replay_missed=p), num_envs=5, seed=3)
            for p in (0.0, 1.0)}
    zero = torch.zeros(5, 12)
    for _ in range(envs[0.0].max_episode_length - 1):
        for env in envs.values():
            env.step(zero)
    before = {p: (e.goal_in_mount().clone(), e.goal_world().clone()) for p, e in envs.items()}
    assert torch.equal(before[0.0][0], before[1.0][0])  # the same goals until the replay starts
    for env in envs.values():
        _, _, done, _ = env.step(zero)
        assert bool(done.all()) and bool((env.last_final_dist >= task.success_threshold).all())
    mount, world = before[1.0]
    for w in range(5):
        same = [j for j in range(5) if torch.equal(envs[1.0].goal_in_mount()[w], mount[j])]
        assert same and torch.equal(envs[1.0].goal_world()[w], world[same[0]]), w
        assert not any(torch.equal(envs[0.0].goal_in_mount()[w], mount[j]) for j in range(5)), w
    assert ReachConfig(replay_missed=0.5).held_out().replay_missed == 0.0
    with pytest.raises(ConfigError, match="ReachConfig.replay_missed"):
        ReachConfig(replay_missed=1.5)
    from modsnake_warp.envs.stages import build_env

    with pytest.raises(ConfigError, match="ReachConfig.replay_missed: got 0.5 for stage 'local'"):  # not silently ignored
        build_env("local", SnakeSpec(n=1), {"reach": ReachConfig(replay_missed=0.5).to_dict()}, 2, "cpu", 0)


@pytest.mark.parametrize("stage", ["flat", "global"])
def test_observe_phase_appends_the_elapsed_share_of_each_worlds_episode(tiny_local_dir, stage, tmp_path, capsys):
    """ReachConfig.observe_phase: the n-fold envs' observation gains one last column, every world's elapsed steps
    over its episode's, counted here step by step (0 after a reset, 1 in the final observation of a time-out); the
    other columns are those of the same env without it. Refused on the one-fold stage, for a non-bool, and with the
    fold-shared actor (which splits the row into folds); a run saved before the field loads without it."""
    from modsnake_warp.envs import ReachConfig
    from modsnake_warp.envs.stages import build_env
    from modsnake_warp.policy_io import policy_io_sizes
    from modsnake_warp.validate import ConfigError

    task = ReachConfig(episode_s=0.1)  # 2 folds: 0.2 s = 10 control steps
    local = load_policy_dir(tiny_local_dir, "cpu")

    def make(phase):
        t = dataclasses.replace(task, observe_phase=phase)
        if stage == "flat":
            return FlatEnv(SnakeSpec(), task=t, num_envs=3, seed=5)
        return ReuseEnv(SnakeSpec(), local, task=t, reuse=ReuseConfig(decimation=2), num_envs=3, seed=5)

    on, off = make(True), make(False)
    assert on.obs_dim == off.obs_dim + 1
    T = on.max_episode_length
    assert T == (10 if stage == "flat" else 5)
    rng = torch.Generator().manual_seed(1)
    o = on.get_observations()["policy"]
    assert torch.equal(o[:, -1], torch.zeros(3)) and torch.equal(o[:, :-1], off.get_observations()["policy"])
    for t in range(1, 2 * T + 2):
        a = torch.rand(3, on.num_actions, generator=rng) * 2 - 1
        (o, _, done, _), (o_off, _, _, _) = on.step(a), off.step(a)
        o, o_off = o["policy"], o_off["policy"]
        assert torch.equal(o[:, :-1], o_off), t
        assert_allclose(o[:, -1].numpy(), (t % T) / T, atol=1e-7, err_msg=str(t))
        assert bool(done.all()) == (t % T == 0)
        if t % T == 0:
            assert_allclose(on.final_obs[:, -1].numpy(), 1.0)
    assert policy_io_sizes(stage, SnakeSpec(), {"reach": on.cfg.to_dict(), "reuse": ReuseConfig().to_dict()})[0] \
        == on.obs_dim
    with pytest.raises(ConfigError, match="ReachConfig.observe_phase: got True for stage 'local'"):
        build_env("local", SnakeSpec(n=1), {"reach": ReachConfig(observe_phase=True).to_dict()}, 2, "cpu", 0)
    with pytest.raises(ConfigError, match="ReachConfig.observe_phase"):
        ReachConfig(observe_phase=1)  # type: ignore[arg-type]
    saved = ReachConfig().to_dict()
    del saved["observe_phase"]
    assert ReachConfig.from_saved(saved).observe_phase is False
    if stage == "global":
        assert main(["train", "global", "--local", tiny_local_dir, *TINY, "--set", "reach.observe_phase=true",
                     "--set", "runner.actor.class_name=FoldSharedMLPModel",
                     "--set", "runner.critic.class_name=FoldSharedMLPModel", "--set", "reuse.theta_last_from=0",
                     "--out", str(tmp_path / "g")]) == 2
        assert "--set reach.observe_phase: got True with runner.actor.class_name FoldSharedMLPModel" in \
            capsys.readouterr().err
        assert not (tmp_path / "g").exists()


def test_a_run_saved_before_the_fold_tiers_resumes_with_its_own_hold(global_dir, tmp_path, capsys):
    """The global preset's from_folds (and its 0.5 s hold) joined after runs were saved with a 1 s hold and no
    tiers: such a run resumes when its hold is given, and without it is refused in one line naming the setting."""
    import shutil

    old = str(tmp_path / "old")
    shutil.copytree(global_dir, old)
    path = os.path.join(old, "config.json")
    config = json.load(open(path))
    del config["preset"]["from_folds"]  # what every run wrote before the tiers existed
    config["preset"]["reuse"]["decimation"] = config["reuse"]["decimation"] = 50  # and the hold of then
    config["preset"]["runner"]["num_steps_per_env"] = 4
    json.dump(config, open(path, "w"))
    local = os.path.join(old, "local")
    capsys.readouterr()
    assert main(["train", "global", "--local", local, "--out", old, "--resume", *TINY]) == 2
    err = capsys.readouterr().err
    assert "--resume" in err and "decimation" in err and "from_folds" not in err
    assert main(["train", "global", "--local", local, "--out", old, "--resume", *TINY, "--set", "reuse.decimation=50",
                 "--set", "runner.num_steps_per_env=4"]) == 0
