"""A preset's partial presets by fold count (``from_folds``): which tiers apply to which n, and who wins."""

import pytest

from modsnake_warp.train.driver import resolve_preset
from modsnake_warp.train.presets import with_fold_tiers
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
