"""Runs that used to be lost or mislabelled: a stale model_best.pt after a kill and --resume, Ctrl-C, a finished
--out, config errors that left folders behind, wall times after a resume; and the CLI's help, --version and
--verbose."""

import json
import os
import re
import subprocess
import sys

import pytest
import torch
from tensordict import TensorDict

from modsnake_warp import SnakeSpec
from modsnake_warp.cli import main
from modsnake_warp.envs import LocalReachEnv
from modsnake_warp.train.ppo import PPOTrainer
from modsnake_warp.train.presets import load_preset

TINY = {"num_envs": 8, "eval_every": 1, "eval_episodes": 8, "stack_validation": 0}  # keep_best on the one fold
TINY_ARGS = ["--num-envs", "16", "--iterations", "1", "--set", "eval_episodes=16"]


class Killed(BaseException):
    """Stands in for SIGKILL: leaves train_stage at once, nothing saved on the way out."""


def fake_scores(monkeypatch, scores):
    """Validation success rates in order (the final held-out test evaluation stays real)."""
    import modsnake_warp.train.driver as driver

    real, it = driver.run_episodes, iter(scores)

    def fake(env, act):
        res = real(env, act)
        if env.num_envs == TINY["eval_episodes"] and getattr(env, "seed", None) == driver.VALIDATION_SEED:
            res["success_rate"] = next(it)
        return res

    monkeypatch.setattr(driver, "run_episodes", fake)


def stop_after(monkeypatch, iterations, exc):
    real = PPOTrainer.learn

    def learn(self, n, on_iteration=None):
        real(self, iterations, on_iteration)
        raise exc

    monkeypatch.setattr(PPOTrainer, "learn", learn)


def exported_equals_checkpoint(out, ckpt):
    """policy.pt gives the actions of the actor stored in checkpoint ``ckpt``."""
    ck = torch.load(os.path.join(out, ckpt), weights_only=False)
    trainer = PPOTrainer(LocalReachEnv(SnakeSpec(), num_envs=2), load_preset("local")["runner"])
    trainer.alg.actor.load_state_dict(ck["actor_state_dict"])
    x = torch.randn(5, 30, generator=torch.Generator().manual_seed(0))
    return torch.allclose(torch.jit.load(os.path.join(out, "policy.pt"))(x),
                          trainer.policy()(TensorDict({"policy": x}, batch_size=[5])), atol=1e-6)


def test_resume_after_a_kill_never_exports_the_killed_sessions_best(tmp_path, monkeypatch):
    from modsnake_warp.train.driver import train_local

    out = str(tmp_path / "run")
    # Session 1: validations 0.5, 0.3, 0.9; model.pt saved at iteration 2, model_best.pt (0.9) at 3, then killed.
    fake_scores(monkeypatch, [0.5, 0.3, 0.9, 0.4])
    stop_after(monkeypatch, 3, Killed())
    with pytest.raises(Killed):
        train_local(out, overrides={**TINY, "iterations": 3, "runner": {"save_interval": 2}}, quiet=True)
    best = torch.load(os.path.join(out, "model_best.pt"), weights_only=False)
    assert best["infos"]["train_state"]["iteration"] == 3
    monkeypatch.undo()
    # Session 2 resumes from iteration 2 (history 0.5, 0.3) and validates 0.4 at its iteration 3.
    fake_scores(monkeypatch, [0.4])
    m = train_local(out, overrides={**TINY, "iterations": 1}, resume=True, quiet=True)
    assert [h["success_rate"] for h in m["history"]] == [0.5, 0.3, 0.4]
    # The killed session's weights are gone; the exported policy is the one metrics.json names.
    assert m["selected_iteration"] == 3
    assert exported_equals_checkpoint(out, "model.pt") and exported_equals_checkpoint(out, "model_best.pt")
    assert torch.load(os.path.join(out, "model_best.pt"), weights_only=False)["infos"]["train_state"]["iteration"] == 3
    assert m["total_wall_s"] >= m["train_wall_s"] > 0 and m["session_wall_s"] <= m["total_wall_s"]


def test_adopt_best_keeps_the_runs_own_best(tmp_path):
    from modsnake_warp.train.ppo import TrainState
    from modsnake_warp.train.run_dir import RunDir

    run = RunDir(str(tmp_path))
    history = [{"iteration": 1, "success_rate": 0.2}, {"iteration": 2, "success_rate": 0.7}]
    for saved_at, kept in ((2, True), (1, False), (3, False)):  # its best / not its best / from after the resume
        torch.save({"infos": {"train_state": {"iteration": saved_at}}}, run.best_checkpoint)
        got = run.adopt_best(TrainState(iteration=2, history=history))
        assert (got == (0.7, 2)) == kept and os.path.isfile(run.best_checkpoint) == kept
    with open(run.best_checkpoint, "wb") as f:
        f.write(b"truncated")
    assert run.adopt_best(TrainState(iteration=2, history=history)) == (-1.0, None)


