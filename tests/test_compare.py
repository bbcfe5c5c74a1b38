"""`modsnake compare`: curve bookkeeping, the budget, the reuse seam, the steps-to-target report with seed
statistics, the DOF report, and a whole (parallel, 3-fold) comparison from the --quick budget."""

import csv
import dataclasses
import json
import os
import shutil

import numpy as np
import pytest
import torch

from modsnake_warp.cli import main
from modsnake_warp.compare import config as cmp_config
from modsnake_warp.compare.config import (
    CURVE_COLUMNS,
    REWARD_COLUMNS,
    CompareConfig,
    config_from_flags,
    iterations_within,
    only_arg,
    parse_only,
    run_dir,
    snake_of,
)
from modsnake_warp.compare.methods import _global_preset, _run_a3c
from modsnake_warp.compare.report import discover, first_crossing, report, step_resolution
from modsnake_warp.compare.runs import _same_run, run_one
from modsnake_warp.compare.scaling import scaling_report
from modsnake_warp.curves import Curve
from modsnake_warp.envs import ReuseConfig
from modsnake_warp.train.a3c import RunningNorm
from modsnake_warp.validate import ConfigError


def test_curve_evaluates_at_fixed_intervals_of_the_methods_total_steps():
    seen = []
    c = Curve(1000, 4, offset=2500, evaluate=lambda pol: seen.append(pol) or {"success_rate": 0.5,
                                                                              "mean_final_distance_m": 0.1})
    c.start("p0")
    assert c.points[0]["env_steps"] == 2500
    # Stage steps 400 -> total 2900: not due; 600 -> 3100: due (first multiple of 1000 past 2500 is 3000).
    c.after_iteration("p1", {"env_steps": 400, "wall_s": 1.0, "task_reward": -0.5})
    c.after_iteration("p2", {"env_steps": 600, "wall_s": 2.0, "task_reward": -0.4})
    c.after_iteration("p3", {"env_steps": 1400, "wall_s": 3.0, "task_reward": None})
    c.after_iteration("p4", {"env_steps": 1500, "wall_s": 4.0, "task_reward": -0.3}, last=True)
    assert [p["env_steps"] for p in c.points] == [2500, 3100, 4000]  # 3900 not due, 4000 due (and last)
    assert seen == ["p0", "p2", "p4"]
    assert [r["env_steps"] for r in c.rewards] == [2900, 3100, 4000]  # None rewards skipped
    with pytest.raises(ValueError, match="Curve.every"):
        Curve(0, 4)


