"""Layer 1 chooses its checkpoint by the θ = 0 stack (the local preset's ``stack_validation``)."""

import json
import os

import pytest

from modsnake_warp.validate import ConfigError

TINY = {"num_envs": 16, "eval_every": 1, "eval_episodes": 16}


@pytest.mark.parametrize("stack_episodes, goals", [(None, 16), (8, 8), (64, 16)])
def test_stack_validation_keeps_the_checkpoint_that_stacks_best(tmp_path, monkeypatch, stack_episodes, goals):
    """The stack's success is rigged so that iteration 2 of 3 stacks best (the one-fold validation is 0 % at every
    iteration): that iteration must be exported, and the stack it was judged on must be the exported policy's
    θ = 0 episodes on the 2-fold snake, recomputed here with a ReuseEnv of its own on the first
    ``stack_validation_episodes`` validation goals (all 16 for None, at most eval_episodes)."""
    import torch

    from modsnake_warp.envs import ReachConfig, ReuseConfig, ReuseEnv
    from modsnake_warp.envs.stack_probe import StackProbe
    from modsnake_warp.evaluate import VALIDATION_SEED, run_episodes
    from modsnake_warp.policy_io import load_policy_dir
    from modsnake_warp.train.driver import resolve_preset, train_local

    rigged = iter([0.1, 0.9, 0.5])
    real = StackProbe.__call__

    def call(self, actor):
        return {**real(self, actor), "success_rate": next(rigged)}

    monkeypatch.setattr(StackProbe, "__call__", call)
    out = str(tmp_path / "local")
    over = {**TINY, "stack_validation": 2, "stack_validation_episodes": stack_episodes}
    m = train_local(out, overrides=over, iterations=3, quiet=True)
    assert m["selected_iteration"] == 2 and m["selected_by"] == "stack_validation (2 folds)"
    assert [h["stack_success_rate"] for h in m["history"]] == [0.1, 0.9, 0.5]
    assert json.load(open(os.path.join(out, "metrics.json")))["selected_iteration"] == 2

    local = load_policy_dir(out)
    glob = resolve_preset("global", {})
    env = ReuseEnv(local.spec.replace(n=2), local, ReachConfig.from_dict(glob["reach"]).held_out(),
                   ReuseConfig.from_dict(glob["reuse"]), goals, "cpu", seed=VALIDATION_SEED)
    want = run_episodes(env, lambda obs: torch.zeros(env.num_envs, env.num_actions))
    got = m["history"][1]["stack_mean_final_distance_m"]
    assert got == pytest.approx(want["mean_final_distance_m"], rel=1e-6)
    assert m["history"][0]["stack_mean_final_distance_m"] != pytest.approx(got, rel=1e-6)  # another policy


def test_with_it_off_validation_is_the_one_fold(tmp_path):
    from modsnake_warp.train.driver import train_local

    m = train_local(str(tmp_path / "l"), overrides={**TINY, "stack_validation": 0}, iterations=2, quiet=True)
    assert m["selected_by"] == "validation"
    assert all("stack_success_rate" not in h for h in m["history"])


def test_stack_validation_refuses_what_it_cannot_run(tmp_path):
    from modsnake_warp.train.driver import train_global, train_local

    with pytest.raises(ConfigError, match=r"preset.stack_validation: got 65, allowed: an integer in \[0, 64\]"):
        train_local(str(tmp_path / "a"), overrides={**TINY, "stack_validation": 65}, iterations=1, quiet=True)
    with pytest.raises(ConfigError, match=r"preset.stack_validation_episodes: got 0, allowed: an integer in "
                                          r"\[1, 1048576\] or null"):
        train_local(str(tmp_path / "c"), overrides={**TINY, "stack_validation_episodes": 0}, iterations=1, quiet=True)
    with pytest.raises(ConfigError, match=r"preset: unknown key 'stack_validation'"):
        train_global(str(tmp_path / "b"), str(tmp_path / "a"), overrides={"stack_validation": 2}, quiet=True)


def test_the_probe_of_an_absolute_action_fold_runs_it_without_the_taper():
    """The global task's taper would pull an absolute fold's targets to mid-range (ReuseEnv refuses it): the probe,
    which compare's layer-1 curve and layer 1's selection share, judges such a fold as a ReuseEnv without it does."""
    import torch

    from modsnake_warp import SnakeSpec
    from modsnake_warp.envs import ReachConfig, ReuseConfig, ReuseEnv
    from modsnake_warp.envs.local_policy import RandomLocal
    from modsnake_warp.envs.stack_probe import StackProbe
    from modsnake_warp.evaluate import VALIDATION_SEED, run_episodes

    torch.manual_seed(0)
    spec, task = SnakeSpec(n=2), ReachConfig(episode_s=0.2)
    fold = RandomLocal(spec, "cpu", hidden_dims=[8], reach=ReachConfig(action_mode="absolute"))
    with pytest.raises(ConfigError, match="ReuseConfig.taper"):
        ReuseEnv(spec, fold, task.held_out(), ReuseConfig(taper=0.2), 8, "cpu", seed=VALIDATION_SEED)
    got = StackProbe(spec, fold.reach, task, ReuseConfig(taper=0.2), 8, "cpu", seed=VALIDATION_SEED).judge(fold.policy)
    env = ReuseEnv(spec, fold, task.held_out(), ReuseConfig(taper=0.0), 8, "cpu", seed=VALIDATION_SEED)
    want = run_episodes(env, lambda obs: torch.zeros(env.num_envs, env.num_actions))
    assert got["mean_final_distance_m"] == pytest.approx(want["mean_final_distance_m"], rel=1e-6)


