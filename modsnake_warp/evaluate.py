"""Held-out evaluation: run a deterministic policy for one episode on N goals and report success."""

from __future__ import annotations

import torch

#: Seed of the held-out goal streams; training seeds are small integers, so these goals are never trained on.
HELD_OUT_SEED = 1_000_003


@torch.inference_mode()
def run_episodes(env, act) -> dict:
    """One full episode in every world of ``env`` (restarted, so the same goals every call) with ``act(obs_tensordict) -> actions``.

    Returns ``success_rate``, ``mean_final_distance_m``, ``median_final_distance_m``, ``episodes`` and the
    per-episode ``final_distance_m`` list.
    """
    obs = env.restart()
    for _ in range(env.max_episode_length):
        obs, _, dones, _ = env.step(act(obs))
    if not bool(dones.all()):
        raise RuntimeError("evaluation env did not end every episode together; construct it fresh")
    final = env.last_final_dist.double().cpu()
    thr = env.cfg.success_threshold
    return {
        "success_rate": float((final < thr).double().mean()),
        "mean_final_distance_m": float(final.mean()),
        "median_final_distance_m": float(final.median()),
        "episodes": int(final.numel()),
        "success_threshold_m": thr,
        "final_distance_m": [round(float(x), 6) for x in final],
    }
