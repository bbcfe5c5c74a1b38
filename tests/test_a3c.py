"""A3C: two asynchronous workers really update one shared model with shared optimizer statistics."""

import torch

from modsnake_warp import SnakeSpec
from modsnake_warp.envs import FlatEnv, ReachConfig
from modsnake_warp.train.a3c import A3CConfig, ActorCritic, n_step_targets, train_a3c


def test_n_step_targets_reference():
    r = torch.tensor([[1.0], [2.0], [3.0]])
    d = torch.tensor([[0.0], [1.0], [0.0]])
    got = n_step_targets(r, torch.zeros(3, 1), d, torch.zeros(3, 1), torch.tensor([10.0]), 0.5)
    # t=2: 3 + 0.5*10 = 8; t=1 ends an episode: 2; t=0: 1 + 0.5*2 = 2
    assert torch.allclose(got, torch.tensor([[2.0], [2.0], [8.0]]))


def n_step_reference(r, v, d, to, last, gamma):
    """The slow way: for each t, sum the discounted rewards up to the first episode end or the horizon; a
    time-out end adds gamma * V(s_end), the horizon adds gamma^(T-t) * last."""
    T, out = len(r), []
    for t in range(T):
        g, disc = 0.0, 1.0
        for u in range(t, T):
            g += disc * r[u]
            disc *= gamma
            if d[u]:
                g += disc * v[u] * to[u]  # a time-out is bootstrapped like PPO does, a true end is not
                break
        else:
            g += disc * last
        out.append(g)
    return out


def test_n_step_targets_bootstrap_time_outs_like_ppo():
    gen = torch.Generator().manual_seed(0)
    T, B, gamma = 6, 5, 0.9
    r, v = torch.randn(T, B, generator=gen), torch.randn(T, B, generator=gen)
    d = (torch.rand(T, B, generator=gen) < 0.3).float()
    to = d * (torch.rand(T, B, generator=gen) < 0.6).float()  # some ends are time-outs, some terminal
    last = torch.randn(B, generator=gen)
    got = n_step_targets(r, v, d, to, last, gamma)
    for b in range(B):
        want = n_step_reference(r[:, b].tolist(), v[:, b].tolist(), d[:, b].tolist(), to[:, b].tolist(),
                                float(last[b]), gamma)
        assert torch.allclose(got[:, b], torch.tensor(want), atol=1e-5)
    assert to.sum() > 0 and (d - to).sum() > 0  # both kinds of end occur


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
    assert "A3CConfig.workers: got 0, allowed: an integer in [1, 64]" in capsys.readouterr().err


def _start_workers_then_die(pid_file: str) -> None:
    """In a child process: start A3C workers with a budget they cannot finish, note their pids, die at once."""
    import multiprocessing
    import os

    spec, reach = SnakeSpec(), ReachConfig()
    cfg = A3CConfig(workers=1, worlds_per_worker=4, n_steps=5, total_env_steps=10**9, hidden=(16, 16))

    def die(shared, steps, reward):
        if steps > 0:  # the workers run: record them and go the way a killed trainer goes (no cleanup)
            with open(pid_file, "w") as f:
                f.write(" ".join(str(p.pid) for p in multiprocessing.active_children()))
            os._exit(0)

    probe = FlatEnv(spec, reach, num_envs=1)
    train_a3c(cfg, spec.to_dict(), reach.to_dict(), probe.obs_dim, probe.num_actions, on_progress=die, poll_s=0.1)


def test_workers_of_a_killed_trainer_stop(tmp_path):
    import multiprocessing
    import os
    import time

    def alive(pid):
        try:  # an exited child of init may linger as a zombie for a moment: that counts as gone
            with open(f"/proc/{pid}/stat") as f:
                return f.read().split(")")[-1].split()[0] != "Z"
        except FileNotFoundError:
            return False

    pid_file = str(tmp_path / "pids")
    trainer = multiprocessing.get_context("spawn").Process(target=_start_workers_then_die, args=(pid_file,))
    trainer.start()
    pids: list[int] = []
    try:
        trainer.join(300)
        assert trainer.exitcode == 0 and os.path.exists(pid_file), f"trainer exit code {trainer.exitcode}"
        pids = [int(p) for p in open(pid_file).read().split()]
        assert pids
        deadline = time.time() + 60
        while any(alive(p) for p in pids) and time.time() < deadline:
            time.sleep(0.2)
        left = [p for p in pids if alive(p)]
        assert not left, f"A3C workers {left} outlived their trainer"
    finally:  # whatever failed, leave nothing running
        if trainer.is_alive():
            trainer.kill()
        for p in pids:
            if alive(p):
                os.kill(p, 9)
