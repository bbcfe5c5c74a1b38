"""Could any theta have saved the goals that theta = 0 misses? A search per missed goal, no learning.

    python benchmarks/theta_oracle.py --local DIR [--folds 2] [--episodes 1000] [--candidates 64]
                                      [--goals validation|held-out] [--out FILE.json]

Runs theta = 0 (the whole-chain plan and the frozen fold alone) on ``--episodes`` goals, then replays each missed
goal from the very same start pose in ``--candidates`` worlds, each under one fixed sub-goal theta (raw, in
[-1, 1] per axis, ``ReuseConfig.subgoal_scale`` metres at 1), of four kinds: on every fold for the whole episode,
on the lower folds only (they move the last fold's base; its sub-goal stays the goal), on the last fold only, and
on every fold inside a window of the episode only (a detour, then the plan; default its first half). Candidate 0 is theta = 0 itself:
its replay must end where the first run did (the script checks it, so a replay that is not the same episode
cannot pass unnoticed). Layer 2 can learn only what some theta can do: if a kind rescues a large share of the
misses, layer 2's trouble is finding it (exploration); if none does, theta as built cannot close the gap.
"""

from __future__ import annotations

import argparse
import json
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import torch

KINDS = ("every_fold", "lower_folds", "last_fold", "detour")


def build_parser() -> argparse.ArgumentParser:
    """The script's flags."""
    from modsnake_warp.evaluate import add_goals_flag

    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    p.add_argument("--local", required=True, help="a local policy directory")
    p.add_argument("--folds", type=int, default=2)
    p.add_argument("--episodes", type=int, default=1000, help="goals of the theta = 0 run (default 1000)")
    p.add_argument("--candidates", type=int, default=64,
                   help="thetas tried per missed goal, candidate 0 theta = 0, the rest split over the kinds")
    p.add_argument("--seed", type=int, default=0, help="seed of the candidate thetas")
    p.add_argument("--fixed-detours", type=int, default=0,
                   help="also replay every goal (not just the misses) under each of this many goal-independent "
                        "detours (every fold, inside the detour window): what a detour costs the goals "
                        "theta = 0 reaches")
    p.add_argument("--detour-start", type=float, default=0.0, help="share of the episode before a detour starts")
    p.add_argument("--detour-end", type=float, default=0.5, help="share of the episode at which a detour ends")
    p.add_argument("--detour-scale", type=float, default=1.0, help="factor on the detours' raw theta (at most 1)")
    p.add_argument("--out", default=None, help="write the JSON here too")
    add_goals_flag(p)
    return p


def _start_state(env) -> dict:
    """Copies of what a fresh episode of ``env`` starts from, per world."""
    s = env.sim
    return {"q": s.joint_q.clone(), "qd": s.joint_qd.clone(), "command": s.command.clone(),
            "target": s.target.clone(), "goal_mount": env.goal_in_mount().clone(), "goal_world": env.goal_world().clone()}


def _load_start(env, state: dict, rows) -> None:
    """World w of ``env`` starts from world ``rows[w]`` of ``state`` (a :func:`_start_state`)."""
    import torch

    s = env.sim
    s.joint_q.copy_(state["q"][rows])
    s.joint_qd.copy_(state["qd"][rows])
    s.command.copy_(state["command"][rows])
    s.target.copy_(state["target"][rows])
    env.goal_in_mount().copy_(state["goal_mount"][rows])
    env.goal_world().copy_(state["goal_world"][rows])
    every = torch.ones(env.num_envs, dtype=torch.bool, device=env.device)
    s.refresh(every)
    env._on_reset(every)  # the plan and the sub-goals of the new start
    env._observe_global()
    env.prev_dist.copy_(env.dist)


def _episode(env, theta_at) -> "torch.Tensor":
    """One episode from the current start, theta_at(t) [W, n * 3] at global step t; final distances [W] (inf where
    a world diverged)."""
    from modsnake_warp.evaluate import first_episode_ends

    t = iter(range(env.max_episode_length))
    return first_episode_ends(env, None, lambda obs: theta_at(next(t)))


