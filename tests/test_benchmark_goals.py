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
                                        ("miss_distances", ["--policy", "runs/g"]),
                                        ("fold_pick", ["--runs", "runs/l", "--out", "x.json"]),
                                        ("eval_processes", ["--local", "runs/l"])])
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


def test_fold_pick_judges_each_rule_on_the_half_it_did_not_pick_on():
    """Two iterates, stacks of 2 and 8 folds, success per (even, odd) half of the goals, worked by hand."""
    mod = _load("fold_pick")
    points = [{"iteration": 10, "alone": 0.99, "stack": {"2": [0.9, 0.8], "8": [0.1, 0.2]}},
              {"iteration": 20, "alone": 0.98, "stack": {"2": [0.7, 0.6], "8": [0.9, 0.1]}}]
    rep = mod.rule_scores(points, [2, 8])
    # the 2-fold rule picks 10 on both halves and reads the other half: 8 folds (0.2 + 0.1) / 2
    assert rep["n=2"]["picked_iterations"] == [10, 10]
    assert rep["n=2"]["judged"]["8"] == pytest.approx(0.15) and rep["n=2"]["judged"]["2"] == pytest.approx(0.85)
    # the 8-fold rule picks 20 on the even half and 10 on the odd one; judged on the other half each: 0.1 and
    # 0.1 (on the same half it would read 0.9 and 0.2)
    assert rep["n=8"]["picked_iterations"] == [20, 10] and rep["n=8"]["judged"]["8"] == pytest.approx(0.1)
    assert rep["alone"]["picked_iterations"] == [10, 10]
    # the mean: 10 scores 0.5 / 0.5, 20 0.8 / 0.35 -> 20, then 10; 2 folds (0.6 + 0.9) / 2, 8 folds 0.1
    assert rep["mean"]["picked_iterations"] == [20, 10]
    assert rep["mean"]["judged"]["2"] == pytest.approx(0.75) and rep["mean"]["judged_min"] == pytest.approx(0.1)
    assert rep["n=8 gated"]["picked_iterations"] == [20, 10]  # both within a point of the best alone: as n=8
    # a stack that flatters a fold 8 points worse alone: n=8 keeps it, the gated rule the later fold
    points = [{"iteration": 10, "alone": 0.90, "stack": {"2": [0.5, 0.5], "8": [0.9, 0.9]}},
              {"iteration": 20, "alone": 0.98, "stack": {"2": [0.6, 0.6], "8": [0.2, 0.3]}}]
    rep = mod.rule_scores(points, [2, 8])
    assert rep["n=8"]["picked_iterations"] == [10, 10] and rep["n=8 gated"]["picked_iterations"] == [20, 20]
    assert rep["n=8 gated"]["judged"]["8"] == pytest.approx(0.25)
    assert mod.split_folds([2, 3, 4, 6, 8], 2) == [[8], [2, 3, 4, 6]]
