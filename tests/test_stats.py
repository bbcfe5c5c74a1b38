"""Seed statistics (modsnake_warp.stats) against hand-computed values and an exhaustive bootstrap enumeration."""

import itertools

import numpy as np
import pytest

from modsnake_warp.stats import bootstrap_ci, format_estimate, iqm, seed_summary


def test_iqm_drops_a_quarter_from_each_end_by_hand():
    assert iqm([1, 2, 3, 4, 5, 6, 7, 100]) == pytest.approx(4.5)  # drops 1, 2 and 7, 100: mean of 3..6
    assert iqm([10, 0, 1, 2]) == pytest.approx(1.5)  # sorted 0 1 2 10, one off each end
    assert iqm([5, 1, 2, 3, 4]) == pytest.approx(3.0)  # floor(5 / 4) = 1 off each end: mean of 2, 3, 4
    assert iqm([3, 1, 2]) == pytest.approx(2.0)  # fewer than 4: nothing dropped, the mean
    assert iqm([7.0]) == 7.0
    np.testing.assert_allclose(iqm(np.array([[1, 2, 3, 4], [4, 4, 0, 100]]), axis=-1), [2.5, 4.0])


def _exact_quantile(dist: np.ndarray, q: float) -> float:
    """Smallest value whose CDF reaches q (inverted CDF) of an equally weighted list."""
    s = np.sort(dist)
    return float(s[int(np.ceil(q * len(s))) - 1])


def test_bootstrap_interval_matches_the_exhaustive_resampling_distribution():
    x = [0.0, 1.0, 2.0, 3.0]
    # The slow, obvious reference: every one of the 4^4 equally likely resamples and its IQM (sort, drop one
    # at each end, mean of the middle two).
    exact = np.array([np.mean(sorted(r)[1:3]) for r in itertools.product(x, repeat=4)])
    lo, hi = bootstrap_ci(x, reps=200_000)
    assert _exact_quantile(exact, 0.02) <= lo <= _exact_quantile(exact, 0.03)
    assert _exact_quantile(exact, 0.97) <= hi <= _exact_quantile(exact, 0.98)
    # Three values: the all-minimum resample has probability 1/27 > 2.5 %, so the bounds are the extremes.
    assert bootstrap_ci([0.0, 1.0, 10.0]) == (0.0, 10.0)
    assert bootstrap_ci([0.0, 1.0, 10.0], statistic=np.mean) == (0.0, 10.0)


def test_bootstrap_is_seeded_and_checks_its_input():
    x = [3.0, 9.0, 1.0, 4.0, 7.0, 2.0]
    assert bootstrap_ci(x) == bootstrap_ci(x)
    assert bootstrap_ci(x, seed=1) != bootstrap_ci(x, seed=2)
    assert bootstrap_ci([5.0]) == (5.0, 5.0)
    with pytest.raises(ValueError, match="confidence"):
        bootstrap_ci(x, confidence=1.0)
    with pytest.raises(ValueError, match="no values"):
        bootstrap_ci([])
    with pytest.raises(ValueError, match="finite"):
        bootstrap_ci([1.0, float("nan")])


def test_seed_summary_censors_seeds_without_a_value():
    s = seed_summary({0: 2.0e6, 1: 3.0e6, 2: 4.0e6})
    assert s["iqm"] == pytest.approx(3.0e6) and s["kind"] == "measured" and s["censored"] == 0
    assert s["ci95"] == [2.0e6, 4.0e6]  # three values: the extremes (see above)
    assert format_estimate(s, 1e6, "M") == "3.00M [2.00, 4.00]"
    c = seed_summary({0: 2.0e6, 1: None, 2: 4.0e6}, censor_at=10.0e6)
    assert c["iqm"] == pytest.approx(16.0e6 / 3) and c["censored"] == 1 and c["kind"].startswith("lower bound")
    assert c["per_seed"] == {0: 2.0e6, 1: None, 2: 4.0e6}
    assert format_estimate(c, 1e6, "M").startswith("≥ 5.33M")
    u = seed_summary({0: 1.0, 1: None})
    assert u["iqm"] is None and format_estimate(u) == "-"
