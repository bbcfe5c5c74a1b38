"""The comparison's figures: success rate against env steps (the paper's Figure 4) and the task-reward trend
(its Figure 3), each a mean line with a min-max band over seeds; and, over several comparisons, env steps to
the success targets against the snake's DOF."""

from __future__ import annotations

import numpy as np

COLORS = {"reuse": "tab:blue", "reuse_pretrained": "tab:purple", "flat": "tab:orange", "a3c": "tab:green",
          "ik": "0.35", "skrl_ppo": "tab:brown", "mappo": "tab:red", "ippo": "tab:pink"}
LABELS = {"reuse": "policy reuse (layer 1 counted)", "reuse_pretrained": "policy reuse, trained fold policy (layer 2 only)",
          "flat": "flat PPO (DPPO)", "a3c": "A3C", "ik": "resolved-rate IK (textbook controller, no learning)",
          "skrl_ppo": "skrl PPO (flat)", "mappo": "skrl MAPPO, one agent per fold", "ippo": "skrl IPPO, one agent per fold"}
#: Bins of the reward trend: per-iteration rewards swing with the phase of the (synchronised) episodes.
REWARD_BINS = 50


def _band(series):
    """[(x, y), ...] per seed -> common x, mean, min, max (each seed interpolated onto the union of the x's,
    never extrapolated past its own last point)."""
    xs = np.unique(np.concatenate([np.asarray(x, float) for x, _ in series]))
    last = min(float(np.max(x)) for x, _ in series)
    xs = xs[xs <= last]
    ys = np.stack([np.interp(xs, np.asarray(x, float), np.asarray(y, float)) for x, y in series])
    return xs, ys.mean(0), ys.min(0), ys.max(0)


def _binned(x, y, edges):
    """Mean of y per bin of x (bins without points dropped) -> (bin centres, means)."""
    idx = np.clip(np.digitize(x, edges) - 1, 0, len(edges) - 2)
    keep = np.unique(idx)
    return (0.5 * (edges[keep] + edges[keep + 1]), np.array([y[idx == i].mean() for i in keep]))


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")  # headless: figures are files
    import matplotlib.pyplot as plt

    return plt


def _figure():
    plt = _pyplot()
    return plt, *plt.subplots(figsize=(7.5, 4.5), dpi=120)


def _finish(plt, fig, ax, path, title, ylabel, xlabel="environment control steps (all worlds)"):
    for a in np.atleast_1d(ax):
        a.set_xlabel(xlabel)
        a.grid(alpha=0.3)
        if a.get_legend_handles_labels()[0]:  # an ik-only comparison has no reward curve
            a.legend(loc="best", fontsize=8)
    np.atleast_1d(ax)[0].set_ylabel(ylabel)
    (fig.suptitle if np.ndim(ax) else ax.set_title)(title, fontsize=10)
    fig.tight_layout()
    tmp = f"{path}.tmp.png"
    fig.savefig(tmp)
    plt.close(fig)
    import os

    os.replace(tmp, path)


def base_of(m: str) -> str:
    """"reuse:100" -> "reuse"."""
    return m.partition(":")[0]


def _style(m: str):
    """(color, label, linestyle) of a method name ("reuse:N" = reuse with N layer-1 iterations)."""
    base, _, arg = m.partition(":")
    label = LABELS.get(base, base) + (f", layer 1 = {arg} it" if arg else "")
    return COLORS.get(base), label, (0, (5, 1, 1, 1)) if arg else "-"


def plot_success(path: str, runs: dict, cfg, target: float, resolution: int | None = None) -> None:
    """Held-out success vs env steps per method (up to the budget); the reuse method's layer-1 part (theta = 0
    probe) dotted; the title states the curves' step resolution (largest gap between evaluations). A ``cfg`` with
    ``seeds_of`` (method -> its seeds) draws methods of different seed counts together, each labelled with its own."""
    plt, fig, ax = _figure()
    seeds_of = getattr(cfg, "seeds_of", None) or {m: list(cfg.seeds) for m in cfg.methods}
    uneven = len({tuple(v) for v in seeds_of.values()}) > 1  # methods of other seeds: each label says its own
    for m in cfg.methods:
        seeds = seeds_of[m]
        pts = [runs[(m, s)]["points"] for s in seeds]
        if base_of(m) == "ik":  # no learning: one evaluation, drawn across the budget
            color, label, _ = _style(m)
            ax.axhline(100 * float(np.mean([q[-1]["success_rate"] for q in pts])), color=color, ls="--", lw=1.2,
                       label=label)
            continue
        xs, mean, lo, hi = _band([([p["env_steps"] for p in q], [p["success_rate"] for p in q]) for q in pts])
        color, label, ls = _style(m)
        if uneven:
            label = f"{label} ({len(seeds)} seed{'s' if len(seeds) != 1 else ''})"
        split = min(runs[(m, s)].get("layer1_env_steps", 0) for s in seeds)
        if split > 0:
            one = xs <= split
            ax.plot(xs[one], 100 * mean[one], ":", color=color, alpha=0.8, lw=1.2,
                    label=f"{label}: during layer 1 (stack at theta = 0)")
            ax.plot(xs[~one | (xs == split)], 100 * mean[~one | (xs == split)], color=color, ls=ls, label=label)
            ax.axvline(split, color=color, alpha=0.3, lw=1, ls=ls)
        else:
            ax.plot(xs, 100 * mean, color=color, ls=ls, label=label)
        ax.fill_between(xs, 100 * lo, 100 * hi, color=color, alpha=0.15)
    ax.axhline(100 * target, color="k", lw=0.8, ls=":", label=f"{100 * target:.0f} % target")
    ax.set_ylim(-2, 102)
    ax.set_xlim(0, cfg.budget)
    res = "" if resolution is None else f", step resolution {resolution / 1e6:.3g}M"
    _finish(plt, fig, ax, path, f"{getattr(cfg, 'folds', 2)} folds: {cfg.eval_episodes} held-out goals, "
            f"{'seeds in the legend' if uneven else f'{len(cfg.seeds)} seed' + ('s' if len(cfg.seeds) != 1 else '')} "
            f"(band: min-max)\nevaluated every {cfg.eval_every / 1e6:.3g}M steps{res}",
            "success rate [%]")