def check_flags(*, episodes: int, candidates: int, fixed_detours: int, detour_window: tuple[float, float],
                detour_scale: float) -> None:
    """One-line errors for the script's flags, naming the flag and its allowed range."""
    from modsnake_warp.validate import ConfigError

    if episodes < 1:
        raise ConfigError(f"--episodes: got {episodes}, allowed: >= 1")
    if candidates < 2:
        raise ConfigError(f"--candidates: got {candidates}, allowed: >= 2 (candidate 0 is theta = 0)")
    if fixed_detours < 0:
        raise ConfigError(f"--fixed-detours: got {fixed_detours}, allowed: >= 0")
    lo, hi = detour_window
    if not 0.0 <= lo < hi <= 1.0:
        raise ConfigError(f"--detour-start / --detour-end: got {lo} / {hi}, allowed: 0 <= start < end <= 1")
    if not 0.0 < detour_scale <= 1.0:
        raise ConfigError(f"--detour-scale: got {detour_scale}, allowed: 0 < scale <= 1")


def _check_replay(replay: "torch.Tensor", first: "torch.Tensor", where: str) -> float:
    """RuntimeError unless theta = 0 replayed (``replay``) ends where the first run did (``first``), both final
    distances [N]: else the replay is not the same episode. Returns their largest difference over the finite ones."""
    import torch

    if not torch.allclose(replay, first, atol=1e-4):
        worst = float((replay - first).abs().max())
        raise RuntimeError(f"theta = 0 replayed {where} ends {worst:.4f} m from the first run: the replay is not the "
                           "same episode")
    fin = first.isfinite()
    return float((replay[fin] - first[fin]).abs().max()) if fin.any() else 0.0


def _finite(x: float) -> float | None:
    """A distance for JSON: None where a world diverged (inf), which JSON cannot hold."""
    return round(x, 4) if x == x and abs(x) != float("inf") else None


def oracle(local, n: int, *, episodes: int, candidates: int, goal_seed: int, seed: int = 0, fixed_detours: int = 0,
           detour_window: tuple[float, float] = (0.0, 0.5), detour_scale: float = 1.0) -> dict:
    """The search of the module docstring over the fold policy ``local`` (a loaded policy directory)."""
    import torch

    check_flags(episodes=episodes, candidates=candidates, fixed_detours=fixed_detours, detour_window=detour_window,
                detour_scale=detour_scale)
    from modsnake_warp.envs import ReachConfig, ReuseConfig, ReuseEnv
    from modsnake_warp.evaluate import run_episodes

    task = ReachConfig()
    reuse = ReuseConfig(theta_folds=0)  # theta on every fold; the kinds below zero the folds they leave alone
    spec = local.spec.replace(n=n)
    env0 = ReuseEnv(spec, local, task=task, reuse=reuse, num_envs=episodes, seed=goal_seed)
    P = reuse.theta_per_fold(spec.k)
    env0.restart()
    start = _start_state(env0)
    base = run_episodes(env0, lambda obs: torch.zeros(env0.num_envs, n * P))
    final0 = torch.tensor(base["final_distance_m"], dtype=torch.float64)
    thr = task.success_threshold
    missed = (final0 >= thr).nonzero().flatten()
    m, K = int(missed.numel()), candidates
    out = {"folds": n, "episodes": episodes, "goal_seed": goal_seed, "success_threshold_m": thr,
           "episode_s": task.episode_seconds(n), "subgoal_scale_m": reuse.subgoal_scale, "candidates": K,
           "theta_zero_success_rate": base["success_rate"], "missed": m, "detour_window": list(detour_window)}
    if fixed_detours:  # a generator of its own: the candidates below do not depend on this flag
        out["fixed_detours"] = _fixed_detours(local, spec, task, reuse, start, final0, fixed_detours, goal_seed,
                                              detour_window, detour_scale, torch.Generator().manual_seed(seed + 1))
    g = torch.Generator().manual_seed(seed)
    if m == 0:
        return out
    # candidate thetas [K, n, P]: 0 is theta = 0, the others uniform in [-1, 1] per axis, split over the kinds
    raw = torch.rand(K, n, P, generator=g) * 2 - 1
    raw[0] = 0
    kind = [None] + [KINDS[(c - 1) % len(KINDS)] for c in range(1, K)]
    for c in range(1, K):
        if kind[c] == "lower_folds":
            raw[c, -1] = 0
        elif kind[c] == "last_fold":
            raw[c, :-1] = 0
    detour = torch.tensor([k == "detour" for k in kind])
    env = ReuseEnv(spec, local, task=task, reuse=reuse, num_envs=m * K, seed=goal_seed)
    rows = missed.repeat_interleave(K).to(env.device)  # world i*K + c: miss i under candidate c
    _load_start(env, start, rows)
    theta = raw.repeat(m, 1, 1).view(m * K, n * P).to(env.device)
    lo, hi = (round(env.max_episode_length * f) for f in detour_window)
    off = theta.clone()
    off[detour.repeat(m).to(env.device)] = 0  # the detours outside their window; the other kinds hold throughout
    final = _episode(env, lambda t: theta if lo <= t < hi else off).view(m, K)
    out["replay_of_theta_zero_max_diff_m"] = _check_replay(final[:, 0], final0[missed], "from the saved start")
    ok = final < thr  # [m, K]
    out["theta_zero_final_distance_of_misses_m"] = [_finite(float(x)) for x in final0[missed]]
    out["best_final_distance_of_misses_m"] = [_finite(float(x)) for x in final.min(1).values]
    out["rescued_by_any"] = int(ok[:, 1:].any(1).sum())
    by_kind = {}
    for k in KINDS:
        cols = torch.tensor([c for c in range(K) if kind[c] == k], dtype=torch.long)
        if cols.numel() == 0:
            continue
        sel = ok[:, cols]
        by_kind[k] = {"candidates": int(cols.numel()), "misses_rescued": int(sel.any(1).sum()),
                      "share_of_candidates_that_succeed": round(float(sel.double().mean()), 4)}
    out["by_kind"] = by_kind
    # the share of the whole goal set that some theta would reach: the ceiling a goal-conditioned theta could learn
    out["success_rate_if_every_rescue_were_found"] = round(base["success_rate"] + out["rescued_by_any"] / episodes, 4)
    return out


