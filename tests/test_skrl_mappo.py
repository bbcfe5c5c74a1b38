"""The multi-agent baseline (train/skrl_mappo.py): the per-fold agents' env against the flat env it wraps, one
shared network for every agent, short MAPPO / IPPO runs judged like every method, and `compare --methods mappo`."""

import json
import os

import pytest
import torch
from numpy.testing import assert_allclose

pytest.importorskip("skrl")
pytest.importorskip("gymnasium")

from modsnake_warp.envs.gym import build_task_env  # noqa: E402
from modsnake_warp.train.fold_shared import fold_features  # noqa: E402
from modsnake_warp.train.skrl_mappo import _fold_agents_env, train_skrl_mappo  # noqa: E402
from modsnake_warp.validate import ConfigError  # noqa: E402


def test_fold_agents_step_the_flat_env_fold_by_fold():
    """Agent i's action drives fold i's joints: the wrapper stepped with per-agent actions follows a second flat
    env of the same seed stepped with the same actions side by side; its rewards are the flat env's."""
    wrapped, twin = (build_task_env("flat", 4, spec={"n": 3}, seed=7) for _ in range(2))
    env = _fold_agents_env(wrapped)
    assert env.possible_agents == ["fold_0", "fold_1", "fold_2"] and env.num_envs == 4
    obs, _ = env.reset()
    x = twin.get_observations()["policy"]
    for i in range(3):
        assert_allclose(obs[f"fold_{i}"].numpy(), fold_features(x, 6, 6)[:, i].numpy(), atol=0)
    gen = torch.Generator().manual_seed(1)
    for _ in range(5):
        acts = {f"fold_{i}": torch.rand(4, 6, generator=gen) * 2 - 1 for i in range(3)}
        obs, rew, term, trunc, _ = env.step(acts)
        tobs, trew, _, _ = twin.step(torch.cat([acts["fold_0"], acts["fold_1"], acts["fold_2"]], dim=1))
        assert_allclose(env.state()["fold_2"].numpy(), tobs["policy"].numpy(), atol=0)
        for i in range(3):
            assert_allclose(rew[f"fold_{i}"].view(-1).numpy(), trew.numpy(), atol=0)
            assert term[f"fold_{i}"].shape == (4, 1) and not term[f"fold_{i}"].any()
    # skrl's trainer calls reset() at every train(): the worlds carry on, they are not restarted
    again, _ = env.reset()
    assert_allclose(again["fold_1"].numpy(), obs["fold_1"].numpy(), atol=0)


@pytest.mark.parametrize("algorithm", ["mappo", "ippo"])
def test_a_short_run_trains_one_shared_network(algorithm, tmp_path):
    out = str(tmp_path / algorithm)
    m = train_skrl_mappo(out, algorithm=algorithm, num_envs=32, env_steps=32 * 24 * 2 + 7, spec={"n": 2},
                         eval_episodes=16, quiet=True)
    assert m["env_steps"] == 32 * 24 * 2 and m["agents"] == 2 and m["eval_episodes"] == 16
    assert json.load(open(os.path.join(out, "metrics.json")))["success_rate"] == m["success_rate"]
    saved = torch.load(os.path.join(out, "policy.pt"), weights_only=False)
    assert set(saved["preprocessors"]) == {"fold_0", "fold_1"}
    assert saved["policy"]["net.0.weight"].shape[1] == 12 + 6 + 3 * 6 + 3 + 2  # one agent's row, not the chain's
    again = train_skrl_mappo(str(tmp_path / "again"), algorithm=algorithm, num_envs=32, env_steps=m["env_steps"],
                             spec={"n": 2}, eval_episodes=16, quiet=True)
    assert again["mean_final_distance_m"] == m["mean_final_distance_m"]  # a fixed seed reproduces the run
    with pytest.raises(ConfigError, match=r"algorithm: got 'qmix'"):
        train_skrl_mappo(out, algorithm="qmix")


def test_compare_runs_mappo(tmp_path):
    from modsnake_warp.cli import main

    out = str(tmp_path / "cmp")
    assert main(["compare", "--quick", "--methods", "mappo", "--folds", "2", "--out", out]) == 0
    summary = json.load(open(os.path.join(out, "summary.json")))
    assert set(summary["methods"]) == {"mappo"}
    curve = json.load(open(os.path.join(out, "mappo", "seed0", "curve.json")))
    assert all(p["phase"] == "skrl MAPPO" for p in curve["points"]) and curve["points"][0]["env_steps"] == 0
