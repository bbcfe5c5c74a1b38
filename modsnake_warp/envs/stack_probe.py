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
from .reuse import ReuseEnv


class LiveLocal:
    """The local policy of a layer-1 run while it trains, as a :class:`~modsnake_warp.envs.LocalPolicy`:
    :attr:`policy` runs the actor set last (an rsl-rl model taking the observation TensorDict)."""

    def __init__(self, reach):
        self.reach = reach
        self.actor = None

    def policy(self, x):
        """Fold actions of fold observations ``x`` [rows, obs_dim] from the current actor."""
        from tensordict import TensorDict

        assert self.actor is not None, "LiveLocal.actor: unset (StackProbe sets it before each judgement)"
        return self.actor(TensorDict({"policy": x}, batch_size=[x.shape[0]]))

    def check_fold_matches(self, spec) -> None:
        """The local stage trains ``spec.fold()`` of this very snake: it always fits."""


class StackProbe:
    """θ = 0 episodes of a fold policy on ``spec`` (n folds) under the layer-2 task ``reach`` / ``reuse`` (the
    global preset's: anchor, taper, episode length), ``episodes`` goals of goal stream ``seed``; the policy is the
    layer-1 run's live actor (:meth:`__call__`) or a fixed local policy (:meth:`judge`). Over a fold with absolute
    actions the taper is off: it scales the local action toward 0, the joints' mid-range on absolute targets (and
    ReuseEnv refuses it there)."""

    def __init__(self, spec, local_reach: ReachConfig, reach: ReachConfig, reuse: ReuseConfig, episodes: int,
                 device: str, seed: int):
        if local_reach.action_mode == "absolute":
            reuse = dataclasses.replace(reuse, taper=0.0)
        self.live = LiveLocal(local_reach)
        self.env = ReuseEnv(spec, self.live, reach.held_out(), reuse, episodes, device, seed=seed)

    def __call__(self, actor) -> dict:
        """run_episodes' result of the in-training ``actor`` (an rsl-rl model taking a TensorDict) at θ = 0."""
        self.live.actor = actor
        return self.judge(self.live.policy)

    def judge(self, local_policy) -> dict:
        """run_episodes' result at θ = 0 with ``local_policy`` (fold observations -> fold actions) on every fold."""
        env = self.env
        env.local_policy = local_policy
        return run_episodes(env, lambda obs: obs["policy"].new_zeros(env.num_envs, env.num_actions))
