"""Layer 1 chooses its checkpoint by the θ = 0 stack (the local preset's ``stack_validation``)."""

import json
import os

import pytest

from modsnake_warp.validate import ConfigError

TINY = {"num_envs": 16, "eval_every": 1, "eval_episodes": 16}


def test_stack_validation_keeps_the_checkpoint_that_stacks_best(tmp_path, monkeypatch):
    """The stack's success is rigged so that iteration 2 of 3 stacks best (the one-fold validation is 0 % at every
    iteration): that iteration must be exported, and the stack it was judged on must be the exported policy's
    θ = 0 episodes on the 2-fold snake, recomputed here with a ReuseEnv of its own."""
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
    m = train_local(out, overrides={**TINY, "stack_validation": 2}, iterations=3, quiet=True)
    assert m["selected_iteration"] == 2 and m["selected_by"] == "stack_validation (2 folds)"
    assert [h["stack_success_rate"] for h in m["history"]] == [0.1, 0.9, 0.5]
    assert json.load(open(os.path.join(out, "metrics.json")))["selected_iteration"] == 2

    local = load_policy_dir(out)
    glob = resolve_preset("global", {})
    env = ReuseEnv(local.spec.replace(n=2), local, ReachConfig.from_dict(glob["reach"]).held_out(),
                   ReuseConfig.from_dict(glob["reuse"]), 16, "cpu", seed=VALIDATION_SEED)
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
