"""`modsnake compare`: curve bookkeeping, the steps-to-90 % report, and a whole comparison from a tiny budget."""

import csv
import json
import os

import numpy as np
import pytest
import torch

from modsnake_warp.cli import main
from modsnake_warp.compare import CURVE_COLUMNS, REWARD_COLUMNS, CompareConfig, _ratio, first_crossing
from modsnake_warp.curves import Curve
from modsnake_warp.train.a3c import RunningNorm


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


def test_steps_to_target_and_ratio():
    pts = [{"env_steps": s, "success_rate": r} for s, r in ((0, 0.0), (10, 0.85), (20, 0.91), (30, 0.8))]
    assert first_crossing(pts) == 20 and first_crossing(pts, 0.95) is None
    summary = {"methods": {"reuse": {"mean_steps_to_target": 20}, "flat": {"mean_steps_to_target": 100}}}
    assert _ratio(summary, 1000) == {"value": 5.0, "kind": "measured"}
    summary["methods"]["flat"]["mean_steps_to_target"] = None
    r = _ratio(summary, 1000)
    assert r is not None and r["value"] == 50.0 and r["kind"].startswith("lower bound")


def test_compare_config_rejects_bad_input():
    from modsnake_warp.validate import ConfigError

    with pytest.raises(ConfigError, match=r"--methods: got \['reuse', 'ppo'\]"):
        CompareConfig(methods=("reuse", "ppo"))
    for bad in (("reuse:0",), ("flat:3",), ("reuse", "reuse")):
        with pytest.raises(ConfigError, match="--methods"):
            CompareConfig(methods=bad)
    assert CompareConfig(methods=("reuse:100", "flat")).methods == ("reuse:100", "flat")
    with pytest.raises(ConfigError, match="--seeds"):
        CompareConfig(seeds=(1, 1))
    with pytest.raises(ConfigError, match="--budget"):
        CompareConfig(budget=0)


def _read(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_compare_from_a_tiny_budget_writes_csv_table_and_figures(tmp_path, capsys):
    out = str(tmp_path / "cmp")
    argv = ["compare", "--quick", "--budget", "3000", "--eval-every", "1000", "--eval-episodes", "8",
            "--seeds", "0", "1", "--out", out]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "| method | env steps to 80 % (mean) | seeds at 90 %" in printed and "[compare] reuse seed 1: layer 2" in printed
    rows = _read(os.path.join(out, "curves.csv"))
    assert tuple(rows[0]) == CURVE_COLUMNS
    assert {(r["method"], r["seed"]) for r in rows} == {(m, s) for m in ("reuse", "flat", "a3c") for s in "01"}
    for m in ("reuse", "flat", "a3c"):
        for s in "01":
            steps = [int(r["env_steps"]) for r in rows if r["method"] == m and r["seed"] == s]
            assert steps[0] == 0 and steps == sorted(steps) and steps[-1] >= 3000, (m, s, steps)
            assert all(0.0 <= float(r["success_rate"]) <= 1.0 for r in rows if r["method"] == m)
    # Layer 2 starts where layer 1's steps end: 2 local iterations x 16 worlds x 24 steps.
    layer2 = [int(r["env_steps"]) for r in rows if r["method"] == "reuse" and r["phase"] == "layer 2"]
    assert layer2[0] == 2 * 16 * 24
    rewards = _read(os.path.join(out, "rewards.csv"))
    assert tuple(rewards[0]) == REWARD_COLUMNS and {r["method"] for r in rewards} == {"reuse", "flat", "a3c"}
    assert min(int(r["env_steps"]) for r in rewards if r["method"] == "reuse") > 2 * 16 * 24  # layer 2 only
    for name in ("success.png", "reward.png"):
        with open(os.path.join(out, name), "rb") as f:
            assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    summary = json.load(open(os.path.join(out, "summary.json")))
    assert set(summary["methods"]) == {"reuse", "flat", "a3c"} and summary["budget"] == 3000
    # A second run reads the finished runs instead of training again.
    assert main(argv) == 0
    assert "done before" in capsys.readouterr().out
    assert main(["compare", "--quick", "--budget", "100", "--methods", "reuse", "--seeds", "5", "--out", out]) == 2
    assert "--budget: got 100, allowed: more than layer 1's 768 steps" in capsys.readouterr().err
