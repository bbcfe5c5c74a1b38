"""A3C (asynchronous advantage actor-critic), the paper's second baseline, written here: no kept library has it.

Several worker processes (``torch.multiprocessing``, spawn), each with its own batch of Newton worlds (a
:class:`~modsnake_warp.envs.FlatEnv` of its own seed), roll out ``n_steps`` with a private copy of the model,
compute n-step advantages, and write their gradients into ONE shared actor-critic whose Adam statistics live in
shared memory too; the optimizer steps without a lock (Hogwild). Environment steps are counted in a shared
counter; every worker stops when the budget is spent.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass

import torch
import torch.multiprocessing as mp
from torch import nn


@dataclass(kw_only=True)
class A3CConfig:
    """A3C settings (network sizes match the flat PPO preset's)."""

    workers: int = 2  # asynchronous worker processes [-]
    worlds_per_worker: int = 64  # Newton worlds each worker steps [-]
    n_steps: int = 5  # rollout length before each update (n-step returns) [-]
    total_env_steps: int = 1_000_000  # budget over all workers, in control steps [-]
    hidden: tuple[int, ...] = (256, 256)
    learning_rate: float = 3e-4
    gamma: float = 0.99
    entropy_coef: float = 0.001
    value_coef: float = 0.5
    max_grad_norm: float = 1.0
    init_std: float = 0.5
    seed: int = 0

    def __post_init__(self):
        from modsnake_warp import validate as v

        self.hidden = tuple(self.hidden)
        # Upper bounds a real run could want: a typo (1e9 workers) fails here, not in the spawn loop.
        for name, high in (("workers", 64), ("worlds_per_worker", 1 << 20), ("n_steps", 10_000),
                           ("total_env_steps", 10**11)):
            v.int_in_range(f"A3CConfig.{name}", getattr(self, name), 1, high)
        if not self.hidden or any(isinstance(h, bool) or not isinstance(h, int) or not 1 <= h <= 8192
                                  for h in self.hidden):
            raise v.ConfigError(f"A3CConfig.hidden: got {self.hidden!r}, allowed: a non-empty list of integers in "
                                "[1, 8192]")
        for name, high in (("learning_rate", 1.0), ("init_std", 10.0), ("max_grad_norm", 1.0e6)):
            v.positive(f"A3CConfig.{name}", getattr(self, name))
            v.at_most(f"A3CConfig.{name}", getattr(self, name), high)
        v.in_range("A3CConfig.gamma", self.gamma, 0.0, 1.0)
        v.in_range("A3CConfig.entropy_coef", self.entropy_coef, 0.0, 1.0e3)
        v.in_range("A3CConfig.value_coef", self.value_coef, 0.0, 1.0e3)
        # worker r seeds its worlds with seed * 1000 + r, which must stay within Warp's 32-bit seeds
        v.int_in_range("A3CConfig.seed", self.seed, 0, v.MAX_SEED // 1000)


class RunningNorm(nn.Module):
    """Observation normaliser: (x - mean) / std from running statistics over every observation the workers saw.

    Its buffers live in the shared model's memory and each worker merges its batches into them without a lock
    (Hogwild, as the parameters); a lost merge only forgets a batch. Traced into the exported actor."""

    mean: torch.Tensor
    var: torch.Tensor
    count: torch.Tensor

    def __init__(self, dim: int, clip: float = 5.0):
        super().__init__()
        self.clip = clip
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("var", torch.ones(dim))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Merge a batch ``x`` [B, dim] into the running mean and variance (Chan et al.'s parallel formula)."""
        n, total = float(x.shape[0]), float(self.count) + x.shape[0]
        delta = x.mean(0) - self.mean
        m2 = self.var * float(self.count) + x.var(0, unbiased=False) * n + delta.pow(2) * float(self.count) * n / total
        self.mean += delta * (n / total)
        self.var.copy_(m2 / total)
        self.count.fill_(total)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x [B, dim] -> normalised and clipped [B, dim]."""
        return ((x - self.mean) / (self.var + 1e-8).sqrt()).clamp(-self.clip, self.clip)


def _mlp(inp: int, hidden, out: int) -> nn.Sequential:
    layers, last = [], inp
    for h in hidden:
        layers += [nn.Linear(last, h), nn.ELU()]
        last = h
    return nn.Sequential(*layers, nn.Linear(last, out))


class ActorCritic(nn.Module):
    """Gaussian actor (state-independent std) and value critic, both behind one running observation normaliser
    (as rsl-rl's PPO presets normalise theirs)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden=(256, 256), init_std: float = 0.5):
        super().__init__()
        self.obs_norm = RunningNorm(obs_dim)
        self.actor = nn.Sequential(self.obs_norm, _mlp(obs_dim, hidden, act_dim))
        self.critic = nn.Sequential(self.obs_norm, _mlp(obs_dim, hidden, 1))
        self.log_std = nn.Parameter(torch.full((act_dim,), math.log(init_std)))

    def forward(self, obs: torch.Tensor):
        """obs [B, obs_dim] -> (action distribution, value [B])."""
        mean = self.actor(obs)
        return torch.distributions.Normal(mean, self.log_std.exp().expand_as(mean)), self.critic(obs).squeeze(-1)


class SharedAdam(torch.optim.Adam):
    """Adam whose moment estimates and step counts sit in shared memory: all workers update one set."""

    def __init__(self, params, lr: float):
        super().__init__(params, lr=lr)
        for group in self.param_groups:
            for p in group["params"]:
                state = self.state[p]
                state["step"] = torch.zeros(())
                state["exp_avg"] = torch.zeros_like(p.data)
                state["exp_avg_sq"] = torch.zeros_like(p.data)
                for v in state.values():
                    v.share_memory_()


def n_step_targets(rewards, values, dones, time_outs, last_value, gamma: float) -> torch.Tensor:
    """Discounted n-step returns [T, B], bootstrapped from ``last_value`` and cut at episode ends.

    An episode that ends by time-out (``time_outs`` [T, B], 1.0 where it does) is not a terminal state: its
    return is bootstrapped with ``gamma * values[t]`` (the value of the state the last action was taken in,
    since the env hands back the next episode's first observation), as rsl-rl's PPO does."""
    out = torch.zeros_like(rewards)
    ret = last_value
    for t in reversed(range(rewards.shape[0])):
        r = rewards[t] + gamma * values[t] * time_outs[t]
        ret = r + gamma * (1.0 - dones[t]) * ret
        out[t] = ret
    return out


def worker(rank: int, shared: ActorCritic, optimizer: SharedAdam, counter, updates, ready, reward_sum,
           cfg: A3CConfig, spec_dict: dict, reach_dict: dict, parent: int) -> None:
    """One asynchronous worker: its own FlatEnv, its own model copy, gradients into ``shared``; adds its rewards
    into ``reward_sum`` (the reward trend) and its env steps into ``counter``. It stops early if the trainer
    process ``parent`` (its pid) is gone: a trainer killed by a signal runs no cleanup, and its workers would go on
    using the cores."""
    from modsnake_warp.runtime import quiet_runtime

    quiet_runtime()
    torch.manual_seed(cfg.seed * 1000 + rank)
    from modsnake_warp import SnakeSpec
    from modsnake_warp.envs import FlatEnv, ReachConfig

    env = FlatEnv(SnakeSpec.from_dict(spec_dict), ReachConfig.from_dict(reach_dict), cfg.worlds_per_worker,
                  seed=cfg.seed * 1000 + rank)
    local = ActorCritic(env.obs_dim, env.num_actions, cfg.hidden, cfg.init_std)
    obs = env.get_observations()["policy"]
    ready.wait()  # start together: building Newton worlds takes seconds, and a small budget would go to one worker
    while counter.value < cfg.total_env_steps and os.getppid() == parent:
        local.load_state_dict(shared.state_dict())
        logps, values, rewards, dones, time_outs, entropies = [], [], [], [], [], []
        for _ in range(cfg.n_steps):
            shared.obs_norm.update(obs)
            dist, value = local(obs)
            action = dist.sample()
            obs, rew, done, extras = env.step(action.detach())
            obs = obs["policy"]
            time_outs.append(extras["time_outs"].float())
            logps.append(dist.log_prob(action).sum(-1))
            entropies.append(dist.entropy().sum(-1))
            values.append(value)
            rewards.append(rew)
            dones.append(done.float())
        with torch.no_grad():
            _, last_value = local(obs)
        values_t = torch.stack(values)
        targets = n_step_targets(torch.stack(rewards), values_t.detach(), torch.stack(dones), torch.stack(time_outs),
                                 last_value, cfg.gamma)
        adv = targets - values_t
        loss = (-(torch.stack(logps) * adv.detach()).mean() + cfg.value_coef * adv.pow(2).mean()
                - cfg.entropy_coef * torch.stack(entropies).mean())
        local.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(local.parameters(), cfg.max_grad_norm)
        for lp, sp in zip(local.parameters(), shared.parameters()):
            sp.grad = None if lp.grad is None else lp.grad.clone()  # Hogwild: no lock around the shared step
        optimizer.step()
        with reward_sum.get_lock():
            reward_sum.value += float(torch.stack(rewards).sum())
        with counter.get_lock():
            counter.value += cfg.worlds_per_worker * cfg.n_steps
        updates[rank] += 1


def train_a3c(cfg: A3CConfig, spec_dict: dict, reach_dict: dict, obs_dim: int, act_dim: int, on_progress=None,
              poll_s: float = 0.25):
    """Run ``cfg.workers`` asynchronous workers until ``cfg.total_env_steps``; returns (shared model, updates per
    worker, env steps done, the shared Adam's step count).

    While they run, ``on_progress(shared, env_steps, mean_reward)`` is called in this process every ``poll_s``
    seconds (and once at the start with no reward): ``mean_reward`` is the mean per-step reward of the steps
    since the previous call, None if there were none."""
    torch.manual_seed(cfg.seed)
    shared = ActorCritic(obs_dim, act_dim, cfg.hidden, cfg.init_std)
    shared.share_memory()
    optimizer = SharedAdam(shared.parameters(), cfg.learning_rate)
    ctx = mp.get_context("spawn")  # Warp and Newton do not survive a fork
    counter = ctx.Value("l", 0)
    updates = ctx.Array("l", cfg.workers)
    ready = ctx.Barrier(cfg.workers)
    reward_sum = ctx.Value("d", 0.0)
    procs = [ctx.Process(target=worker, args=(r, shared, optimizer, counter, updates, ready, reward_sum, cfg,
                                               spec_dict, reach_dict, os.getpid()))
             for r in range(cfg.workers)]
    for p in procs:
        p.start()
    if on_progress is not None:
        on_progress(shared, 0, None)
        last_steps, last_sum = 0, 0.0
        while any(p.is_alive() for p in procs):
            time.sleep(poll_s)
            steps, total = counter.value, reward_sum.value
            if steps > last_steps:
                on_progress(shared, steps, (total - last_sum) / (steps - last_steps))
                last_steps, last_sum = steps, total
    for p in procs:
        p.join()
    bad = [p.exitcode for p in procs if p.exitcode != 0]
    if bad:
        raise RuntimeError(f"A3C worker(s) failed with exit code(s) {bad}")
    adam_steps = int(next(iter(optimizer.state.values()))["step"])
    return shared, list(updates), counter.value, adam_steps


#: Preset of the A3C baseline (data): the flat task of the same snake, the A3C settings above.
PRESET = {
    "seed": 0,
    "eval_episodes": 1000,  # held-out goals for the final evaluation
    "spec": {},  # SnakeSpec overrides: the n-fold snake (default 2 x 6)
    "reach": {},  # ReachConfig of the task (as for the flat PPO and reuse methods)
    "a3c": {},  # A3CConfig overrides (workers, worlds_per_worker, n_steps, total_env_steps, ...)
}
