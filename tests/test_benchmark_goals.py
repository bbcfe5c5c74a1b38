"""Design tools under benchmarks/ evaluate on the validation goals unless told otherwise: held-out goals are for
final reported numbers only (issue 14 §4)."""

import glob
import importlib.util
import os

import pytest

from modsnake_warp.evaluate import HELD_OUT_SEED, VALIDATION_SEED

BENCH = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks")


def _load(name):
    spec = importlib.util.spec_from_file_location(f"bench_{name}", os.path.join(BENCH, f"{name}.py"))
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("name, argv", [("zero_theta", ["--local", "runs/local"]), ("theta_ablation", ["runs/g"])])
def test_design_scripts_default_to_the_validation_goals(name, argv):
    mod = _load(name)
    goals = _load("design_goals")
    args = mod.build_parser().parse_args(argv)
    assert args.goals == "validation" and goals.goal_seed(args.goals) == VALIDATION_SEED
    held = mod.build_parser().parse_args([*argv, "--goals", "held-out"])
    assert goals.goal_seed(held.goals) == HELD_OUT_SEED
    with pytest.raises(SystemExit):
        mod.build_parser().parse_args([*argv, "--goals", "test"])


def test_no_benchmark_script_picks_the_held_out_goals_itself():
    # Every script that evaluates a policy must take --goals, and only design_goals.py names the held-out seed.
    for path in glob.glob(os.path.join(BENCH, "*.py")):
        text = open(path).read()
        if os.path.basename(path) == "design_goals.py":
            continue
        assert "HELD_OUT_SEED" not in text, path
        if "run_episodes" in text or "evaluate_policy_dir" in text:
            assert "add_goals_flag(" in text and "goal_seed(" in text, path
