"""Held-out evaluation: run a deterministic policy for one episode on N goals and report success."""

from __future__ import annotations

import torch

#: Seed of the held-out goal streams; training seeds are small integers, so these goals are never trained on.
HELD_OUT_SEED = 1_000_003
#: Seed of the validation goals that training evaluates on while it runs (curves, best-checkpoint choice):
#: disjoint from the held-out test goals, so choosing a checkpoint never looks at them.
VALIDATION_SEED = 2_000_003
#: ``--goals`` name -> the seed of that goal stream. Design studies (benchmarks/: anchors, ablations, curricula,
#: presets) choose on the validation goals; the held-out goals are for the final reported numbers only, so a
#: design choice never looks at the test set. Every benchmark script that evaluates for design takes ``--goals``.
GOAL_SEEDS = {"validation": VALIDATION_SEED, "held-out": HELD_OUT_SEED}
DEFAULT_GOALS = "validation"
#: The arm the success threshold is set for (2 folds x 6 links x 0.1 m): the reach-relative rate scales the threshold
#: with the arm's length (2 cm per 1.2 m), a figure beside the task's, never in its place (issue 29) [m].
REACH_RELATIVE_ARM_M = 1.2


def add_goals_flag(parser) -> None:
    """Add ``--goals {validation,held-out}`` (default validation) to an argparse parser."""
    parser.add_argument("--goals", choices=sorted(GOAL_SEEDS), default=DEFAULT_GOALS,
                        help="goal stream: validation (default; for design choices) or held-out (final numbers only)")


def goal_seed(goals: str) -> int:
    """The seed of the goal stream named ``goals``."""
    if goals not in GOAL_SEEDS:
        raise ValueError(f"--goals: got {goals!r}, allowed: {sorted(GOAL_SEEDS)}")
    return GOAL_SEEDS[goals]


def reach_relative_threshold(spec, threshold: float) -> float:
    """The success ``threshold`` [m] scaled by ``spec``'s arm length (dof x link length) over
    :data:`REACH_RELATIVE_ARM_M`: 2 cm on the 2 x 6 arm, 4 cm on 4 x 6, 1 cm on one fold [m]."""
    return threshold * spec.dof * spec.link_length / REACH_RELATIVE_ARM_M


@torch.inference_mode()
def first_episode_ends(env, obs, act) -> torch.Tensor:
    """Step ``env`` from ``obs`` with ``act(obs) -> actions`` for one episode's steps; every world's final distance
    [num_envs] float64 at its first episode end: the time-out at the last step, or earlier where a world diverged
    (the env restarts it at once and reports it done with final distance inf, a failure)."""
    final = torch.full((env.num_envs,), float("nan"), dtype=torch.float64)
    for _ in range(env.max_episode_length):
        obs, _, dones, _ = env.step(act(obs))
        dones = dones.cpu()
        first = dones & final.isnan()
        if bool(first.any()):
            ended = torch.full_like(final, float("nan"))
            ended[dones] = env.last_final_dist.double().cpu()
            final[first] = ended[first]
    if bool(final.isnan().any()):
        raise RuntimeError("evaluation env did not end every episode together; construct it fresh")
    return final


@torch.inference_mode()
def run_episodes(env, act) -> dict:
    """One full episode in every world of ``env`` (restarted, so the same goals every call) with ``act(obs_tensordict) -> actions``.

    Returns ``success_rate``, ``mean_final_distance_m``, ``median_final_distance_m``, ``episodes``,
    ``diverged_episodes`` (failures with final distance inf), the per-episode ``final_distance_m`` list and
    ``success_rate_reach_relative``: the share within the threshold scaled by the arm's length over
    :data:`REACH_RELATIVE_ARM_M` (``reach_relative_threshold_m``; 4 cm on 4 folds), labelled as such wherever shown.
    """
    obs = env.restart()
    goal_r = env.goal_in_mount().norm(dim=1).double().cpu()
    final = first_episode_ends(env, obs, act)
    thr = env.cfg.success_threshold
    rel = reach_relative_threshold(env.spec, thr)
    ok = final < thr
    reach = float(env.spec.dof * env.spec.link_length)
    edges = [reach * f for f in (0.0, 0.2, 0.4, 0.6, 0.8, 1.0001)]
    bins = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        inside = (goal_r >= lo) & (goal_r < hi)
        if bool(inside.any()):
            bins.append({"goal_distance_m": [round(lo, 3), round(min(hi, reach), 3)], "episodes": int(inside.sum()),
                         "success_rate": float(ok[inside].double().mean())})
    return {
        "success_rate": float((final < thr).double().mean()),
        "mean_final_distance_m": float(final.mean()),
        "median_final_distance_m": float(final.median()),
        "episodes": int(final.numel()),
        "diverged_episodes": int(final.isinf().sum()),  # worlds whose physics went non-finite (failures)
        "success_threshold_m": thr,
        "success_rate_reach_relative": float((final < rel).double().mean()),
        "reach_relative_threshold_m": round(rel, 6),
        "success_by_goal_distance": bins,
        "final_distance_m": [round(float(x), 6) for x in final],
    }


def evaluate_policy_dir(path: str, episodes: int, seed: int | None, device: str, spec_overrides=None) -> dict:
    """Evaluate the deterministic policy in ``path`` on ``episodes`` held-out goals (see `modsnake eval`), on its
    own snake or on one with ``spec_overrides`` (refused if its folds then differ from the trained ones)."""
    from . import validate as v
    from .budget import check_eval_fits
    from .envs.stages import policy_env
    from .policy_io import load_policy_dir
    from .train.presets import MAX_WORLDS

    v.int_in_range("--episodes", episodes, 1, MAX_WORLDS)
    if seed is not None:
        v.int_in_range("--seed", seed, 0, v.MAX_SEED)
    pol = load_policy_dir(path, device)
    spec = pol.spec.replace(**spec_overrides) if spec_overrides else pol.spec
    check_eval_fits(device=device, episodes=episodes, links=spec.dof)
    env = policy_env(pol, spec, episodes, device, HELD_OUT_SEED if seed is None else seed)
    res = run_episodes(env, lambda obs: pol.policy(obs["policy"]))
    res.update(policy=path, stage=pol.stage, seed=HELD_OUT_SEED if seed is None else seed)
    return res