def test_adopt_best_ranks_by_the_stack_where_the_run_judged_one(tmp_path):
    """A run with stack_validation kept its best 2-fold stack, not its best fold: a resume must keep that file."""
    from modsnake_warp.train.ppo import TrainState
    from modsnake_warp.train.run_dir import RunDir

    run = RunDir(str(tmp_path))
    history = [{"iteration": 1, "success_rate": 0.9, "stack_success_rate": 0.5},
               {"iteration": 2, "success_rate": 0.7, "stack_success_rate": 0.8}]
    for saved_at, kept in ((2, True), (1, False)):  # the stack's best / the one fold's best
        torch.save({"infos": {"train_state": {"iteration": saved_at}}}, run.best_checkpoint)
        got = run.adopt_best(TrainState(iteration=2, history=history))
        assert (got == (0.8, 2)) == kept and os.path.isfile(run.best_checkpoint) == kept


def test_ctrl_c_writes_the_best_validated_policy(tmp_path, monkeypatch):
    from modsnake_warp.train.driver import train_local

    out = str(tmp_path / "run")
    fake_scores(monkeypatch, [0.6, 0.2])
    stop_after(monkeypatch, 2, KeyboardInterrupt())
    with pytest.raises(SystemExit) as e:
        train_local(out, overrides={**TINY, "iterations": 5}, quiet=True)
    assert e.value.code == 130
    m = json.load(open(os.path.join(out, "metrics.json")))
    assert m["interrupted"] and m["selected_iteration"] == 1 and m["selected_validation"] == 0.6
    assert exported_equals_checkpoint(out, "model_best.pt") and not exported_equals_checkpoint(out, "model.pt")
    assert os.path.getsize(os.path.join(out, "policy.onnx")) > 0
    ck = torch.load(os.path.join(out, "model.pt"), weights_only=False)
    assert ck["infos"]["train_state"]["iteration"] == 2  # --resume continues from where it stopped


def error_of(argv, capsys):
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.count("\n") == 0 and "Traceback" not in err, err
    return err


def test_finished_out_is_refused_without_force_and_errors_leave_no_folder(tiny_local_dir, tmp_path, capsys,
                                                                          monkeypatch):
    import modsnake_warp.budget as budget

    monkeypatch.setattr(budget, "available_bytes", lambda device: 4e9)  # the same answer on any machine
    out = str(tmp_path / "done")
    assert main(["train", "local", "--out", out, *TINY_ARGS]) == 0
    before = open(os.path.join(out, "policy.pt"), "rb").read()
    assert "--out: " in error_of(["train", "local", "--out", out, *TINY_ARGS], capsys)
    assert open(os.path.join(out, "policy.pt"), "rb").read() == before
    torch.save({"infos": {"train_state": {"iteration": 99}}}, os.path.join(out, "model_best.pt"))
    assert main(["train", "local", "--out", out, "--force", *TINY_ARGS]) == 0  # replaced, old best dropped
    best = torch.load(os.path.join(out, "model_best.pt"), weights_only=False)
    assert best["infos"]["train_state"]["iteration"] == 1
    for argv, pattern in [
        (["train", "local", "--set", "spec.n=3"], r"--set spec.n: got 3 for 'train local', allowed: 1"),
        (["train", "global", "--local", str(tmp_path / "missing")], r"^modsnake: error: --local: .*missing is not a dir"),
        (["train", "global", "--local", tiny_local_dir, "--set", "reuse.decimation=7"], r"ReuseConfig.decimation: 7"),
        (["train", "local", "--num-envs", "500000"], r"preset.num_envs: 500000 worlds .* cpu has 4.0 GB free"),
    ]:
        new = str(tmp_path / "new")
        assert re.search(pattern, error_of([*argv, "--out", new], capsys))
        assert not os.path.exists(new), f"{argv} left {new} behind"


def test_memory_estimate_refuses_what_cannot_fit():
    from modsnake_warp.budget import check_run_fits, run_bytes
    from modsnake_warp.validate import ConfigError

    # Measured resident growth at 16,384 worlds (env + PPO trainer, see budget.py): 370.6 MB for the 6-link fold
    # (obs 30, 6 actions), 890.1 MB for the 12-link flat 2x6 policy (obs 66, 12 actions). The estimate covers
    # them, without being far off.
    for links, obs, act, measured in ((6, 30, 6, 370.6e6), (12, 66, 12, 890.1e6)):
        est = run_bytes(worlds=16384, links=links, steps=24, obs_dim=obs, act_dim=act, eval_worlds=0)
        assert measured < est < 2.0 * measured
    kw = {"links": 12, "steps": 24, "obs_dim": 66, "act_dim": 12, "eval_worlds": 1000}
    assert check_run_fits(device="cpu", worlds=1024, available=1e12, **kw) == run_bytes(worlds=1024, **kw)
    with pytest.raises(ConfigError, match=r"allowed: about \d+ worlds or fewer"):
        check_run_fits(device="cpu", worlds=100_000, available=1e9, **kw)


