"""Bad input that used to escape as a traceback or a hang: disagreeing policy files, values past any real run,
policies trained on other dynamics. Each is one line naming the file or field."""

import json
import os
import shutil

import pytest

from modsnake_warp import SnakeSpec
from modsnake_warp.envs import ReachConfig, ReuseConfig
from modsnake_warp.policy_io import FOLD_FIELDS, load_policy_dir
from modsnake_warp.validate import ConfigError


def copy_dir(src, dst):
    shutil.copytree(src, dst)
    return str(dst)


def edit_json(path, fn):
    with open(path) as f:
        obj = json.load(f)
    obj = fn(obj)
    with open(path, "w") as f:
        json.dump(obj, f)


def one_line_error(path, pattern):
    with pytest.raises(ConfigError, match=pattern) as err:
        load_policy_dir(path)
    assert "\n" not in str(err.value)
    return str(err.value)


def test_policy_dir_whose_files_disagree_names_the_file(tiny_local_dir, tmp_path):
    d = copy_dir(tiny_local_dir, tmp_path / "k5")
    edit_json(os.path.join(d, "spec.json"), lambda s: {**s, "k": 5})
    one_line_error(d, r"policy: .*k5/policy.pt does not fit its spec.json .*k=5 takes \[B, 27\]")

    d = copy_dir(tiny_local_dir, tmp_path / "n2")
    edit_json(os.path.join(d, "spec.json"), lambda s: {**s, "n": 2})
    one_line_error(d, r"policy: .*n2/spec.json: SnakeSpec.n is 2 for a local policy, allowed: 1")

    d = copy_dir(tiny_local_dir, tmp_path / "list")
    edit_json(os.path.join(d, "config.json"), lambda c: [c])
    one_line_error(d, r"policy: .*list/config.json holds a JSON list, allowed: a JSON object")

    d = copy_dir(tiny_local_dir, tmp_path / "speclist")
    edit_json(os.path.join(d, "spec.json"), lambda s: [1, 2])
    one_line_error(d, r"policy: .*speclist/spec.json holds a JSON list")

    d = copy_dir(tiny_local_dir, tmp_path / "badreach")
    edit_json(os.path.join(d, "config.json"), lambda c: {**c, "reach": {**c["reach"], "episode_s": -1}})
    one_line_error(d, r"policy: .*badreach/config.json: ReachConfig.episode_s: got -1")

    d = copy_dir(tiny_local_dir, tmp_path / "stage")
    edit_json(os.path.join(d, "config.json"), lambda c: {**c, "stage": "bogus"})
    one_line_error(d, r"policy: .*stage/config.json: stage is 'bogus'")


def test_local_policy_copied_over_a_global_one(tiny_local_dir, tmp_path):
    from test_usd import _policy_dir

    g = _policy_dir(tmp_path / "global", SnakeSpec(), ReachConfig(), "global")
    load_policy_dir(g)  # as written: fine
    shutil.copyfile(os.path.join(tiny_local_dir, "policy.pt"), os.path.join(g, "policy.pt"))
    msg = one_line_error(g, r"policy: .*global/policy.pt does not fit .*a global policy of n=2, k=6")
    assert "size of tensor" not in msg


@pytest.mark.parametrize("make, field", [
    (lambda: ReachConfig(episode_s=1e6), "ReachConfig.episode_s: got 1000000.0, allowed: <= 60"),
    (lambda: ReachConfig(action_scale=50.0), "ReachConfig.action_scale"),
    (lambda: ReuseConfig(decimation=10**6), "ReuseConfig.decimation: got 1000000, allowed: an integer in [1, 1000]"),
    (lambda: ReuseConfig(subgoal_scale=1e4), "ReuseConfig.subgoal_scale"),
    (lambda: SnakeSpec(control_hz=1e9), "SnakeSpec.control_hz: got 1000000000.0, allowed: <= 1000"),
])
def test_values_past_any_real_run_are_refused(make, field):
    with pytest.raises(ConfigError) as err:
        make()
    assert field in str(err.value) and "\n" not in str(err.value)


def test_preset_and_a3c_counts_have_upper_bounds():
    from modsnake_warp.train.a3c import A3CConfig
    from modsnake_warp.train.driver import resolve_preset

    with pytest.raises(ConfigError, match=r"preset.num_envs: got 1000000000, allowed: an integer in \[1, 1048576\]"):
        resolve_preset("local", {"num_envs": 10**9})
    with pytest.raises(ConfigError, match=r"preset.runner.num_steps_per_env: got 100000000"):
        resolve_preset("local", {"runner": {"num_steps_per_env": 10**8}})
    with pytest.raises(ConfigError, match=r"A3CConfig.workers: got 1000"):
        A3CConfig(workers=1000)


@pytest.mark.parametrize("field, value", [("control_hz", 25.0), ("gain_profile", "uniform"), ("target_ke", 100.0),
                                          ("target_kd", 4.0), ("armature", 0.02), ("max_target_rate", 5.0),
                                          ("gravity", False), ("gravity_compensation", False)])
def test_reuse_refuses_a_fold_policy_of_other_dynamics(tiny_local_dir, field, value):
    assert field in FOLD_FIELDS
    pol = load_policy_dir(tiny_local_dir)
    with pytest.raises(ConfigError, match=f"SnakeSpec.{field} is {value!r} here but the policy was trained with"):
        pol.check_fold_matches(SnakeSpec(**{field: value}))
    pol.check_fold_matches(SnakeSpec(solver="mujoco", n=3))  # what a user may vary: fine
