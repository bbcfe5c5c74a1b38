"""Memory a training run will need, checked before anything is built: a run whose buffers cannot fit is refused
with one line, instead of swapping the machine to a halt or dying in an allocation minutes later.

The per-world cost is measured, not derived (2026-12-13, CPU, Featherstone, this repository's envs; resident
memory growth of building the env and the PPO trainer at 2,048 and 16,384 worlds):

- env: 18.2 kB per world for a 6-link fold, 46.1 kB for the 12-link 2x6 snake; fitted as
  ``2223 * D + 135 * D**2`` bytes for D links (Newton's model and states, Featherstone's per-articulation
  mass matrices and Jacobians, our observation and reward buffers);
- PPO rollout storage: 157 B per world and step for the fold (obs 30, 6 actions), 300 B for the 2x6 flat
  policy; about ``4 * (obs + 2 * actions + 4)`` bytes.

The estimate takes 1.5 times those numbers (allocator slack, torch's temporaries in the update) and adds the
validation and held-out evaluation envs.
"""

from __future__ import annotations

import os

from .validate import ConfigError

#: Safety factor over the measured per-world costs [-].
MARGIN = 1.5


def env_bytes(worlds: int, links: int) -> float:
    """Measured memory of an env of ``worlds`` worlds of ``links`` links [B]."""
    return worlds * (2223.0 * links + 135.0 * links * links)


def storage_bytes(worlds: int, steps: int, obs_dim: int, act_dim: int) -> float:
    """PPO rollout storage of ``worlds`` x ``steps`` transitions [B]."""
    return worlds * steps * 4.0 * (obs_dim + 2 * act_dim + 4)


def run_bytes(*, worlds: int, links: int, steps: int, obs_dim: int, act_dim: int, eval_worlds: int) -> float:
    """Estimated peak memory of a PPO run: its env, its rollout storage and two evaluation envs [B]."""
    total = env_bytes(worlds, links) + storage_bytes(worlds, steps, obs_dim, act_dim) + 2 * env_bytes(eval_worlds, links)
    return MARGIN * total


def available_bytes(device: str) -> float | None:
    """Memory free for the run on ``device`` [B]: MemAvailable of /proc/meminfo on the CPU, the free GPU memory
    on CUDA; None where it cannot be read (then nothing is refused)."""
    if str(device).startswith("cuda"):
        try:
            import torch

            free, _ = torch.cuda.mem_get_info(torch.device(device))
            return float(free)
        except Exception:  # no CUDA runtime in this torch, or a bad index: the run itself reports it
            return None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except OSError:
        pass
    try:
        return float(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def check_run_fits(*, device: str, worlds: int, links: int, steps: int, obs_dim: int, act_dim: int,
                   eval_worlds: int, available: float | None = None) -> float:
    """Raise ConfigError naming preset.num_envs if the run's estimated memory exceeds what ``device`` has free
    (``available`` overrides the reading); returns the estimate [B]."""
    need = run_bytes(worlds=worlds, links=links, steps=steps, obs_dim=obs_dim, act_dim=act_dim,
                     eval_worlds=eval_worlds)
    free = available_bytes(device) if available is None else available
    if free is not None and need > free:
        fit = int(worlds * free / need)
        raise ConfigError(
            f"preset.num_envs: {worlds} worlds of {links} links x {steps} steps need about {need / 1e9:.1f} GB "
            f"(measured per-world cost x {MARGIN:g}), {device} has {free / 1e9:.1f} GB free; allowed: about "
            f"{max(fit, 0)} worlds or fewer (or fewer preset.eval_episodes / runner.num_steps_per_env)"
        )
    return need


def check_eval_fits(*, device: str, episodes: int, links: int, available: float | None = None) -> float:
    """Raise ConfigError naming --episodes if an evaluation env of ``episodes`` worlds (one per held-out goal) of
    ``links`` links would not fit in what ``device`` has free; returns the estimate [B]."""
    need = MARGIN * env_bytes(episodes, links)
    free = available_bytes(device) if available is None else available
    if free is not None and need > free:
        raise ConfigError(f"--episodes: {episodes} goals (one world each) of {links} links need about "
                          f"{need / 1e9:.1f} GB, {device} has {free / 1e9:.1f} GB free; allowed: about "
                          f"{max(int(episodes * free / need), 0)} or fewer")
    return need
