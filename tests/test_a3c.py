"""A3C: two asynchronous workers really update one shared model with shared optimizer statistics."""

import torch

from modsnake_warp import SnakeSpec
from modsnake_warp.envs import FlatEnv, ReachConfig
from modsnake_warp.train.a3c import A3CConfig, ActorCritic, n_step_targets, train_a3c


def test_n_step_targets_reference():
    r = torch.tensor([[1.0], [2.0], [3.0]])
    d = torch.tensor([[0.0], [1.0], [0.0]])
    got = n_step_targets(r, torch.zeros(3, 1), d, torch.tensor([10.0]), 0.5)
    # t=2: 3 + 0.5*10 = 8; t=1 ends an episode: 2; t=0: 1 + 0.5*2 = 2
    assert torch.allclose(got, torch.tensor([[2.0], [2.0], [8.0]]))


def test_two_workers_update_the_shared_parameters():
    spec, reach = SnakeSpec(), ReachConfig()
    probe = FlatEnv(spec, reach, num_envs=1)
    cfg = A3CConfig(workers=2, worlds_per_worker=8, n_steps=5, total_env_steps=8 * 5 * 12, hidden=(32, 32))
    torch.manual_seed(cfg.seed)
    before = ActorCritic(probe.obs_dim, probe.num_actions, cfg.hidden, cfg.init_std).state_dict()
    shared, updates, steps, adam_steps = train_a3c(cfg, spec.to_dict(), reach.to_dict(), probe.obs_dim, probe.num_actions)
    assert all(u > 0 for u in updates), f"every worker must have stepped the shared model: {updates}"
    assert steps >= cfg.total_env_steps and sum(updates) * 8 * 5 == steps
    # One set of Adam statistics for all workers: its step count holds both workers' updates (Hogwild may lose
    # a concurrent increment, never add one).
    assert max(updates) < adam_steps <= sum(updates)
    after = shared.state_dict()
    assert any(not torch.equal(before[k], after[k]) for k in before), "shared parameters unchanged"


def test_train_a3c_cli_writes_a_policy_that_evaluates(tmp_path, capsys):
    import json
    import os

    from modsnake_warp.cli import main

    out = str(tmp_path / "a3c")
    argv = ["train", "a3c", "--out", out, "--set", "a3c.worlds_per_worker=4", "--set", "a3c.total_env_steps=200",
            "--set", "eval_episodes=8", "--set", "a3c.hidden=[16,16]"]
    assert main(argv) == 0
    m = json.load(open(os.path.join(out, "metrics.json")))
    assert m["stage"] == "a3c" and m["env_steps"] >= 200 and 0.0 <= m["success_rate"] <= 1.0
    assert torch.jit.load(os.path.join(out, "policy.pt"))(torch.zeros(2, FlatEnv(SnakeSpec(), num_envs=1).obs_dim)).shape == (2, 12)
    capsys.readouterr()
    assert main(["eval", "--policy", out, "--episodes", "4", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["stage"] == "a3c"
    assert main(["train", "a3c", "--iterations", "3", "--out", out]) == 2
    assert "--iterations: not used by a3c" in capsys.readouterr().err
    assert main(["train", "a3c", "--set", "a3c.workers=0", "--out", out]) == 2
    assert "A3CConfig.workers: got 0, allowed: an integer >= 1" in capsys.readouterr().err
