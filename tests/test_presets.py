"""A preset's partial presets by fold count (``from_folds``) and by device kind (``on_device``): which tiers apply to
which run, and who wins."""

import pytest

from modsnake_warp.train.driver import resolve_preset
from modsnake_warp.train.presets import with_fold_tiers, with_tiers
from modsnake_warp.validate import ConfigError

BASE = {
    "spec": {},
    "reuse": {"decimation": 25, "theta_until": 0.75},
    "runner": {"num_steps_per_env": 8, "learning_rate": 1e-3},
    "from_folds": {"8": {"reuse": {"decimation": 50}, "runner": {"num_steps_per_env": 4}},
                   "4": {"runner": {"num_steps_per_env": 6}}},
}


def held(preset):
    return preset["reuse"]["decimation"], preset["runner"]["num_steps_per_env"], preset["reuse"]["theta_until"]


@pytest.mark.parametrize("n, want", [(None, (25, 8, 0.75)), (1, (25, 8, 0.75)), (3, (25, 8, 0.75)),
                                     (4, (25, 6, 0.75)), (7, (25, 6, 0.75)), (8, (50, 4, 0.75)),
                                     (12, (50, 4, 0.75))])
def test_the_tiers_at_or_below_n_apply_in_ascending_order(n, want):
    overrides = {} if n is None else {"spec": {"n": n}}  # no n: SnakeSpec's default, 2 folds
    assert held(with_fold_tiers(BASE, overrides)) == want
    assert BASE["reuse"]["decimation"] == 25  # the base is not changed in place


def test_an_override_wins_over_a_tier_and_may_change_one():
    assert held(with_fold_tiers(BASE, {"spec": {"n": 8}, "reuse": {"decimation": 10}})) == (10, 4, 0.75)
    assert held(with_fold_tiers(BASE, {"spec": {"n": 8}, "runner": {"num_steps_per_env": 2}})) == (50, 2, 0.75)
    changed = {"spec": {"n": 9}, "from_folds": {"8": {"reuse": {"decimation": 20}}}}
    assert held(with_fold_tiers(BASE, changed)) == (20, 4, 0.75)
    assert held(with_fold_tiers(BASE, {"spec": {"n": 2}, "reuse": {"theta_until": 0.5}})) == (25, 8, 0.5)


def test_bad_tiers_are_one_line_errors():
    with pytest.raises(ConfigError, match=r"preset.from_folds: got 'x': \{\}, allowed: a fold count in \[1, "):
        with_fold_tiers({**BASE, "from_folds": {"x": {}}}, {})
    with pytest.raises(ConfigError, match=r"preset.from_folds: got '0'"):
        with_fold_tiers({**BASE, "from_folds": {"0": {}}}, {})
    for n in (8, 2):  # a typo in a tier is caught also on the runs it does not reach
        with pytest.raises(ConfigError, match=r"preset.from_folds.8: unknown key 'bogus', allowed: \["):
            with_fold_tiers({**BASE, "from_folds": {"8": {"bogus": 1}}}, {"spec": {"n": n}})
    with pytest.raises(ConfigError, match=r"preset.from_folds: got \[1\], allowed: a dict"):
        with_fold_tiers({**BASE, "from_folds": [1]}, {})
    # a non-integer n is left to SnakeSpec, which names spec.n
    assert held(with_fold_tiers(BASE, {"spec": {"n": "8"}})) == (25, 8, 0.75)


def test_the_global_preset_holds_theta_half_a_second_below_8_folds_and_1_s_from_8():
    """docs/lab/layer2.md §41-42: chosen per n on validation goals; an iteration is 200 control steps per world."""
    for n, want in ((2, (25, 8)), (6, (25, 8)), (7, (25, 8)), (8, (50, 4)), (10, (50, 4))):
        preset = resolve_preset("global", {"spec": {"n": n}})
        assert held(preset)[:2] == want, n
        assert want[0] * want[1] == 200