def test_running_norm_matches_numpy_over_all_batches():
    rng = np.random.default_rng(0)
    batches = [rng.normal(3.0, 2.0, size=(n, 5)) for n in (7, 1, 30, 12)]
    norm = RunningNorm(5)
    for b in batches:
        norm.update(torch.tensor(b, dtype=torch.float32))
    allx = np.concatenate(batches)
    np.testing.assert_allclose(norm.mean.numpy(), allx.mean(0), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(norm.var.numpy(), allx.var(0), rtol=1e-4)
    x = torch.tensor(allx[:3], dtype=torch.float32)
    want = np.clip((allx[:3] - allx.mean(0)) / np.sqrt(allx.var(0) + 1e-8), -5, 5)
    np.testing.assert_allclose(norm(x).numpy(), want, rtol=1e-4, atol=1e-4)


def test_only_round_trips_a_method_with_a_colon():
    # The parallel runner hands each child "--only METHOD:SEED"; reuse:100 holds a colon of its own.
    assert parse_only(only_arg("reuse:100", 0)) == ("reuse:100", 0)
    assert parse_only(only_arg("flat", 12)) == ("flat", 12)
    from modsnake_warp.validate import ConfigError

    for bad in ("reuse", "ppo:1", "reuse:x:1", ":3", "flat:"):
        with pytest.raises(ConfigError, match="--only"):
            parse_only(bad)


def test_no_point_past_the_budget_is_counted():
    # The defect that was measured: layer 2 rounded up to whole iterations, the "10M" point sat at 10,014,720.
    pts = [{"env_steps": s, "success_rate": r} for s, r in ((0, 0.0), (9_994_240, 0.85), (10_014_720, 0.91))]
    assert first_crossing(pts) == 10_014_720  # without a budget
    assert first_crossing(pts, 0.9, budget=10_000_000) is None
    assert first_crossing(pts, 0.8, budget=10_000_000) == 9_994_240
    its = iterations_within(10_000_000 - 7_372_800, 20_480, "layer-2")
    assert its == 128 and 7_372_800 + its * 20_480 <= 10_000_000 < 7_372_800 + (its + 1) * 20_480
    assert step_resolution(pts) == 9_994_240
    from modsnake_warp.validate import ConfigError

    with pytest.raises(ConfigError, match="--budget: 100 steps leave no room for one flat PPO iteration"):
        iterations_within(100, 384, "flat PPO")


def test_a3c_stops_early_enough_that_its_workers_cannot_pass_the_budget(tmp_path, monkeypatch):
    from modsnake_warp.train import driver as training

    seen = {}

    def fake_a3c(out, *, device, overrides, seed, curve, force):
        seen.update(overrides)
        return {"success_rate": 0.0, "env_steps": 0, "train_wall_s": 0.0}

    monkeypatch.setattr(training, "train_a3c_stage", fake_a3c)
    _run_a3c(str(tmp_path), CompareConfig(budget=10_000_000), 0, "cpu", print)
    # Default A3C: 2 workers x 64 worlds x 5-step rollouts; each may start one more rollout below the total.
    assert seen["a3c"]["total_env_steps"] == 10_000_000 - 2 * 64 * 5 + 1
    assert seen["spec"] == {"n": 2}
    _run_a3c(str(tmp_path), CompareConfig(budget=3000, quick=True, folds=4), 0, "cpu", print)
    assert seen["a3c"]["total_env_steps"] == 3000 - 2 * 8 * 5 + 1 and seen["a3c"]["hidden"] == [32, 32]
    assert seen["spec"] == {"n": 4}


def test_compare_config_rejects_bad_input():
    from modsnake_warp.validate import ConfigError

    with pytest.raises(ConfigError, match=r"--methods: got \['reuse', 'ppo'\]"):
        CompareConfig(methods=("reuse", "ppo"))
    for bad in (("reuse:0",), ("flat:3",), ("reuse", "reuse"), ("reuse_pretrained:3",)):
        with pytest.raises(ConfigError, match="--methods"):
            CompareConfig(methods=bad)
    assert CompareConfig(methods=("reuse:100", "flat")).methods == ("reuse:100", "flat")
    with pytest.raises(ConfigError, match="--seeds"):
        CompareConfig(seeds=(1, 1))
    with pytest.raises(ConfigError, match="--budget"):
        CompareConfig(budget=0)
    with pytest.raises(ConfigError, match="--folds: got 0"):
        CompareConfig(folds=0)
    with pytest.raises(ConfigError, match="--local: missing"):
        CompareConfig(methods=("reuse_pretrained",))
    with pytest.raises(ConfigError, match="--local: got 'x' but --methods"):
        CompareConfig(methods=("flat",), local_dir="x")
    with pytest.raises(ConfigError, match="--local: x holds no policy.pt"):
        config_from_flags(False, methods=("reuse_pretrained",), local_dir="x")


def test_quick_is_a_small_comparison_and_local_adds_the_pretrained_method(tmp_path):
    q = config_from_flags(True)
    assert (q.budget, q.eval_every, q.seeds, q.quick) == (8000, 2000, (0,), True)
    assert config_from_flags(True, budget=5000, seeds=(1, 2)).budget == 5000
    full = config_from_flags(False)
    assert (full.budget, full.seeds, full.methods, full.folds) == (10_000_000, (0, 1, 2), ("reuse", "flat", "a3c"), 2)
    d = str(tmp_path)
    open(os.path.join(d, "policy.pt"), "w").close()
    assert config_from_flags(False, local_dir=d).methods == ("reuse", "flat", "a3c", "reuse_pretrained")
    assert config_from_flags(False, local_dir=d, methods=("reuse_pretrained",)).methods == ("reuse_pretrained",)


def _read(path):
    with open(path) as f:
        return list(csv.DictReader(f))


U = 10_000  # the hand-made runs below count env steps in units of U


def _write_run(out, method, seed, points, budget=1000, folds=2, final=0.9, **extra):
    points = [(U * s, r) for s, r in points]
    budget *= U
    d = run_dir(out, method, seed)
    os.makedirs(d, exist_ok=True)
    run = {"method": method, "seed": seed, "budget": budget, "eval_every": 100 * U, "eval_episodes": 8, "quick": False,
           "folds": folds, "local_iterations": None, "final_success_rate": final, "env_steps": points[-1][0],
           "points": [{"env_steps": s, "success_rate": r, "mean_final_distance_m": 0.1, "train_wall_s": 0.0,
                       "phase": "x"} for s, r in points],
           "rewards": [{"env_steps": s, "task_reward": -1.0} for s, _ in points], **extra}
    with open(os.path.join(d, "curve.json"), "w") as f:
        json.dump(run, f)


def _two_comparisons(tmp_path):
    """Hand-made runs of two snake sizes (no training): reuse and flat, three seeds each."""
    d2, d4 = str(tmp_path / "n2"), str(tmp_path / "n4")
    for s, (r90, f90) in enumerate(((200, 400), (300, 500), (400, 900))):
        _write_run(d2, "reuse", s, [(0, 0.5), (100, 0.85), (r90, 0.95), (1000, 0.95)])
        _write_run(d2, "flat", s, [(0, 0.0), (f90, 0.92), (1000, 0.97)], final=0.97)
    for s in range(3):
        _write_run(d4, "reuse", s, [(0, 0.6), (100 * (s + 1), 0.91), (1000, 0.93)], folds=4)
        # flat at 4 folds: seed 2 never reaches 90 %, and reaches it only past the budget (a point at 1010).
        pts = [(0, 0.0), (600, 0.85), (1000, 0.89), (1010, 0.95)] if s == 2 else [(0, 0.0), (800, 0.9), (1000, 0.9)]
        _write_run(d4, "flat", s, pts, folds=4, final=0.8)
    return d2, d4


def test_report_gives_per_seed_values_iqm_bootstrap_interval_and_resolution(tmp_path, capsys):
    d2, d4 = _two_comparisons(tmp_path)
    s2 = report(d2, discover(d2), print)
    r = s2["methods"]["reuse"]["steps_to_target"]
    assert r["per_seed"] == {0: 200 * U, 1: 300 * U, 2: 400 * U}
    assert r["iqm"] == pytest.approx(300 * U) and r["ci95"] == [200 * U, 400 * U] and r["kind"] == "measured"
    assert s2["methods"]["flat"]["steps_to_target"]["iqm"] == pytest.approx(600 * U)
    assert s2["ratio_flat_over_reuse"]["reuse"] == {"value": pytest.approx(2.0), "kind": "measured"}
    assert s2["step_resolution"] == 900 * U and (s2["folds"], s2["dof"]) == (2, 12)  # flat seed 2: 0 -> 900
    table = capsys.readouterr().out
    assert "| reuse | 3/3 | 1.00M [1.00, 1.00] | 3/3 | 3.00M [2.00, 4.00] | 2.00M / 3.00M / 4.00M |" in table
    assert "known to within 9.000M steps (the curves' step resolution)" in table
    s4 = report(d4, discover(d4), print)
    f = s4["methods"]["flat"]
    assert f["steps_to_target"]["per_seed"] == {0: 800 * U, 1: 800 * U, 2: None}
    assert f["seeds_reaching_target"] == 2 and f["steps_to_target"]["censored"] == 1
    assert f["steps_to_target"]["iqm"] == pytest.approx((800 + 800 + 1000) * U / 3)  # seed 2 counted at the budget
    assert s4["ratio_flat_over_reuse"]["reuse"]["kind"].startswith("lower bound")
    assert f["best_success_rate"]["per_seed"][2] == 0.89  # its 95 % point lies past the budget
    runs = json.load(open(os.path.join(d4, "runs.json")))
    assert runs["flat"]["2"]["final_success_rate"] == 0.8 and "points" not in runs["flat"]["2"]
    rows = _read(os.path.join(d4, "curves.csv"))
    assert max(int(x["env_steps"]) for x in rows) == 1000 * U  # the point at 1010 is past the budget: dropped
    table = capsys.readouterr().out
    assert "| flat | 3/3 | 7.33M [6.00, 8.00] | 2/3 | ≥ 8.67M [8.00, 10.00] | 8.00M / 8.00M / never |" in table

    res = scaling_report([d2, d4], str(tmp_path / "scaling"), print)
    got = {(x["method"], x["dof"]): x for x in res["rows"]}
    assert set(got) == {("reuse", 12), ("reuse", 24), ("flat", 12), ("flat", 24)}
    assert got[("reuse", 24)]["to_target"]["iqm"] == pytest.approx(200 * U)
    assert got[("flat", 24)]["to_target"]["censored"] == 1 and got[("flat", 24)]["budget"] == 1000 * U
    assert got[("reuse", 24)]["ratio_flat_over_this"]["value"] == pytest.approx(2600 / 3 / 200)
    with open(tmp_path / "scaling" / "scaling.png", "rb") as fh:
        assert fh.read(8) == b"\x89PNG\r\n\x1a\n"
    md = open(tmp_path / "scaling" / "scaling.md").read()
    assert "| reuse | 24 | 3 | 10.00M | 2.00M [1.00, 3.00] | 2.00M [1.00, 3.00] | 1.00M / 2.00M / 3.00M | 9.000M | ≥ 4.33 |" in md


def test_report_only_refuses_mixed_or_incomplete_directories(tmp_path):
    from modsnake_warp.validate import ConfigError

    out = str(tmp_path / "mixed")
    _write_run(out, "reuse", 0, [(0, 0.5), (1000, 0.9)])
    _write_run(out, "flat", 0, [(0, 0.5), (2000, 0.9)], budget=2000)
    with pytest.raises(ConfigError, match=r"differ in budget \(10000000, 20000000\)"):
        discover(out)
    assert discover(out, methods=["flat"]).budget == 2000 * U
    holes = str(tmp_path / "holes")
    for m, s in (("reuse", 0), ("flat", 0), ("flat", 1)):
        _write_run(holes, m, s, [(0, 0.5), (1000, 0.9)])
    with pytest.raises(ConfigError, match="lacks reuse seed 1, allowed: finish those runs"):
        discover(holes)
    assert discover(holes, seeds=[0]).methods == ("reuse", "flat")
    with pytest.raises(ConfigError, match="holds no runs"):
        discover(str(tmp_path / "empty"))
    assert main(["compare", "--report-only", "--out", out, "--budget", "5"]) == 2


def test_reuse_seam_judges_the_local_policy_that_layer_2_reuses(tmp_path, monkeypatch):
    """Layer 1's best validated iteration (the exported policy layer 2 reuses) is made iteration 1 of 3: the
    curve's point at the end of layer 1 must be the zero-theta stack with that policy, not with the last one."""
    from modsnake_warp.envs import ReachConfig, ReuseEnv
    from modsnake_warp.evaluate import HELD_OUT_SEED, run_episodes
    from modsnake_warp.policy_io import load_policy_dir
    from modsnake_warp.train import driver as training

    monkeypatch.setattr(cmp_config, "QUICK_PPO", {"num_envs": 16, "eval_every": 1, "eval_episodes": 16})
    calls = []

    def rigged(env, act):  # the first validation of layer 1 (iteration 1) scores 100 %: it becomes the best
        res = run_episodes(env, act)
        calls.append(1)
        return {**res, "success_rate": 1.0} if len(calls) == 1 else res

    monkeypatch.setattr(training, "run_episodes", rigged)
    out = str(tmp_path / "cmp")
    # --stack-validation 0: layer 1 keeps its best one-fold validation
    cfg = config_from_flags(True, local_iterations=3, methods=("reuse",), stack_validation=0)
    res = run_one(out, cfg, "reuse", 0, "cpu", print)
    assert (res["local_selected_iteration"], res["local_iterations_trained"]) == (1, 3)
    seam_steps = 3 * 16 * 24
    local_dir = os.path.join(run_dir(out, "reuse", 0), "local")
    _, preset, _ = _global_preset(cfg, 0)
    env = ReuseEnv(snake_of(cfg), load_policy_dir(local_dir), ReachConfig.from_dict(preset["reach"]).held_out(),
                   ReuseConfig.from_dict(preset["reuse"]), cfg.eval_episodes, "cpu", seed=HELD_OUT_SEED)
    want = run_episodes(env, lambda obs: torch.zeros(env.num_envs, env.num_actions))
    at_seam = [p for p in res["points"] if p["env_steps"] == seam_steps]
    layer1 = [p for p in at_seam if p["phase"].startswith("layer 1")]
    assert len(layer1) == 1 and layer1[0]["local_policy_iteration"] == 1
    assert layer1[0]["mean_final_distance_m"] == pytest.approx(want["mean_final_distance_m"], rel=1e-6)
    # Layer 2 starts from theta = 0 over the same policy on the same goals: its first point agrees.
    layer2 = [p for p in at_seam if p["phase"] == "layer 2"]
    assert layer2 and layer2[0]["mean_final_distance_m"] == pytest.approx(want["mean_final_distance_m"], rel=1e-6)
    assert max(p["env_steps"] for p in res["points"]) <= cfg.budget

    # reuse_pretrained: layer 2 alone over that local policy, counted from step 0.
    pre = str(tmp_path / "local_copy")
    shutil.copytree(local_dir, pre)
    cfg2 = config_from_flags(True, methods=("reuse_pretrained",), local_dir=pre)
    r2 = run_one(str(tmp_path / "cmp2"), cfg2, "reuse_pretrained", 0, "cpu", print)
    assert r2["points"][0]["env_steps"] == 0 and r2["layer1_env_steps"] == 0
    assert r2["points"][0]["mean_final_distance_m"] == pytest.approx(want["mean_final_distance_m"], rel=1e-6)
    assert r2["local_env_steps"] == seam_steps and r2["env_steps"] <= cfg2.budget
    # quick: 16 worlds x the preset's global steps per iteration x control steps each
    per_it = 16 * preset["runner"]["num_steps_per_env"] * ReuseConfig.from_dict(preset["reuse"]).decimation
    assert r2["env_steps"] == (cfg2.budget // per_it) * per_it  # the whole budget is layer 2's


def test_quick_parallel_comparison_on_three_folds(tmp_path, capsys):
    """--quick --jobs 2 with reuse:2 (a method holding a colon) on a 3-fold snake, then --report-only with no
    flags, then a rerun that reads the finished runs."""
    out = str(tmp_path / "cmp")
    argv = ["compare", "--quick", "--methods", "reuse:2", "flat", "a3c", "--folds", "3", "--jobs", "2", "--out", out]
    assert main(argv) == 0, open(os.path.join(out, "logs", "reuse:2_seed0.log")).read()[-3000:]
    printed = capsys.readouterr().out
    assert "FAILED" not in printed and "| reuse:2 | " in printed
    assert "layer 2" in open(os.path.join(out, "logs", "reuse:2_seed0.log")).read()
    summary = json.load(open(os.path.join(out, "summary.json")))
    assert (summary["budget"], summary["seeds"], summary["folds"], summary["dof"]) == (8000, [0], 3, 18)
    assert set(summary["methods"]) == {"reuse:2", "flat", "a3c"} and summary["step_resolution"] > 0
    rows = _read(os.path.join(out, "curves.csv"))
    assert tuple(rows[0]) == CURVE_COLUMNS
    for m in ("reuse:2", "flat", "a3c"):
        steps = [int(r["env_steps"]) for r in rows if r["method"] == m]
        assert steps[0] == 0 and steps == sorted(steps) and 6000 <= steps[-1] <= 8000, (m, steps)
        assert all(0.0 <= float(r["success_rate"]) <= 1.0 for r in rows if r["method"] == m)
    layer2 = [int(r["env_steps"]) for r in rows if r["method"] == "reuse:2" and r["phase"] == "layer 2"]
    assert layer2[0] == 2 * 16 * 24  # layer 2 starts where layer 1's 2 iterations x 16 worlds x 24 steps end
    rewards = _read(os.path.join(out, "rewards.csv"))
    assert tuple(rewards[0]) == REWARD_COLUMNS and {r["method"] for r in rewards} == {"reuse:2", "flat", "a3c"}
    for sub in ("reuse_l1_2/seed0/global", "flat/seed0", "a3c/seed0"):  # every method trained the 3-fold snake
        assert json.load(open(os.path.join(out, sub, "spec.json")))["n"] == 3, sub
    for m in ("reuse_l1_2", "flat", "a3c"):  # no method trained past the budget (A3C's workers stop early enough)
        assert json.load(open(os.path.join(out, m, "seed0", "curve.json")))["env_steps"] <= 8000, m
    for name in ("success.png", "reward.png"):
        with open(os.path.join(out, name), "rb") as f:
            assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    os.remove(os.path.join(out, "summary.json"))
    assert main(["compare", "--report-only", "--out", out]) == 0  # no --seeds / --methods / --folds needed
    assert json.load(open(os.path.join(out, "summary.json"))) == summary
    capsys.readouterr()
    assert main(argv[:-4] + ["--out", out]) == 0  # in-process now (no --jobs): reads the finished runs
    assert capsys.readouterr().out.count("done before") == 3
    assert main(["compare", "--quick", "--budget", "100", "--methods", "reuse", "--out", out]) == 2
    assert "--budget: got 100, allowed: more than layer 1's 768 steps" in capsys.readouterr().err


def test_num_envs_sets_every_ppo_method_and_keys_the_finished_runs(tmp_path, capsys):
    """--num-envs N: layer 1, layer 2 and flat PPO all train N worlds (their saved presets say so, and layer 2
    starts where layer 1's iterations x N worlds x steps end); a rerun with another N does not reuse the runs."""
    out = str(tmp_path / "cmp")
    argv = ["compare", "--quick", "--methods", "reuse:1", "flat", "--num-envs", "8", "--out", out]
    assert main(argv) == 0
    for sub in ("reuse_l1_1/seed0/local", "reuse_l1_1/seed0/global", "flat/seed0"):
        assert json.load(open(os.path.join(out, sub, "config.json")))["preset"]["num_envs"] == 8, sub
    layer2 = [int(r["env_steps"]) for r in _read(os.path.join(out, "curves.csv")) if r["phase"] == "layer 2"]
    assert layer2[0] == 1 * 8 * 24
    assert json.load(open(os.path.join(out, "flat", "seed0", "curve.json")))["num_envs"] == 8
    assert discover(out).num_envs == 8  # read back for --report-only
    capsys.readouterr()
    assert main(["compare", "--quick", "--methods", "flat", "--num-envs", "12", "--out", out]) == 0
    assert "done before" not in capsys.readouterr().out
    assert json.load(open(os.path.join(out, "flat", "seed0", "config.json")))["preset"]["num_envs"] == 12
    with pytest.raises(SystemExit):
        main(["compare", "--num-envs", "0", "--out", out])
    assert "--num-envs: got 0, allowed: an integer >= 1" in capsys.readouterr().err
    assert main(["compare", "--report-only", "--num-envs", "8", "--out", out]) == 2
    assert "--num-envs: not with --report-only" in capsys.readouterr().err
    assert main(["compare", "--num-envs", "2000000", "--out", out]) == 2  # refused before any child starts
    assert "--num-envs: got 2000000" in capsys.readouterr().err


def test_layer2_envs_and_stack_validation_set_their_layer_alone_and_key_the_finished_runs(tmp_path, capsys):
    """--layer2-envs M beside --num-envs N: layer 1 trains N worlds, layer 2 M (saved presets), so layer 2's updates
    are of M x 4 global steps x 50 control steps and the run ends at the last one that fits the budget.
    --stack-validation F: layer 1 picks its fold by the F-fold stack. The run is read back under the same M, F only."""
    out = str(tmp_path / "cmp")
    assert main(["compare", "--quick", "--methods", "reuse:1", "--num-envs", "8", "--layer2-envs", "4",
                 "--stack-validation", "3", "--out", out]) == 0
    run = os.path.join(out, "reuse_l1_1", "seed0")
    local = json.load(open(os.path.join(run, "local", "config.json")))["preset"]
    assert local["num_envs"] == 8 and local["stack_validation"] == 3
    assert local["runner"]["algorithm"]["use_mixed_precision"] is False  # float32, as flat PPO's, on any CPU
    assert json.load(open(os.path.join(run, "local", "metrics.json")))["selected_by"] == "stack_validation (3 folds)"
    assert json.load(open(os.path.join(run, "global", "config.json")))["preset"]["num_envs"] == 4
    done = json.load(open(os.path.join(run, "curve.json")))
    layer1 = 1 * 8 * 24
    assert done["layer1_env_steps"] == layer1
    assert done["env_steps"] == layer1 + (8000 - layer1) // (4 * 4 * 50) * (4 * 4 * 50)
    cfg = dataclasses.replace(config_from_flags(True, methods=("reuse:1",), num_envs=8, layer2_envs=4,
                                                stack_validation=3), local_iterations=1)
    assert _same_run(done, cfg, "reuse")
    assert not _same_run(done, dataclasses.replace(cfg, layer2_envs=None), "reuse")
    assert not _same_run(done, dataclasses.replace(cfg, stack_validation=None), "reuse")
    capsys.readouterr()
    assert main(["compare", "--methods", "flat", "--layer2-envs", "4", "--out", out]) == 2
    assert "--layer2-envs: got 4 but --methods ['flat'] has no method with that layer" in capsys.readouterr().err
    assert main(["compare", "--report-only", "--layer2-envs", "4", "--out", out]) == 2
    assert "--layer2-envs: not with --report-only" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="--layer2-envs: got 0"):
        CompareConfig(methods=("reuse",), layer2_envs=0)
    with pytest.raises(ConfigError, match="--stack-validation: got 3 but --methods"):
        CompareConfig(methods=("reuse_pretrained",), local_dir="x", stack_validation=3)
    with pytest.raises(ConfigError, match="--stack-validation: got 65"):
        CompareConfig(methods=("reuse",), stack_validation=65)


def test_a3c_runs_are_not_keyed_by_num_envs(tmp_path):
    """A3C keeps its workers' worlds: its finished runs match any --num-envs (no hours of CPU retraining), and a
    directory with CPU A3C runs beside 4096-world PPO runs reports as one comparison."""
    d = str(tmp_path / "mix")
    for s in range(2):
        _write_run(d, "a3c", s, [(0, 0.0), (1000, 0.5)], num_envs=None)
        _write_run(d, "flat", s, [(0, 0.0), (1000, 0.95)], num_envs=4096)
    got = discover(d)
    assert got.num_envs == 4096 and set(got.methods) == {"a3c", "flat"}
    a3c = json.load(open(os.path.join(d, "a3c", "seed0", "curve.json")))
    flat = json.load(open(os.path.join(d, "flat", "seed0", "curve.json")))
    assert _same_run(a3c, got, "a3c") and _same_run(flat, got, "flat")
    other = CompareConfig(**{**vars(got), "num_envs": 1024})
    assert _same_run(a3c, other, "a3c") and not _same_run(flat, other, "flat")


def test_a_reuse_run_is_read_back_only_if_its_fold_was_chosen_the_same_way(tmp_path):
    """Reuse's layer 1 keeps its fold by the stack of the comparison's own folds unless --stack-validation says
    otherwise; a finished run records that count, and one recorded before the key existed chose on the one fold
    (0). Either is read back only under the same setting."""
    from modsnake_warp.compare.methods import _layer1_settings, _layer2_settings

    for folds, given, want in ((2, None, 2), (6, None, 6), (6, 2, 2), (8, 0, 0)):
        cfg = config_from_flags(True, methods=("reuse",), folds=folds, stack_validation=given)
        assert _layer1_settings(cfg) == {"stack_validation": want}, (folds, given)
    cfg = config_from_flags(True, methods=("reuse",))
    d = str(tmp_path / "r")
    _write_run(d, "reuse", 0, [(0, 0.0), (1000, 0.5)], budget=cfg.budget // U, eval_every=cfg.eval_every,
               eval_episodes=cfg.eval_episodes, quick=True, layer2=_layer2_settings(cfg))
    done = json.load(open(os.path.join(run_dir(d, "reuse", 0), "curve.json")))
    for k in ("budget", "eval_every", "eval_episodes", "num_envs"):
        done[k] = getattr(cfg, k)
    assert not _same_run(done, cfg, "reuse")  # no record: chosen on the one fold, today's default is the 2-fold stack
    assert _same_run(done, dataclasses.replace(cfg, stack_validation=0), "reuse")
    assert _same_run({**done, "layer1": {"stack_validation": 2}}, cfg, "reuse")
    assert not _same_run({**done, "layer1": {"stack_validation": 2}}, dataclasses.replace(cfg, folds=6), "reuse")


def test_a_reuse_run_is_read_back_only_with_the_same_layer2_step_count(tmp_path):
    """Layer 2's record holds runner.num_steps_per_env (the θ decisions an update sees). A record from before the key
    is read with the count its hold was paired with then (1 s: 4, 0.5 s: 8), so an 8-fold run of the 1 s hold still
    reads back, a 2-fold one of the 1 s hold does not (today 0.5 s), and a record whose count differs from today's is
    re-run."""
    from modsnake_warp.compare.methods import _layer1_settings, _layer2_settings

    for folds, want in ((2, (25, 8)), (8, (50, 4))):
        l2 = _layer2_settings(config_from_flags(True, methods=("reuse",), folds=folds))
        assert (l2["reuse"]["decimation"], l2["num_steps_per_env"]) == want, folds
    d = str(tmp_path / "r")
    for folds in (2, 8):
        cfg = config_from_flags(True, methods=("reuse",), folds=folds)
        today = _layer2_settings(cfg)
        old = {k: v for k, v in today.items() if k != "num_steps_per_env"}
        old_1s = {**old, "reuse": {**old["reuse"], "decimation": 50}}
        _write_run(d, "reuse", folds, [(0, 0.0), (1000, 0.5)], budget=cfg.budget // U, eval_every=cfg.eval_every,
                   eval_episodes=cfg.eval_episodes, quick=True, folds=folds)
        done = json.load(open(os.path.join(run_dir(d, "reuse", folds), "curve.json")))
        for k in ("budget", "eval_every", "eval_episodes", "num_envs"):
            done[k] = getattr(cfg, k)
        done.update(local_iterations=cfg.local_iterations, layer1=_layer1_settings(cfg))
        assert _same_run({**done, "layer2": today}, cfg, "reuse"), folds
        assert _same_run({**done, "layer2": old}, cfg, "reuse"), folds  # today's hold, recorded before the key
        assert _same_run({**done, "layer2": old_1s}, cfg, "reuse") == (folds == 8), folds
        assert not _same_run({**done, "layer2": {**today, "num_steps_per_env": 16}}, cfg, "reuse"), folds
        assert not _same_run({**done, "layer2": {**old, "reuse": {**old["reuse"], "decimation": 5}}}, cfg, "reuse")


def test_reuse_at_the_target_from_step_zero_gives_an_unbounded_ratio(tmp_path, capsys):
    """A trained fold policy can put reuse_pretrained at 90 % before any layer-2 step: steps_flat / steps is
    unbounded (not a division by zero), the tables say so and the scaling figure still draws."""
    d = str(tmp_path / "n2")
    for s in range(2):
        _write_run(d, "reuse_pretrained", s, [(0, 0.95), (500, 0.98), (1000, 0.98)], local_dir="/x")
        _write_run(d, "flat", s, [(0, 0.0), (400, 0.92), (1000, 0.97)])
    summary = report(d, discover(d), print)
    assert summary["methods"]["reuse_pretrained"]["steps_to_target"]["iqm"] == 0
    assert summary["ratio_flat_over_reuse"]["reuse_pretrained"]["value"] is None
    assert "unbounded" in summary["ratio_flat_over_reuse"]["reuse_pretrained"]["kind"]
    assert "steps_flat / steps_reuse_pretrained to 90 %: unbounded" in capsys.readouterr().out
    res = scaling_report([d], str(tmp_path / "scaling"), print)
    assert {r["method"] for r in res["rows"]} == {"reuse_pretrained", "flat"}
    assert "| reuse_pretrained | 12 | 2 |" in capsys.readouterr().out
    assert "∞ (at 90 % at step 0)" in open(tmp_path / "scaling" / "scaling.md").read()
    with open(tmp_path / "scaling" / "scaling.png", "rb") as fh:
        assert fh.read(8) == b"\x89PNG\r\n\x1a\n"


def test_ik_method_is_the_textbook_ceiling_with_no_env_steps(tmp_path):
    """`--methods ik` trains nothing: one held-out point at step 0. Every held-out goal is the tip of a pose inside
    the limits, so the resolved-rate controller reaches them all on 3 folds in the 2 s episode (measured 100 % on
    1000 goals for 2..8 folds); a broken Jacobian or a sign error leaves it far from that."""
    out = str(tmp_path / "ik")
    assert main(["compare", "--methods", "ik", "--folds", "3", "--seeds", "0", "--eval-episodes", "24",
                 "--out", out]) == 0
    with open(os.path.join(out, "ik", "seed0", "curve.json")) as f:
        run = json.load(f)
    assert run["env_steps"] == 0 and [p["env_steps"] for p in run["points"]] == [0]
    assert run["final_success_rate"] == 1.0 and run["median_final_distance_m"] < 1e-3
    assert os.path.isfile(os.path.join(out, "success.png"))


def test_a_killed_flat_run_continues_from_its_checkpoint_with_its_curve(tmp_path, monkeypatch):
    """A flat PPO run killed part way (an error after iteration 7, checkpoints every 4 iterations) continues on the
    next compare from its checkpoint at iteration 4: the held-out points up to there are kept as they were, the one
    judged after the checkpoint (iteration 6) is judged again, the later ones fall where an unbroken run's do (the
    rule written out here), every iteration's reward once, the budget's env steps. Another run's curve is not
    continued."""
    from modsnake_warp.compare import methods as cmp_methods

    real = cmp_methods._ppo_overrides
    monkeypatch.setattr(cmp_methods, "_ppo_overrides", lambda cfg: {**real(cfg), "runner": {"save_interval": 4}})
    after = Curve.after_iteration

    def killed_after_7(self, policy, info, last=False):
        after(self, policy, info, last)
        if info["iteration"] == 7:
            raise RuntimeError("killed")

    monkeypatch.setattr(Curve, "after_iteration", killed_after_7)
    cfg = CompareConfig(budget=4000, eval_every=1000, eval_episodes=16, quick=True, methods=("flat",), seeds=(0,))
    out = str(tmp_path / "a")
    with pytest.raises(RuntimeError, match="killed"):
        run_one(out, cfg, "flat", 0, "cpu")
    monkeypatch.setattr(Curve, "after_iteration", after)
    where = run_dir(out, "flat", 0)
    kept = json.load(open(os.path.join(where, "curve_partial.json")))
    assert not os.path.isfile(os.path.join(where, "curve.json"))
    meta = {k: v for k, v in kept.items() if k not in ("stage_steps", "points", "rewards")}
    assert meta["device"] == "cpu" and meta["budget"] == 4000
    from modsnake_warp.train.driver import resolve_preset

    preset = resolve_preset("flat", cmp_methods._ppo_overrides(cfg), 0)
    its = 4000 // (16 * 24)

    def point(m=meta, p=preset, n=its):
        return cmp_methods._resume_point(where, Curve(1000, 16), m, p, n, print)

    assert point() == 4
    assert point(m={**meta, "budget": 9999}) == 0  # another run's curve
    assert point(m={**meta, "device": "cuda:0"}) == 0  # the same run on another device
    assert point(n=4) == 0  # a checkpoint at or past the run's end: trained again, never 0 iterations
    assert point(p={**preset, "num_envs": 8}) == 0  # a checkpoint whose steps are not this preset's iterations
    other_seed = resolve_preset("flat", cmp_methods._ppo_overrides(cfg), 5)
    assert point(p=other_seed) == 0  # check_resume refuses it: started afresh, not a traceback

    res = run_one(out, cfg, "flat", 0, "cpu")
    per_it = 16 * 24  # quick: 16 worlds x 24 steps
    its = 4000 // per_it
    expected, due = [0], 1000  # the unbroken schedule: the first iteration at or past each 1000 steps, and the last
    for i in range(1, its + 1):
        if i * per_it >= due:
            expected.append(i * per_it)
            due = (i * per_it // 1000 + 1) * 1000
    if expected[-1] != its * per_it:
        expected.append(its * per_it)
    assert [p["env_steps"] for p in res["points"]] == expected
    assert [p["env_steps"] for p in kept["points"]] == expected[:3]  # 0, iterations 3 and 6
    assert res["points"][:2] == kept["points"][:2]  # kept, not judged again
    assert [r["env_steps"] for r in res["rewards"]] == [i * per_it for i in range(1, its + 1)]
    assert res["env_steps"] == its * per_it and res["resumed_from_iteration"] == 4
    sessions = json.load(open(os.path.join(where, "config.json")))["sessions"]
    assert [s["from_iteration"] for s in sessions] == [0, 4]
    assert not os.path.isfile(os.path.join(where, "curve_partial.json"))  # curve.json holds it all


def test_runs_of_different_seed_counts_are_drawn_each_over_its_own_seeds(tmp_path, monkeypatch):
    """benchmarks/plot_curves.py with two flat PPO seeds beside one A3C seed: flat's line is the mean of its two
    seeds (worked out here), A3C's its one, and each label says how many seeds it has; runs of other folds, and
    one method and seed given twice, are refused."""
    import importlib.util

    from modsnake_warp import figures

    bench = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks", "plot_curves.py")
    spec = importlib.util.spec_from_file_location("bench_plot_curves", bench)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    seen = {}
    monkeypatch.setattr(figures, "_finish", lambda plt, fig, ax, path, title, *a, **k: seen.update(
        lines={ln.get_label(): ln.get_ydata() for ln in ax.get_lines()}, title=title))
    d = str(tmp_path / "runs")
    _write_run(d, "flat", 0, [(0, 0.0), (1000, 0.4)])
    _write_run(d, "flat", 1, [(0, 0.2), (1000, 0.8)])
    _write_run(d, "a3c", 0, [(0, 0.0), (1000, 0.3)])
    paths = [os.path.join(run_dir(d, m, s), "curve.json") for m, s in (("flat", 0), ("flat", 1), ("a3c", 0))]
    assert mod.main([*paths, "--out", str(tmp_path / "s.png")]) == 0
    flat = next(v for k, v in seen["lines"].items() if k.startswith("flat") and "(2 seeds)" in k)
    a3c = next(v for k, v in seen["lines"].items() if k.startswith("A3C") and "(1 seed)" in k)
    np.testing.assert_allclose(flat, [10.0, 60.0])  # mean of 0 / 20 % and 40 / 80 %
    np.testing.assert_allclose(a3c, [0.0, 30.0])
    assert "seeds in the legend" in seen["title"]
    _write_run(str(tmp_path / "other"), "a3c", 1, [(0, 0.0), (1000, 0.4)], folds=4)
    assert mod.main([paths[0], os.path.join(run_dir(str(tmp_path / "other"), "a3c", 1), "curve.json"),
                     "--out", str(tmp_path / "t.png")]) == 2
    assert mod.main([paths[0], paths[0], "--out", str(tmp_path / "t.png")]) == 2  # one run given twice
