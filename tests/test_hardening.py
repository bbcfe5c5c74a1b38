"""Issue 25's probes, each as a test of its class: values that used to crash deep inside (NaN runner numbers,
seeds past 64 bits), work without a bound (a hundred million goals, a billion seconds), resumes that rewrote a
run's record, policy files missing fields, argparse's abbreviations; and two faults: a NaN in one world's physics
mid-training, a comparison killed with SIGKILL and run again."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest
import torch

from modsnake_warp import SnakeSpec
from modsnake_warp.cli import main
from modsnake_warp.validate import ConfigError

TINY_ARGS = ["--num-envs", "16", "--iterations", "1", "--set", "eval_episodes=16", "--set", "eval_every=0"]


def cli_error(argv, capsys) -> str:
    """The one line ``modsnake ARGV`` prints on stderr, asserting exit code 2 and no traceback (ConfigError or
    argparse's own error)."""
    try:
        code = main(argv)
    except SystemExit as e:  # argparse: usage lines, then "prog: error: ..."
        code = e.code
        err = capsys.readouterr().err.strip().splitlines()[-1]
    else:
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0, err
    assert code == 2 and "Traceback" not in err, err
    return err


@pytest.mark.parametrize("key,value,pattern", [
    ("runner.algorithm.entropy_coef", float("nan"), r"entropy_coef: got nan, allowed: a finite number"),
    ("runner.algorithm.learning_rate", float("inf"), r"learning_rate: got inf, allowed: a finite number"),
    ("runner.algorithm.learning_rate", 0.0, r"learning_rate: got 0.0, allowed: > 0"),
    ("runner.algorithm.gamma", 1.5, r"gamma: got 1.5, allowed: \[0, 1\]"),
    ("runner.algorithm.num_mini_batches", 0, r"num_mini_batches: got 0, allowed: an integer in \[1, "),
    ("runner.algorithm.schedule", "cosine", r"schedule: got 'cosine', allowed: \('fixed', 'adaptive'\)"),
    ("runner.actor.hidden_dims", [], r"actor.hidden_dims: got \[\], allowed: a non-empty list"),
    ("runner.actor.activation", "relu6", r"actor.activation: got 'relu6'"),
    ("runner.actor.distribution_cfg.init_std", -1.0, r"init_std: got -1.0, allowed: > 0"),
    ("seed", "abc", r"preset.seed: got 'abc', allowed: an integer in \[0, 2000000000\]"),
    ("seed", 2**40, r"preset.seed: got 1099511627776, allowed: an integer in \[0, 2000000000\]"),
])
def test_every_runner_number_is_checked_before_anything_starts(key, value, pattern):
    from modsnake_warp.train.driver import resolve_preset

    node = over = {}
    parts = key.split(".")
    for p in parts[:-1]:
        node = node.setdefault(p, {})
    node[parts[-1]] = value
    with pytest.raises(ConfigError, match=pattern) as err:
        resolve_preset("local", over)
    assert "\n" not in str(err.value)


def test_seeds_are_checked_at_parse_time(tmp_path, capsys):
    for argv in (["train", "local", "--seed", "99999999999999999999"], ["eval", "--policy", "x", "--seed", "-1"],
                 ["export-usd", "--random", "--seed", "2000000001", "--out", str(tmp_path / "a.usda")],
                 ["render", "--random", "--seed", "1e3", "--out", str(tmp_path / "a.gif")]):
        err = cli_error(argv, capsys)
        assert "argument --seed: got" in err and "allowed: an integer in [0, 2000000000]" in err, err
    # a3c seeds its workers at seed * 1000 + worker, which must fit Warp's 32-bit seeds too
    assert "argument --seeds: got 3000000, allowed: an integer in [0, 2000000]" in \
        cli_error(["compare", "--seeds", "3000000"], capsys)
    assert not os.listdir(tmp_path)


def test_argparse_takes_no_abbreviation_and_names_a_flag_once(tmp_path, capsys):
    err = cli_error(["train", "local", "--num-env", "4"], capsys)
    assert "unrecognized arguments: --num-env 4" in err
    err = cli_error(["train", "local", "--num-envs", "0"], capsys)
    assert err.endswith("error: argument --num-envs: got 0, allowed: an integer >= 1"), err
    for argv in (["train", "local", "--out", ""], ["pipeline", "--out", ""], ["compare", "--out", ""]):
        assert cli_error(argv, capsys) == "modsnake: error: --out: got '', allowed: a directory path"


def test_unbounded_work_is_refused_before_it_starts(tiny_local_dir, tmp_path, capsys):
    usd, gif = str(tmp_path / "a.usda"), str(tmp_path / "a.gif")
    cases = [
        (["eval", "--policy", tiny_local_dir, "--episodes", "100000000"], r"--episodes: got 100000000, allowed: an "
                                                                          "integer in [1, 1048576]"),
        (["export-usd", "--random", "--seconds", "1e9", "--out", usd], "--seconds: got 1000000000.0, allowed: at most "
                                                                       "3600 s"),
        (["export-usd", "--random", "--envs", "1000000", "--out", usd], "--envs: got 1000000, allowed: 1..4096"),
        (["export-usd", "--random", "--envs", "1000", "--seconds", "100", "--out", usd], "link poses, allowed: at "
                                                                                         "most 2000000"),
        (["render", "--random", "--seconds", "1e9", "--out", gif], "--seconds: got 1000000000.0, allowed: at most"),
        (["render", "--random", "--seconds", "1000", "--out", gif], "allowed: at most 3000 frames"),
    ]
    for argv, want in cases:
        err = cli_error(argv, capsys)
        assert want in err, (argv, err)
    assert not os.listdir(tmp_path)


def test_eval_memory_bound():
    from modsnake_warp.budget import check_eval_fits

    check_eval_fits(device="cpu", episodes=1000, links=12, available=1e9)
    with pytest.raises(ConfigError, match=r"--episodes: 1000000 goals .* allowed: about \d+ or fewer"):
        check_eval_fits(device="cpu", episodes=1_000_000, links=12, available=1e9)


def edit_json(path, fn):
    with open(path) as f:
        obj = json.load(f)
    with open(path, "w") as f:
        json.dump(fn(obj), f)


def test_a_policy_dir_must_hold_every_field_it_was_trained_with(tiny_local_dir, tmp_path):
    from modsnake_warp.policy_io import load_policy_dir

    def broken(name, file, fn):
        d = str(tmp_path / name)
        shutil.copytree(tiny_local_dir, d)
        edit_json(os.path.join(d, file), fn)
        return d

    def drop(*keys, section=None):
        def fn(obj):
            target = obj[section] if section else obj
            for k in keys:
                target.pop(k)
            return obj
        return fn

    cases = [
        (broken("spec", "spec.json", drop("k", "armature")), r"spec.json: SnakeSpec: missing field\(s\) \['armature', "
                                                             r"'k'\]"),
        (broken("stage", "config.json", drop("stage")), r"config.json: missing field 'stage'"),
        (broken("reach", "config.json", drop("episode_s", section="reach")), r"ReachConfig: missing field\(s\) "
                                                                             r"\['episode_s'\]"),
        (broken("noreach", "config.json", drop("reach")), r"missing section 'reach'"),
    ]
    for d, pattern in cases:
        with pytest.raises(ConfigError, match=pattern) as err:
            load_policy_dir(d)
        assert "\n" not in str(err.value)
    # A run saved before the moving base existed trained without it: it loads, with base_motion 0.
    old = broken("old", "config.json", drop("base_motion", "base_motion_s", section="reach"))
    assert load_policy_dir(old).reach.base_motion == 0.0


def test_resume_continues_only_the_run_that_is_there(tiny_local_dir, tmp_path, capsys):
    run = str(tmp_path / "run")
    shutil.copytree(tiny_local_dir, run)  # 16 worlds, 2 iterations, eval 16 (conftest's tiny_local_dir)
    same = ["--num-envs", "16", "--set", "eval_every=0", "--set", "eval_episodes=16"]
    before = open(os.path.join(run, "config.json")).read()
    for argv, want in [
        (["train", "global", "--local", tiny_local_dir, "--resume", "--out", run], "holds a 'local' run, allowed: "
                                                                                  "'train local' to continue it"),
        (["train", "local", "--resume", "--force", "--out", run, *same], "--force: not with --resume"),
        (["train", "local", "--resume", "--seed", "5", "--out", run, *same], "was trained with seed=0, this command "
                                                                             "gives 5"),
        (["train", "local", "--resume", "--out", run, "--num-envs", "32", "--set", "eval_every=0", "--set",
          "eval_episodes=16"], "was trained with num_envs=16, this command gives 32"),
        (["train", "local", "--resume", "--out", run, *same, "--set", "runner.algorithm.entropy_coef=0.02"],
         "runner.algorithm.entropy_coef=0.01, this command gives 0.02"),
    ]:
        assert want in cli_error(argv, capsys)
    assert open(os.path.join(run, "config.json")).read() == before  # nothing rewritten
    assert main(["train", "local", "--resume", "--iterations", "1", "--out", run, *same]) == 0
    config = json.load(open(os.path.join(run, "config.json")))
    assert [s["from_iteration"] for s in config["sessions"]] == [0, 2]
    assert main(["train", "local", "--resume", "--iterations", "1", "--out", run, *same]) == 0
    config = json.load(open(os.path.join(run, "config.json")))
    assert [s["from_iteration"] for s in config["sessions"]] == [0, 2, 3]
    assert json.load(open(os.path.join(run, "metrics.json")))["iterations"] == 4


def test_pipeline_checks_layer_2_before_layer_1_trains(tmp_path, capsys):
    out = str(tmp_path / "pipe")
    assert "SnakeSpec.n: got 100, allowed: an integer in [1, 64]" in \
        cli_error(["pipeline", "--quick", "--folds", "100", "--out", out], capsys)
    assert not os.path.exists(out)


@pytest.mark.parametrize("stage", ["local", "flat"])
def test_a_nan_in_one_worlds_physics_mid_training_resets_it_and_never_reaches_the_learner(stage):
    """PPO's own NaN check (rsl-rl's check_nan on every step's obs, rewards and dones) stops training if a NaN
    gets through: the run finishing is the proof that none did; the env's count says the world was restarted."""
    from modsnake_warp.envs import FlatEnv, LocalReachEnv
    from modsnake_warp.train.ppo import PPOTrainer
    from modsnake_warp.train.presets import load_preset

    env = LocalReachEnv(SnakeSpec(), num_envs=8, seed=0) if stage == "local" else FlatEnv(SnakeSpec(n=2), num_envs=8)
    step, calls, seen = env.step, [0], []

    def poisoned(actions):
        calls[0] += 1
        if calls[0] == 30:  # iteration 2 of 3 (16 steps each)
            env.sim.joint_qd[3] = float("nan")
        obs, rew, done, extras = step(actions)
        seen.append((torch.isfinite(obs["policy"]).all().item(), torch.isfinite(rew).all().item()))
        if calls[0] == 30:
            assert bool(done[3]) and env.episode_length_buf[3] == 0  # restarted at once
        return obs, rew, done, extras

    env.step = poisoned
    runner = {**load_preset(stage)["runner"], "num_steps_per_env": 16}
    PPOTrainer(env, runner).learn(3)
    assert calls[0] == 48 and all(a and b for a, b in seen)
    assert env.diverged_total == 1


def _summary(out):
    s = json.load(open(os.path.join(out, "summary.json")))
    runs = json.load(open(os.path.join(out, "runs.json"))) if os.path.isfile(os.path.join(out, "runs.json")) else {}
    return [s, runs]


def test_a_compare_killed_mid_run_and_run_again_gives_the_uninterrupted_summary(tmp_path):
    """SIGKILL (no cleanup) while the reuse run trains layer 2, then the same command again: the summary equals
    an uninterrupted comparison's, bit for bit (CPU runs of a fixed seed are deterministic)."""
    argv = [sys.executable, "-m", "modsnake_warp.cli", "compare", "--quick", "--methods", "reuse", "flat",
            "--seeds", "0"]
    env = {**os.environ, "MODSNAKE_QUIET": "1"}
    whole, killed = str(tmp_path / "whole"), str(tmp_path / "killed")
    subprocess.run([*argv, "--out", whole], check=True, env=env, capture_output=True)
    proc = subprocess.Popen([*argv, "--out", killed], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    marker = os.path.join(killed, "reuse", "seed0", "global", "config.json")  # layer 1 done, layer 2 under way
    deadline = time.time() + 600
    while not os.path.exists(marker) and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, "the comparison ended before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not os.path.exists(os.path.join(killed, "summary.json"))
    subprocess.run([*argv, "--out", killed], check=True, env=env, capture_output=True)
    a, b = _summary(whole), _summary(killed)

    def strip(obj):  # wall times differ between any two runs; everything else must not
        if isinstance(obj, dict):
            return {k: strip(v) for k, v in obj.items() if "wall" not in k}
        if isinstance(obj, list):
            return [strip(v) for v in obj]
        return obj

    assert strip(a) == strip(b), _diff(strip(a), strip(b))


def _diff(a, b, path=""):
    """The paths where two JSON-like objects differ (for the assertion message)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return [d for k in sorted(set(a) | set(b)) for d in _diff(a.get(k), b.get(k), f"{path}.{k}")]
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in _diff(x, y, f"{path}[{i}]")]
    return [] if a == b else [f"{path}: {a!r} != {b!r}"]


def test_the_integrator_is_a_spec_field_that_reaches_the_chain_solver():
    from modsnake_warp import SpecError
    from modsnake_warp.sim import Sim

    with pytest.raises(SpecError, match=r"SnakeSpec.integrator: got 'rk4', allowed: \('theta', 'midpoint', 'euler'\)"):
        SnakeSpec(integrator="rk4")
    for name in ("theta", "midpoint", "euler"):
        assert getattr(Sim(SnakeSpec(n=1, integrator=name), 1, "cpu").solver, "integrator") == name
    solver = Sim(SnakeSpec(n=1, integrator_theta=0.7), 1, "cpu").solver
    assert getattr(solver, "scheme") == pytest.approx((0.7, 0.49, 0.7))  # the weight reaches the kernel's scheme
    # a spec.json from before the field existed simulated midpoint
    old = SnakeSpec(integrator="euler").to_dict()
    old.pop("integrator")
    assert SnakeSpec.from_saved(old).integrator == "midpoint"
    three = [Sim(SnakeSpec(n=2, integrator=name, substeps=5), 2, "cpu") for name in ("theta", "midpoint", "euler")]
    for sim in three:
        sim.command.fill_(0.5)
        for _ in range(5):
            sim.step()
    for a, b in ((0, 1), (0, 2), (1, 2)):  # the three schemes step differently
        assert not torch.allclose(three[a].joint_q, three[b].joint_q)


def test_every_sub_command_says_what_it_does():
    import argparse

    from modsnake_warp.cli import build_parser

    def parsers(p, name="modsnake"):
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                for sub_name, sub in action.choices.items():
                    yield f"{name} {sub_name}", sub
                    yield from parsers(sub, f"{name} {sub_name}")

    found = dict(parsers(build_parser()))
    assert {"modsnake pipeline", "modsnake eval", "modsnake export-usd", "modsnake render"} <= set(found)
    for name, sub in found.items():
        if isinstance(next((a for a in sub._actions if isinstance(a, argparse._SubParsersAction)), None),
                      argparse._SubParsersAction):
            continue  # `train` lists its stages instead
        assert sub.description and len(sub.description) > 10, name
    assert "near-0% success is expected" in found["modsnake pipeline"].format_help()


def test_export_usd_random_is_one_fold_as_its_help_says(capsys):
    from modsnake_warp.cli import build_parser
    from modsnake_warp.usd.cli import build_rollout_env

    with pytest.raises(SystemExit):
        build_parser().parse_args(["export-usd", "--help"])
    assert "for --random 1, one grounded fold" in " ".join(capsys.readouterr().out.split())
    env, _, stage, _ = build_rollout_env(None, 1)
    assert (stage, env.spec.n) == ("local", 1)
    env, _, stage, _ = build_rollout_env(None, 1, folds=2)
    assert (stage, env.spec.n) == ("flat", 2)


def test_update_threads_preset_key(monkeypatch):
    import os

    from modsnake_warp.train.driver import resolve_preset
    from modsnake_warp.train.presets import update_threads

    clean = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    got = subprocess.run([sys.executable, "-c", "import modsnake_warp, os; print(os.environ['OMP_WAIT_POLICY'])"],
                         env=clean, capture_output=True, text=True, check=True).stdout.strip()
    assert got == "PASSIVE"  # set before torch loads OpenMP (a user's own setting wins: setdefault)
    preset = resolve_preset("local", {})
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(16)))
    assert update_threads(preset, "cpu") == 4 and update_threads(preset, "cuda:0") == 1
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0})
    assert update_threads(preset, "cpu") == 1
    assert update_threads(resolve_preset("local", {"update_threads": 3}), "cpu") == 3
    with pytest.raises(ConfigError, match=r"preset.update_threads: got 0, allowed: an integer in \[1, 256\]"):
        resolve_preset("local", {"update_threads": 0})
    with pytest.raises(ConfigError, match=r"preset.update_threads: got 'many'"):
        resolve_preset("local", {"update_threads": "many"})


def test_processes_auto_takes_two_cpu_cores_and_one_process_elsewhere(monkeypatch):
    """Layer 2's processes "auto": the usable cores up to 2 (and the worlds) on a CPU, 1 on a GPU and under
    torchrun, a resumed run's own value; a number is left alone; anything else is one line naming 'auto'."""
    import os

    from modsnake_warp.compare.config import CompareConfig, _layer2_overrides
    from modsnake_warp.train.driver import resolve_preset
    from modsnake_warp.train.presets import resolve_processes

    monkeypatch.delenv("WORLD_SIZE", raising=False)
    assert resolve_preset("global", {})["processes"] == "auto"
    for cores, device, world, saved, worlds, want in ((16, "cpu", 1, None, 1024, 2), (2, "cpu", 1, None, 1024, 2),
                                                      ({0}, "cpu", 1, None, 1024, 1), (16, "cuda:0", 1, None, 1024, 1),
                                                      (16, "cpu", 2, None, 1024, 1), (16, "cpu", 1, 1, 1024, 1),
                                                      (16, "cpu", 1, None, 1, 1)):
        monkeypatch.setattr(os, "sched_getaffinity", lambda pid, c=cores: c if isinstance(c, set) else set(range(c)))
        monkeypatch.setenv("WORLD_SIZE", str(world))
        preset = resolve_preset("global", {"num_envs": worlds})
        resolve_processes(preset, device, saved)
        assert preset["processes"] == want, (cores, device, world, saved, worlds)
    fixed = resolve_preset("global", {"processes": 1})
    resolve_processes(fixed, "cpu")
    assert fixed["processes"] == 1
    for bad in (0, "many", 2.0):
        with pytest.raises(ConfigError, match=r"preset.processes: got .*, allowed: an integer in \[1, 64\] or 'auto'"):
            resolve_preset("global", {"processes": bad})
    # compare keeps one process for layer 2, as for every other PPO run and its finished comparisons
    assert _layer2_overrides(CompareConfig())["processes"] == 1
