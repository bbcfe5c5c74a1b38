"""The comparison's two figures: success rate against env steps (the paper's Figure 4) and the task-reward
trend (its Figure 3), each a mean line with a min-max band over seeds."""

from __future__ import annotations

import numpy as np

COLORS = {"reuse": "tab:blue", "flat": "tab:orange", "a3c": "tab:green"}
LABELS = {"reuse": "policy reuse", "flat": "flat PPO (DPPO)", "a3c": "A3C"}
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


def _figure():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt, *plt.subplots(figsize=(7.5, 4.5), dpi=120)


def _finish(plt, fig, ax, path, title, ylabel):
    ax.set_xlabel("environment control steps (all worlds)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    tmp = f"{path}.tmp.png"
    fig.savefig(tmp)
    plt.close(fig)
    import os

    os.replace(tmp, path)


def _style(m: str):
    """(color, label, linestyle) of a method name ("reuse:N" = reuse with N layer-1 iterations)."""
    base, _, arg = m.partition(":")
    label = LABELS.get(base, base) + (f", layer 1 = {arg} it" if arg else "")
    return COLORS.get(base), label, (0, (5, 1, 1, 1)) if arg else "-"


def plot_success(path: str, runs: dict, cfg, target: float) -> None:
    """Held-out success vs env steps per method; the reuse method's layer-1 part (theta = 0 probe) dashed."""
    plt, fig, ax = _figure()
    for m in cfg.methods:
        pts = [runs[(m, s)]["points"] for s in cfg.seeds]
        xs, mean, lo, hi = _band([([p["env_steps"] for p in q], [p["success_rate"] for p in q]) for q in pts])
        color, label, ls = _style(m)
        if m.startswith("reuse"):
            split = min(runs[(m, s)].get("layer1_env_steps", 0) for s in cfg.seeds)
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
    _finish(plt, fig, ax, path, f"{cfg.eval_episodes} held-out goals, {len(cfg.seeds)} seeds (band: min-max)",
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
        ax.plot(xs, mean, color=color, ls=ls, label=label + (" (layer 2)" if m.startswith("reuse") else ""))
        ax.fill_between(xs, lo, hi, color=color, alpha=0.15)
    _finish(plt, fig, ax, path, f"training task reward (distance + proximity + progress), mean per "
            f"{cfg.budget / REWARD_BINS / 1e6:.1f}M-step bin",
            "mean reward per control step")
