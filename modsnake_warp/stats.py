"""Statistics over training seeds, as rliable recommends (Agarwal et al., "Deep RL at the Edge of the Statistical
Precipice", 2021): report every seed's value, the interquartile mean and a 95 % percentile-bootstrap interval,
never a mean alone. NumPy only, seeded, so a report rebuilt from the same runs prints the same interval.
"""

from __future__ import annotations

import numpy as np

#: Bootstrap resamples (rliable uses 50k for its figures; 10k keeps a report fast and moves the bounds < 1 %).
BOOTSTRAP_REPS = 10_000
#: Seed of the bootstrap's generator: the interval is a function of the values alone.
BOOTSTRAP_SEED = 0


def _values(values) -> np.ndarray:
    x = np.asarray(list(values), dtype=float).ravel()
    if x.size == 0:
        raise ValueError("stats: got no values, allowed: one or more finite numbers")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"stats: got {x.tolist()}, allowed: finite numbers only")
    return x


def iqm(values, axis: int = -1) -> np.ndarray | float:
    """Interquartile mean: the mean after dropping ``floor(n / 4)`` values from each end of the sorted ``values``
    (``scipy.stats.trim_mean(x, 0.25)``, what rliable computes). For n < 4 nothing is dropped: the mean."""
    x = np.sort(np.asarray(values, dtype=float), axis=axis)
    n = x.shape[axis]
    cut = n // 4
    kept = np.take(x, np.arange(cut, n - cut), axis=axis)
    out = kept.mean(axis=axis)
    return float(out) if np.ndim(out) == 0 else out


def bootstrap_ci(values, statistic=iqm, confidence: float = 0.95, reps: int = BOOTSTRAP_REPS,
                 seed: int = BOOTSTRAP_SEED) -> tuple[float, float]:
    """Percentile-bootstrap interval of ``statistic`` over ``values``: resample the values with replacement
    ``reps`` times, take the ``(1 - confidence) / 2`` and ``(1 + confidence) / 2`` quantiles of the statistic.

    ``statistic(x, axis=-1)`` must reduce the last axis (``iqm`` and ``np.mean`` do). With one value the
    interval is that value: there is no spread to resample, which says nothing about the spread of the method."""
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"bootstrap_ci.confidence: got {confidence}, allowed: 0 < confidence < 1")
    if reps < 1:
        raise ValueError(f"bootstrap_ci.reps: got {reps}, allowed: an integer >= 1")
    x = _values(values)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, x.size, size=(int(reps), x.size))
    stats = np.asarray(statistic(x[idx], axis=-1), dtype=float)
    alpha = (1.0 - confidence) / 2.0
    lo, hi = np.quantile(stats, [alpha, 1.0 - alpha])
    return float(lo), float(hi)


def seed_summary(per_seed: dict, censor_at: float | None = None) -> dict:
    """Per-seed values plus IQM and 95 % bootstrap interval of ``{seed: value or None}``.

    ``None`` is a seed that never got a value (a success threshold not reached within the budget): with
    ``censor_at`` it counts as that value and the IQM and interval become lower bounds (``"censored"`` says how
    many seeds were counted so); without it they are None."""
    seeds = list(per_seed)
    missing = [s for s in seeds if per_seed[s] is None]
    out = {"per_seed": dict(per_seed), "n": len(seeds), "censored": len(missing), "iqm": None, "ci95": None,
           "kind": "measured"}
    if missing and censor_at is None or not seeds:
        out["kind"] = "undefined (a seed has no value)"
        return out
    vals = [censor_at if per_seed[s] is None else per_seed[s] for s in seeds]
    out["iqm"] = iqm(vals)
    lo, hi = bootstrap_ci(vals)
    out["ci95"] = [lo, hi]
    if missing:
        out["kind"] = f"lower bound ({len(missing)} of {len(seeds)} seeds counted at {censor_at:g})"
    return out


def format_estimate(s: dict, scale: float = 1.0, unit: str = "", digits: int = 2) -> str:
    """'IQM [lo, hi]' of a :func:`seed_summary` (values divided by ``scale``), '≥ ' for a lower bound, '-' if
    undefined."""
    if s["iqm"] is None:
        return "-"

    def f(v):
        return f"{v / scale:.{digits}f}"

    lo, hi = s["ci95"]
    pre = "≥ " if s["censored"] else ""
    return f"{pre}{f(s['iqm'])}{unit} [{f(lo)}, {f(hi)}]"