def help_of(argv, capsys):
    with pytest.raises(SystemExit):
        main([*argv, "--help"])
    return capsys.readouterr().out


def test_help_texts(capsys):
    assert "--local" not in help_of(["train", "local"], capsys)
    assert "--local DIR" in help_of(["train", "global"], capsys)
    assert "--iterations" not in help_of(["train", "a3c"], capsys)


def test_eval_help_example_works(tiny_local_dir, capsys):
    example = re.search(r"e\.g\.\s+(spec\.\w+=\w+)", help_of(["eval"], capsys))
    assert example, "eval --help shows an example --set"
    assert main(["eval", "--policy", tiny_local_dir, "--episodes", "4", "--set", example.group(1)]) == 0


def test_version(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    out = capsys.readouterr().out
    assert e.value.code == 0 and re.match(r"modsnake \d+\.\d+\.\d+ \(warp-lang ", out) and out.count("\n") == 1


def test_library_notices_only_with_verbose(tmp_path):
    import warp as wp

    code = "from modsnake_warp.runtime import quiet_runtime; quiet_runtime(); import warp as wp; wp.zeros(1)"
    env = {k: v for k, v in os.environ.items() if k != "MODSNAKE_VERBOSE"}
    quiet = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert "Could not find or load the NVIDIA CUDA driver" not in quiet.stderr
    loud = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                          env={**env, "MODSNAKE_VERBOSE": "1"})
    if not wp.is_cuda_available():  # only a machine without the driver prints it
        assert "Could not find or load the NVIDIA CUDA driver" in loud.stderr
    # rsl-rl's "Storing git diff" line (the diff itself is still written under tb/git).
    train = [sys.executable, "-m", "modsnake_warp.cli", "train", "local", *TINY_ARGS]
    out = subprocess.run([*train, "--out", str(tmp_path / "a")], capture_output=True, text=True, env=env,
                         cwd=os.path.dirname(os.path.dirname(__file__)), check=True)
    assert "Storing git diff" not in out.stdout + out.stderr
    assert "Could not find or load the NVIDIA CUDA driver" not in out.stderr


def test_adopt_best_keeps_the_gated_pick(tmp_path):
    """With the one-fold gate (stack_validation_alone_within) a resume keeps the file of the entry the gate kept
    (iteration 2: iteration 1 stacks better but is 15 points worse alone), not the best stack's."""
    from modsnake_warp.train.ppo import TrainState
    from modsnake_warp.train.run_dir import RunDir

    run = RunDir(str(tmp_path))
    history = [{"iteration": 1, "success_rate": 0.80, "stack_success_rate": 0.9},
               {"iteration": 2, "success_rate": 0.95, "stack_success_rate": 0.5}]
    for saved_at, within, kept in ((2, 0.01, True), (1, 0.01, False), (1, None, True), (2, None, False)):
        torch.save({"infos": {"train_state": {"iteration": saved_at}}}, run.best_checkpoint)
        got = run.adopt_best(TrainState(iteration=2, history=history), within)
        assert (got == (history[saved_at - 1]["stack_success_rate"], saved_at)) == kept, (saved_at, within)
        assert os.path.isfile(run.best_checkpoint) == kept


def test_adopt_best_keeps_the_first_probed_pick_over_an_unprobed_one(tmp_path):
    """A resume across layer 1's stack_validation_from: the file of the probed entry (iteration 2) is the kept one,
    though the unprobed iteration 1 is better alone and its one-fold score is higher than 2's stack."""
    from modsnake_warp.train.ppo import TrainState
    from modsnake_warp.train.run_dir import RunDir

    run = RunDir(str(tmp_path))
    history = [{"iteration": 1, "success_rate": 0.95},
               {"iteration": 2, "success_rate": 0.93, "stack_success_rate": 0.7}]
    for saved_at, kept in ((2, True), (1, False)):
        torch.save({"infos": {"train_state": {"iteration": saved_at}}}, run.best_checkpoint)
        got = run.adopt_best(TrainState(iteration=2, history=history))
        assert (got == (0.7, 2)) == kept, saved_at
        assert os.path.isfile(run.best_checkpoint) == kept