def test_a_section_set_to_a_non_dict_is_a_one_line_error(tiny_local_dir, tmp_path, capsys):
    from modsnake_warp.cli import main

    for section in ("spec", "reuse", "reach", "runner"):
        with pytest.raises(ConfigError, match=rf"preset.{section}: got 3, allowed: a dict of its fields"):
            resolve_preset("global", {section: 3})
    with pytest.raises(ConfigError, match=r"preset.runner.algorithm: got 3, allowed: a dict of its fields \(--set "
                                          r"runner.algorithm.FIELD=VALUE\)"):
        resolve_preset("global", {"runner": {"algorithm": 3}})
    with pytest.raises(ConfigError, match=r"preset.from_folds.8.runner: got 3, allowed: a dict"):
        resolve_preset("global", {"from_folds": {"8": {"runner": 3}}})
    with pytest.raises(ConfigError, match=r"preset.from_folds: got 3, allowed: a dict of fold count"):
        resolve_preset("global", {"from_folds": 3})
    # from_folds alone may be dropped (docs/usage.md): the 8-fold run then keeps the preset's 0.5 s hold
    assert resolve_preset("global", {"spec": {"n": 8}, "from_folds": None})["reuse"]["decimation"] == 25
    assert main(["train", "global", "--local", tiny_local_dir, "--set", "spec=3", "--out", str(tmp_path / "g")]) == 2
    assert "preset.spec: got 3, allowed: a dict" in capsys.readouterr().err
    assert main(["train", "global", "--local", tiny_local_dir, "--set", "runner.algorithm=3", "--out",
                 str(tmp_path / "g")]) == 2
    err = capsys.readouterr().err
    assert "preset.runner.algorithm: got 3, allowed: a dict" in err and "Traceback" not in err


def _device_base() -> dict:
    """A whole preset (a tier is checked against one) with both kinds of tiers, every size set here."""
    from modsnake_warp.train.presets import load_preset

    base = load_preset("local")
    base["runner"]["num_steps_per_env"] = 8
    return {**base, "num_envs": 1024, "iterations": 300, "spec": {},
            "on_device": {"cuda": {"num_envs": 4096, "iterations": 150, "runner": {"num_steps_per_env": 6}}},
            "from_folds": {"8": {"runner": {"num_steps_per_env": 4}}}}


DEVICE_BASE = _device_base()


def size(preset):
    return preset["num_envs"], preset["iterations"], preset["runner"]["num_steps_per_env"]


@pytest.mark.parametrize("device, want", [("cpu", (1024, 300, 8)), ("cuda", (4096, 150, 6)),
                                          ("cuda:0", (4096, 150, 6)), ("cuda:3", (4096, 150, 6))])
def test_the_device_tier_applies_on_its_device_kind_only(device, want):
    assert size(with_tiers(DEVICE_BASE, {}, device)) == want
    assert DEVICE_BASE["num_envs"] == 1024  # the base is not changed in place


def test_an_override_wins_over_the_device_tier_and_a_fold_tier_over_both_tiers_order():
    assert size(with_tiers(DEVICE_BASE, {"num_envs": 64}, "cuda:0")) == (64, 150, 6)
    assert size(with_tiers(DEVICE_BASE, {"on_device": {"cuda": {"num_envs": 2048}}}, "cuda:0")) == (2048, 150, 6)
    assert size(with_tiers(DEVICE_BASE, {"on_device": None}, "cuda:0")) == (1024, 300, 8)  # null drops it
    # the fold tier (the snake's) is applied over the device tier (the run's size), the user's --set over both
    assert size(with_tiers(DEVICE_BASE, {"spec": {"n": 8}}, "cuda:0")) == (4096, 150, 4)
    assert size(with_tiers(DEVICE_BASE, {"spec": {"n": 8}, "runner": {"num_steps_per_env": 2}}, "cuda")) == (
        4096, 150, 2)


def test_bad_device_tiers_are_one_line_errors():
    for device in ("cpu", "cuda:0"):  # a typo in a tier is caught also on the devices it does not reach
        with pytest.raises(ConfigError, match=r"preset.on_device.cuda: unknown key 'bogus', allowed: \["):
            with_tiers({**DEVICE_BASE, "on_device": {"cuda": {"bogus": 1}}}, {}, device)
    with pytest.raises(ConfigError, match=r"preset.on_device: got 'tpu': \{\}, allowed: a device kind of \['cpu', "
                                          r"'cuda'\]"):
        with_tiers({**DEVICE_BASE, "on_device": {"tpu": {}}}, {})
    with pytest.raises(ConfigError, match=r"preset.on_device: got 'cuda': 3, allowed: a device kind"):
        with_tiers({**DEVICE_BASE, "on_device": {"cuda": 3}}, {})
    with pytest.raises(ConfigError, match=r"preset.on_device: got 3, allowed: a dict of device kind -> partial preset "
                                          r"\(--set on_device.cuda.num_envs=VALUE\), or null"):
        resolve_preset("local", {"on_device": 3})
    with pytest.raises(ConfigError, match=r"preset.on_device: got 'tpu': \{'num_envs': 8\}, allowed: a device kind"):
        resolve_preset("local", {"on_device": {"tpu": {"num_envs": 8}}})
    # a tier's value is checked as the tier's, on every device: not as the key it would set, not only where it applies
    for device in ("cpu", "cuda:0"):
        with pytest.raises(ConfigError, match=r"^preset.on_device.cuda.num_envs: got 0, allowed: an integer in \[1, "):
            resolve_preset("local", {"on_device": {"cuda": {"num_envs": 0}}}, device=device)
    with pytest.raises(ConfigError, match=r"^preset.on_device.cuda: unknown key 'bogus', allowed: \["):
        resolve_preset("local", {"on_device": {"cuda": {"bogus": 1}}})


