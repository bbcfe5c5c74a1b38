"""The stage table: every dispatch on a stage name reads it, and each entry builds what it says."""

import pytest

from modsnake_warp import SnakeSpec
from modsnake_warp.envs import LocalPolicy, RandomLocal, ReachConfig, ReuseConfig
from modsnake_warp.envs.stages import STAGES, build_env, get_stage, random_local_policy
from modsnake_warp.validate import ConfigError


def test_every_dispatch_lists_the_stages_of_the_table():
    from modsnake_warp.bench.envs import ENV_KINDS, STAGE_OF
    from modsnake_warp.cli import build_parser
    from modsnake_warp.compare import DEFAULT_METHODS, METHODS, RUNNERS
    from modsnake_warp.train.presets import load_preset
    from modsnake_warp.usd.cli import ROLLOUT_ENVS

    assert list(STAGES) == ["local", "global", "flat", "a3c"]
    for name, entry in STAGES.items():
        assert load_preset(name) == entry.preset and load_preset(name) is not entry.preset  # a copy
    # compare's methods are the table's, plus reuse_pretrained (the reuse method's last stage alone), ik (the
    # textbook controller, no stage: nothing is trained), skrl_ppo (skrl's PPO on the flat stage's task) and
    # mappo / ippo (skrl's multi-agent PPO on it, one agent per fold).
    assert DEFAULT_METHODS == ("reuse", "flat", "a3c")
    assert METHODS == (*DEFAULT_METHODS, "reuse_pretrained", "ik", "skrl_ppo", "mappo", "ippo")
    assert set(RUNNERS) == set(METHODS)
    assert ROLLOUT_ENVS == ("local", "global", "flat")
    assert STAGE_OF == {"local": "local", "reuse": "global", "flat": "flat"}
    assert ENV_KINDS == ("sim", "local", "reuse", "flat")
    train = build_parser()._subparsers._group_actions[0].choices["train"]  # type: ignore[union-attr]
    stage_arg = next(a for a in train._actions if a.dest == "stage")
    assert list(stage_arg.choices) == list(STAGES)


def test_unknown_stage_is_one_clear_error():
    with pytest.raises(ConfigError, match=r"stage: got 'bogus', allowed: \('local', 'global', 'flat', 'a3c'\)"):
        get_stage("bogus")
    from modsnake_warp.train.presets import load_preset

    with pytest.raises(ConfigError, match="preset: got 'bogus'"):
        load_preset("bogus")


@pytest.mark.parametrize("name", list(STAGES))
def test_each_stage_builds_its_env_on_its_snake(name):
    entry = STAGES[name]
    spec = entry.spec_of(SnakeSpec(n=2, k=3))
    local = random_local_policy(spec, "cpu") if entry.needs_local else None
    env = build_env(name, spec, {"reach": {}, "reuse": ReuseConfig().to_dict()}, 2, "cpu", 0, local)
    assert type(env) is entry.env
    assert env.spec.n == (1 if entry.fold_only else 2) and env.spec.k == 3


def test_the_local_policies_satisfy_the_interface(tiny_local_dir):
    from modsnake_warp.compare import LiveLocal
    from modsnake_warp.policy_io import load_policy_dir

    spec = SnakeSpec()
    for pol in (load_policy_dir(tiny_local_dir), RandomLocal(spec, "cpu", hidden_dims=[8], reach=ReachConfig()),
                LiveLocal(ReachConfig())):
        assert isinstance(pol, LocalPolicy)
        pol.check_fold_matches(spec)
    assert STAGES["global"].local_policy is LocalPolicy