def plot_rewards(path: str, runs: dict, cfg) -> None:
    """Mean per-step task reward (last tip to goal) vs env steps per method."""
    plt, fig, ax = _figure()
    for m in cfg.methods:
        series = [([r["env_steps"] for r in runs[(m, s)]["rewards"]], [r["task_reward"] for r in runs[(m, s)]["rewards"]])
                  for s in cfg.seeds]
        if not all(len(x) for x, _ in series):
            continue
        edges = np.linspace(0.0, cfg.budget, REWARD_BINS + 1)
        series = [_binned(np.asarray(x, float), np.asarray(y, float), edges) for x, y in series]
        xs, mean, lo, hi = _band(series)
        color, label, ls = _style(m)
        ax.plot(xs, mean, color=color, ls=ls, label=label + (" (layer 2)" if base_of(m) == "reuse" else ""))
        ax.fill_between(xs, lo, hi, color=color, alpha=0.15)
    _finish(plt, fig, ax, path, f"training task reward (distance + proximity + progress), mean per "
            f"{cfg.budget / REWARD_BINS / 1e6:.1f}M-step bin",
            "mean reward per control step")


def plot_scaling(path: str, rows: list[dict], targets) -> None:
    """Env steps to each success target (one panel per target) against DOF, one line per method: the IQM over
    seeds with its 95 % bootstrap interval; hollow triangles are lower bounds (some seeds never reached the
    target and count at the budget), filled down-triangles at a floor below every other value are methods at the
    target at step 0 (no place on a log axis), a grey bar marks each comparison's budget."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(targets), figsize=(5.0 * len(targets), 4.2), dpi=120, sharey=True)
    key = {targets[0]: "to_low_target", targets[-1]: "to_target"}
    # A method at the target from step 0 (a trained fold policy at theta = 0) has no place on a log axis: it is
    # drawn at a floor below every other value, as a filled down-triangle.
    positive = [v for r in rows for k in key.values() for v in (r[k]["iqm"], r[k]["ci95"][0]) if v]
    floor = 0.3 * min(positive + [r["step_resolution"] for r in rows if r["step_resolution"]] or [1.0])
    at_zero_drawn = False
    for ax, rate in zip(np.atleast_1d(axes), targets):
        for m in dict.fromkeys(r["method"] for r in rows):
            mine = sorted((r for r in rows if r["method"] == m), key=lambda r: r["dof"])
            color, label, ls = _style(m)
            dof = np.array([r["dof"] for r in mine], float)
            est = [r[key[rate]] for r in mine]
            y = np.array([e["iqm"] for e in est], float)
            lo = np.array([e["ci95"][0] for e in est], float)
            hi = np.array([e["ci95"][1] for e in est], float)
            censored = np.array([e["censored"] > 0 for e in est])
            at_zero = y <= 0
            y, lo, hi = np.maximum(y, floor), np.maximum(lo, floor), np.maximum(hi, floor)
            ax.plot(dof, y, color=color, ls=ls, lw=1.2, label=label)
            if at_zero.any():
                ax.plot(dof[at_zero], y[at_zero], "v", color=color, ms=9)
                at_zero_drawn = True
            censored &= ~at_zero
            ok = ~censored & ~at_zero
            ax.errorbar(dof[ok], y[ok], yerr=[y[ok] - lo[ok], hi[ok] - y[ok]], fmt="o", color=color, capsize=3, ms=5)
            if censored.any():
                ax.plot(dof[censored], y[censored], "^", mfc="none", color=color, ms=9)
        for r in rows:  # the budget of every comparison: where a method that never got there is drawn
            ax.plot([r["dof"] - 0.8, r["dof"] + 0.8], [r["budget"]] * 2, color="0.5", lw=2)
        ax.set_yscale("log")
        ax.set_xticks(sorted({r["dof"] for r in rows}))
        ax.set_title(f"to {100 * rate:.0f} % held-out success", fontsize=9)
    np.atleast_1d(axes)[0].plot([], [], "^", mfc="none", color="k", label="lower bound (seeds at budget)")
    np.atleast_1d(axes)[0].plot([], [], color="0.5", lw=2, label="budget")
    if at_zero_drawn:
        np.atleast_1d(axes)[0].plot([], [], "v", color="k", label="at the target at step 0 (drawn at the floor)")
    res = max(r["step_resolution"] for r in rows)
    _finish(plt, fig, axes, path, "env steps to the target against the snake's DOF (IQM over seeds, 95 % "
            f"bootstrap interval); step resolution up to {res / 1e6:.3g}M", "environment control steps", xlabel="degrees of freedom (n folds x k joints)")