def test_set_may_add_a_device_kind_or_a_key_to_a_tier():
    assert resolve_preset("local", {"on_device": {"cpu": {"num_envs": 2048}}})["num_envs"] == 2048
    assert resolve_preset("local", {"on_device": {"cpu": {"num_envs": 2048}}}, device="cuda:0")["num_envs"] == 4096
    gpu = resolve_preset("local", {"on_device": {"cuda": {"eval_every": 50}}}, device="cuda:0")
    assert (gpu["eval_every"], gpu["num_envs"]) == (50, 4096)
    assert resolve_preset("local", {"on_device": {"cuda": {"eval_every": 50}}})["eval_every"] == 25
    # and a fold count to from_folds (the global preset has only "8")
    four = {"spec": {"n": 4}, "from_folds": {"4": {"runner": {"num_steps_per_env": 10}}}}
    assert resolve_preset("global", four)["runner"]["num_steps_per_env"] == 10


def test_layer_1_trains_4096_worlds_for_150_iterations_on_a_gpu_and_1024_for_300_on_a_cpu():
    """docs/lab/main_job.md (2026-12-24, one H200, five seeds): on a GPU 4096 worlds cost what 1024 do an
    iteration and keep a better fold; flags and --set still win."""
    assert size(resolve_preset("local", {}))[:2] == (1024, 300)
    assert size(resolve_preset("local", {}, device="cuda:0"))[:2] == (4096, 150)
    assert size(resolve_preset("local", {}, num_envs=512, iterations=7, device="cuda:0"))[:2] == (512, 7)
    assert size(resolve_preset("local", {"on_device": None}, device="cuda:0"))[:2] == (1024, 300)


def test_a_training_run_resolves_its_preset_on_its_own_device(tmp_path, monkeypatch):
    """check_stage (every `modsnake train` and the pipeline) hands the run's device to the preset; no GPU needed to
    check it, the memory check aside."""
    import modsnake_warp.budget as budget
    from modsnake_warp.train.driver import check_stage

    monkeypatch.setattr(budget, "check_run_fits", lambda **_: None)  # it would ask the absent GPU for its memory
    for device, want in (("cpu", (1024, 300)), ("cuda:0", (4096, 150))):
        plan = check_stage("local", str(tmp_path / device.replace(":", "")), device=device)
        assert size(plan.preset)[:2] == want and plan.config["device"] == device


def test_a_comparison_trains_the_same_layer_1_on_either_device():
    from modsnake_warp.compare.config import CompareConfig, _layer1_overrides

    for cfg in (CompareConfig(), CompareConfig(num_envs=256)):
        cpu, gpu = (resolve_preset("local", _layer1_overrides(cfg), 0, device=d) for d in ("cpu", "cuda:0"))
        assert size(cpu) == size(gpu) == ((cfg.num_envs or 1024), 300, 24)


def test_a_resume_compares_the_device_tier_by_the_values_it_resolved_to(tiny_local_dir, tmp_path):
    """A run saved before on_device existed (or on another device) resumes where its own sizes are given."""
    import json
    import shutil

    from modsnake_warp.train.run_dir import RunDir

    run = tmp_path / "old_cuda_run"
    shutil.copytree(tiny_local_dir, run)
    config = json.loads((run / "config.json").read_text())
    del config["preset"]["on_device"]  # what every run wrote before the tier
    (run / "config.json").write_text(json.dumps(config))
    precision = config["preset"]["runner"]["algorithm"]["use_mixed_precision"]  # "auto" as the run resolved it
    own = {"num_envs": 16, "eval_every": 0, "eval_episodes": 16,  # tiny_local_dir's settings
           "runner": {"algorithm": {"use_mixed_precision": precision}}}
    RunDir(str(run)).check_resume("local", resolve_preset("local", own, device="cuda:0"), None)
    without = {k: v for k, v in own.items() if k != "num_envs"}
    with pytest.raises(ConfigError, match=r"--resume: .* was trained with num_envs=16, this command gives 4096"):
        RunDir(str(run)).check_resume("local", resolve_preset("local", without, device="cuda:0"), None)
