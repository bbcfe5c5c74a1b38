"""The in-training fold policy judged where layer 2 will use it: every fold of an n-fold snake at θ = 0.

A layer-1 run's one-fold validation does not see how its policy stacks (a fold as good alone as another can stack
10 points worse: docs/lab/main_job.md); :class:`StackProbe` runs the live actor on the n-fold snake with the
sub-goal anchors alone, the start layer 2 builds on. ``modsnake compare`` draws its layer-1 curve with it, and
layer 1 can choose its checkpoint on it (the local preset's ``stack_validation``).
"""

from __future__ import annotations

import dataclasses

from ..evaluate import run_episodes
from .config import ReachConfig, ReuseConfig
from .local_policy import LiveLocal
from .multiproc import EnvFactory, ProcessVecEnv
from .reuse import ReuseEnv

__all__ = ["LiveLocal", "StackProbe"]


class StackProbe:
    """θ = 0 episodes of a fold policy on ``spec`` (n folds) under the layer-2 task ``reach`` / ``reuse`` (the
    global preset's: anchor, taper, episode length), ``episodes`` goals of goal stream ``seed``; the policy is the
    layer-1 run's live actor (:meth:`__call__`) or a fixed local policy (:meth:`judge`). Over a fold with absolute
    actions the taper is off: it scales the local action toward 0, the joints' mid-range on absolute targets (and
    ReuseEnv refuses it there)."""

    def __init__(self, spec, local_reach: ReachConfig, reach: ReachConfig, reuse: ReuseConfig, episodes: int,
                 device: str, seed: int, processes: int = 1):
        if local_reach.action_mode == "absolute":
            reuse = dataclasses.replace(reuse, taper=0.0)
        self.live = LiveLocal(local_reach)
        self._one: ReuseEnv | None = None
        self._split: ProcessVecEnv | None = None
        if processes > 1:  # the worlds over CPU workers, each judging its slice of the same goals with the actor sent
            factory = EnvFactory("global", spec.to_dict(), {"reach": reach.to_dict(), "reuse": reuse.to_dict()}, seed,
                                 evaluation=True, live_reach=local_reach.to_dict())
            self._split = ProcessVecEnv(factory, episodes, processes)
        else:
            self._one = ReuseEnv(spec, self.live, reach.held_out(), reuse, episodes, device, seed=seed)

    @property
    def env(self) -> ReuseEnv | ProcessVecEnv:
        """The θ = 0 env the probe judges on (one process's ReuseEnv, or its worlds over worker processes)."""
        env = self._one or self._split
        assert env is not None
        return env

    def __call__(self, actor) -> dict:
        """run_episodes' result of the in-training ``actor`` (an rsl-rl model taking a TensorDict) at θ = 0."""
        if self._split is not None:
            # rsl-rl's export copy (normalizer and MLP, deterministic output): the live model holds the last
            # update's non-leaf tensors, which cannot cross a process boundary
            self._split.set_local_actor(actor.as_jit() if hasattr(actor, "as_jit") else actor)
            return self._theta0()
        self.live.actor = actor
        return self.judge(self.live.policy)

    def judge(self, local_policy) -> dict:
        """run_episodes' result at θ = 0 with ``local_policy`` (fold observations -> fold actions) on every fold
        (a probe of one process: the policy runs here)."""
        if self._one is None:
            raise ValueError("StackProbe.judge: a fixed local policy is judged in one process, allowed: processes=1")
        self._one.local_policy = local_policy
        return self._theta0()

    def _theta0(self) -> dict:
        env = self.env
        return run_episodes(env, lambda obs: obs["policy"].new_zeros(env.num_envs, env.num_actions))

    def close(self) -> None:
        """Stop the worker processes (if any)."""
        if self._split is not None:
            self._split.close()
