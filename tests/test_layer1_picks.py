"""benchmarks/layer1_picks.py: the iterate a shorter layer-1 run would have kept, read off a longer run's history.
The expected picks are worked out by hand on rigged histories, not by calling the rule the script uses."""

import importlib.util
import json
import os

import pytest

BENCH = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks")


def _load():
    spec = importlib.util.spec_from_file_location("bench_layer1_picks", os.path.join(BENCH, "layer1_picks.py"))
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


# iteration: (one fold alone, 8-fold stack); the stack at 25 is the best of all, but before stack_validation_from
HISTORY = {25: (0.50, 0.99), 50: (0.90, 0.60), 100: (0.95, 0.70), 125: (0.96, 0.90), 150: (0.97, 0.80),
           175: (0.98, 0.85), 200: (0.97, 0.95)}


def _history():
    return [{"iteration": it, "success_rate": a, "stack_success_rate": s} for it, (a, s) in HISTORY.items()]


@pytest.mark.parametrize("at, every, from_it, kept, best_alone", [
    (200, None, 100, 200, 0.98),  # the best stack from 100 on
    (175, None, 100, 125, 0.98),  # cut before 200: 125's 0.90 beats 150's and 175's
    (100, None, 100, 100, 0.95),  # the one probed validation
    (50, None, 100, 50, 0.90),  # no probe yet: the best fold alone
    (150, 50, 100, 150, 0.97),  # every 50: 100 / 150 only (125's 0.90 dropped)
    (200, None, 25, 25, 0.98),  # probes from 25: the early stack wins
])
def test_picks_of_a_cut_history(at, every, from_it, kept, best_alone):
    row = _load().picks(_history(), at, from_it, every)
    assert row["iteration"] == kept
    assert row["alone"] == HISTORY[kept][0]
    assert row["best_alone"] == best_alone
    assert row["stack"] == (HISTORY[kept][1] if kept >= from_it else None)


def test_fold_pick_report_as_a_history(tmp_path):
    report = {"runs": {"/tmp/fp/s0": {
        f"it_{it:05d}": {"iteration": it, "alone": a, "stack": {"8": [s, 0.0], "2": [0.0, 0.0]}}
        for it, (a, s) in HISTORY.items() if it >= 100}}}
    path = tmp_path / "fold_pick.json"
    path.write_text(json.dumps(report))
    mod = _load()
    hist = mod.read_history(f"{path}:/tmp/fp/s0")
    assert [e["iteration"] for e in hist] == [100, 125, 150, 175, 200]
    assert mod.picks(hist, 175, 100)["iteration"] == 125
    assert mod.read_history(f"{path}:/tmp/fp/s0:8:1")[0]["stack_success_rate"] == 0.0  # the other half
    with pytest.raises(SystemExit, match="--variant: .*run '/tmp/fp/s9' not in"):
        mod.read_history(f"{path}:/tmp/fp/s9")
    with pytest.raises(SystemExit, match="N got '6', allowed: 2, 8"):
        mod.read_history(f"{path}:/tmp/fp/s0:6")
    with pytest.raises(SystemExit, match="HALF got '2', allowed: 0 or 1"):
        mod.read_history(f"{path}:/tmp/fp/s0:8:2")
    with pytest.raises(SystemExit, match="--variant: .*no such file"):
        mod.read_history(str(tmp_path / "missing.json"))


def test_a_length_that_is_not_a_validation_is_refused():
    """A run of T iterations validates at T: a history without a validation there cannot stand for it."""
    mod = _load()
    with pytest.raises(SystemExit, match="not a validation iteration"):
        mod.picks(_history(), 160, 100)
    with pytest.raises(SystemExit, match="not a validation iteration"):
        mod.picks(_history(), 175, 100, every=50)
