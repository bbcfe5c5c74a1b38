"""skrl's PPO on the flat and reuse tasks through the Gymnasium interface (train/skrl_ppo.py): a short run each."""

import json
import os

import pytest
import torch

pytest.importorskip("skrl")
pytest.importorskip("gymnasium")

from modsnake_warp.train.skrl_ppo import train_skrl_ppo  # noqa: E402
from modsnake_warp.validate import ConfigError  # noqa: E402


@pytest.mark.parametrize("stage", ["flat", "global"])
def test_skrl_ppo_trains_the_task_and_is_judged_like_every_method(stage, tiny_local_dir, tmp_path):
    from modsnake_warp.envs import ReuseConfig
    from modsnake_warp.train.presets import load_preset

    out = str(tmp_path / stage)
    kw = {"local": tiny_local_dir} if stage == "global" else {}
    preset = load_preset(stage)
    # control steps of one rollout of all worlds: a global step holds theta for the preset's decimation
    per = ReuseConfig.from_dict(preset["reuse"]).decimation if stage == "global" else 1
    rollout = 32 * preset["runner"]["num_steps_per_env"] * per
    budget = 2 * rollout + rollout // 2
    m = train_skrl_ppo(stage, out, num_envs=32, env_steps=budget, spec={"n": 2}, eval_episodes=16, quiet=True, **kw)
    assert m["env_steps"] == 2 * rollout  # whole rollouts of all worlds, within budget, in control steps
    assert m["eval_episodes"] == 16 and 0.0 <= m["success_rate"] <= 1.0
    assert json.load(open(os.path.join(out, "metrics.json")))["success_rate"] == m["success_rate"]
    saved = torch.load(os.path.join(out, "policy.pt"), weights_only=False)
    assert saved["preprocessor"] is not None
    assert any(k.endswith("weight") for k in saved["policy"])
    again = train_skrl_ppo(stage, str(tmp_path / "again"), num_envs=32, env_steps=m["env_steps"], spec={"n": 2},
                           eval_episodes=16, quiet=True, **kw)
    assert again["mean_final_distance_m"] == m["mean_final_distance_m"]  # a fixed seed reproduces the run


def test_skrl_ppo_refuses_what_it_cannot_train(tmp_path):
    with pytest.raises(ConfigError, match=r"stage: got 'local'"):
        train_skrl_ppo("local", str(tmp_path / "x"))
    with pytest.raises(ConfigError, match=r"env_steps: got 10, allowed: at least one rollout"):
        train_skrl_ppo("flat", str(tmp_path / "y"), num_envs=8, env_steps=10)


def test_compare_runs_skrl_ppo_beside_our_flat_ppo(tmp_path, capsys):
    from modsnake_warp.cli import main

    out = str(tmp_path / "cmp")
    assert main(["compare", "--quick", "--methods", "flat", "skrl_ppo", "--out", out]) == 0
    summary = json.load(open(os.path.join(out, "summary.json")))
    assert set(summary["methods"]) == {"flat", "skrl_ppo"}
    curve = json.load(open(os.path.join(out, "skrl_ppo", "seed0", "curve.json")))
    steps = [p["env_steps"] for p in curve["points"]]
    assert steps[0] == 0 and steps == sorted(steps) and steps[-1] == curve["env_steps"] <= 8000
    assert all(p["phase"] == "skrl PPO" for p in curve["points"])
    capsys.readouterr()
    assert main(["compare", "--quick", "--methods", "flat", "skrl_ppo", "--out", out]) == 0
    assert capsys.readouterr().out.count("done before") == 2  # finished runs are read back, not retrained
