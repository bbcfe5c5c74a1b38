"""Design tools under benchmarks/ evaluate on the validation goals unless told otherwise: held-out goals are for
final reported numbers only (issue 14 §4)."""

import glob
import importlib.util
import os

import pytest

from modsnake_warp.evaluate import HELD_OUT_SEED, VALIDATION_SEED, goal_seed

BENCH = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks")


def _load(name):
    spec = importlib.util.spec_from_file_location(f"bench_{name}", os.path.join(BENCH, f"{name}.py"))
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("name, argv", [("zero_theta", ["--local", "runs/local"]), ("theta_ablation", ["runs/g"]),
                                        ("miss_distances", ["--policy", "runs/g"])])
def test_design_scripts_default_to_the_validation_goals(name, argv):
    mod = _load(name)
    args = mod.build_parser().parse_args(argv)
    assert args.goals == "validation" and goal_seed(args.goals) == VALIDATION_SEED
    held = mod.build_parser().parse_args([*argv, "--goals", "held-out"])
    assert goal_seed(held.goals) == HELD_OUT_SEED
    with pytest.raises(SystemExit):
        mod.build_parser().parse_args([*argv, "--goals", "test"])


def test_no_benchmark_script_picks_the_held_out_goals_itself():
    # Every script that evaluates a policy must take --goals (modsnake_warp.evaluate's), and none names the
    # held-out seed itself.
    for path in glob.glob(os.path.join(BENCH, "*.py")):
        text = open(path).read()
        assert "HELD_OUT_SEED" not in text, path
        if "run_episodes" in text or "evaluate_policy_dir" in text:
            assert "add_goals_flag(" in text and "goal_seed(" in text, path


def test_miss_summary_counts_near_misses_and_diverged_episodes():
    """Hand-counted: 10 episodes at a 2 cm threshold, 4 successes; misses at 2, 3, 3.9, 5, 10 cm and one diverged
    (inf); near misses (below 4 cm): 3 of 6."""
    mod = _load("miss_distances")
    d = [0.001, 0.005, 0.01, 0.0199, 0.02, 0.03, 0.039, 0.05, 0.1, float("inf")]
    r = mod.miss_summary(d, 0.02)
    assert (r["episodes"], r["misses"], r["diverged"]) == (10, 6, 1) and r["success_rate"] == pytest.approx(0.4)
    assert r["misses_within_twice_threshold"] == pytest.approx(0.5)
    assert r["miss_distance_quantiles_m"]["50"] == pytest.approx(0.039)  # of the 5 finite misses