def test_a_stack_probe_on_two_processes_judges_the_live_actor_as_one_process_does():
    """The probe's worlds over two CPU workers, the in-training actor sent to them: the same goals' final distances
    (to float rounding of the fold's batched inference) and success as the probe of one process, for two
    different actors in a row (the second replaces the first in the workers)."""
    import torch

    from modsnake_warp import SnakeSpec
    from modsnake_warp.envs import LocalReachEnv, ReachConfig
    from modsnake_warp.train.driver import stack_probe
    from modsnake_warp.train.ppo import PPOTrainer
    from modsnake_warp.train.presets import load_preset

    fold, reach = SnakeSpec(n=1), ReachConfig()
    one = stack_probe(fold, reach, 2, 6, "cpu")
    two = stack_probe(fold, reach, 2, 6, "cpu", processes=2)
    try:
        for seed in (0, 1):
            torch.manual_seed(seed)
            actor = PPOTrainer(LocalReachEnv(fold, num_envs=2), load_preset("local")["runner"]).policy()
            with torch.no_grad():
                for p in actor.parameters():
                    p.add_(0.3 * torch.randn_like(p))  # an actor that moves the arm, unlike a fresh one
            from tensordict import TensorDict

            x = torch.randn(4, 30)  # a forward pass with autograd on, as PPO's update leaves the live model
            actor(TensorDict({"policy": x}, batch_size=[4]), stochastic_output=True)
            a, b = one(actor), two(actor)
            torch.testing.assert_close(torch.tensor(b["final_distance_m"]), torch.tensor(a["final_distance_m"]),
                                       atol=1e-5, rtol=0)
            assert a["success_rate"] == b["success_rate"]
            if seed == 0:
                first = a["final_distance_m"]
        assert first != a["final_distance_m"]  # the second actor was judged, not the first again
    finally:
        two.close()


def test_evaluations_split_over_processes_on_a_cpu_for_large_goal_sets_only(monkeypatch):
    from modsnake_warp.train import presets

    monkeypatch.setattr(presets, "usable_cores", lambda: 8)
    monkeypatch.delenv("WORLD_SIZE", raising=False)
    p = {"processes": 1, "eval_episodes": 1000}
    assert presets.eval_processes(p, "cpu") == presets.AUTO_PROCESSES == 2
    assert presets.eval_processes({**p, "processes": 4}, "cpu") == 4  # the training env's count, if more
    assert presets.eval_processes(p, "cuda:0") == 1
    assert presets.eval_processes({**p, "eval_episodes": presets.SPLIT_EVAL_MIN_EPISODES - 1}, "cpu") == 1
    monkeypatch.setattr(presets, "usable_cores", lambda: 1)
    assert presets.eval_processes(p, "cpu") == 1
    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setattr(presets, "usable_cores", lambda: 8)
    assert presets.eval_processes(p, "cpu") == 1


def test_a_layer1_run_validates_on_two_processes_end_to_end(tmp_path):
    """A run whose evaluations are large enough to split (SPLIT_EVAL_MIN_EPISODES goals) trains, validates its fold
    and its stack on two CPU workers with the live actor of each iteration, and finishes."""
    from modsnake_warp.train.driver import train_local
    from modsnake_warp.train.presets import SPLIT_EVAL_MIN_EPISODES, eval_processes

    over = {"num_envs": 8, "eval_every": 1, "eval_episodes": SPLIT_EVAL_MIN_EPISODES, "stack_validation": 2}
    assert eval_processes({**over, "processes": 1}, "cpu") == 2 or os.cpu_count() == 1
    m = train_local(str(tmp_path / "l"), overrides=over, iterations=2, quiet=True)
    assert [h["iteration"] for h in m["history"]] == [1, 2]
    assert all(0.0 <= h["stack_success_rate"] <= 1.0 for h in m["history"])
    assert m["eval_episodes"] == SPLIT_EVAL_MIN_EPISODES


def test_a_layer1_run_saved_before_stack_validation_episodes_resumes_as_it_probed():
    """A saved layer-1 preset without the key probed every validation goal (None); other stages never had it."""
    from modsnake_warp.train.run_dir import _trained_with

    assert _trained_with({"preset": {"stack_validation": 4}})["stack_validation_episodes"] is None
    assert _trained_with({"preset": {"stack_validation": 8, "stack_validation_episodes": 500}})[
        "stack_validation_episodes"] == 500
    assert "stack_validation_episodes" not in _trained_with({"preset": {"iterations": 3}})