def _fixed_detours(local, spec, task, reuse, start, final0, D, goal_seed, window, scale, g) -> dict:
    """Every goal of ``start`` replayed under each of D goal-independent detours (raw theta uniform in
    [-scale, scale] on every fold inside the ``window`` of the episode (fractions), 0 outside): success per detour."""
    import torch

    from modsnake_warp.envs import ReuseEnv

    W, n, P = final0.numel(), spec.n, reuse.theta_per_fold(spec.k)
    env = ReuseEnv(spec, local, task=task, reuse=reuse, num_envs=W * (D + 1), seed=goal_seed)
    rows = torch.arange(W).repeat(D + 1).to(env.device)  # world d*W + w: goal w under detour d (0: theta = 0)
    _load_start(env, start, rows)
    raw = (torch.rand(D + 1, n * P, generator=g) * 2 - 1) * scale
    raw[0] = 0  # detour 0 is theta = 0: its replay must end where the first run did
    theta = raw.repeat_interleave(W, 0).to(env.device)
    zero = torch.zeros_like(theta)
    lo, hi = (round(env.max_episode_length * f) for f in window)
    final = _episode(env, lambda t: theta if lo <= t < hi else zero).view(D + 1, W)
    finite = final0.isfinite()
    _check_replay(final[0][finite], final0[finite], "on every goal")
    final = final[1:]
    thr = task.success_threshold
    ok, ok0 = final < thr, (final0 < thr).unsqueeze(0)
    return {"detours": D, "window": list(window), "scale": scale, "steps": [lo, hi],
            "success_rate_per_detour": [round(float(x), 4) for x in ok.double().mean(1)],
            "mean_success_rate": round(float(ok.double().mean()), 4),
            "theta_zero_hits_lost_per_detour": [int(x) for x in (ok0 & ~ok).sum(1)],
            "theta_zero_misses_rescued_per_detour": [int(x) for x in (~ok0 & ok).sum(1)]}


def main():
    args = build_parser().parse_args()
    from modsnake_warp.evaluate import goal_seed
    from modsnake_warp.policy_io import load_policy_dir
    from modsnake_warp.runtime import setup_runtime

    setup_runtime("cpu")
    res = oracle(load_policy_dir(args.local), args.folds, episodes=args.episodes, candidates=args.candidates,
                 goal_seed=goal_seed(args.goals), seed=args.seed, fixed_detours=args.fixed_detours,
                 detour_window=(args.detour_start, args.detour_end), detour_scale=args.detour_scale)
    res.update({"local": args.local, "goals": args.goals})
    text = json.dumps(res, indent=2)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")


if __name__ == "__main__":
    main()
