"""What :class:`~modsnake_warp.envs.ReuseEnv` needs of the frozen local policy it reuses on every fold.

A loaded policy directory (:class:`~modsnake_warp.policy_io.PolicyDir`), an untrained stand-in of the right size
(:class:`RandomLocal`, for benchmarks) and the live policy of a layer-1 run in ``modsnake compare`` all satisfy
:class:`LocalPolicy`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Protocol, runtime_checkable

import torch

from ..kernels.observations import fold_obs_dim
from ..spec import SnakeSpec
from .config import ReachConfig


@runtime_checkable
class LocalPolicy(Protocol):
    """A local fold policy the reuse env can drive.

    ``policy`` maps fold observations [rows, fold_obs_dim(k)] to fold actions [rows, k] (deterministic, called
    under ``torch.inference_mode``); ``reach`` is the task it was trained on (action mode and scale, observation
    scales, reward weights: the reuse env applies its actions the same way); :meth:`check_fold_matches` refuses a
    snake whose folds it was not trained for."""

    reach: ReachConfig
    policy: Callable[[torch.Tensor], torch.Tensor]

    def check_fold_matches(self, spec: SnakeSpec) -> None:
        """Raise :class:`~modsnake_warp.validate.ConfigError` if ``spec``'s folds differ from the trained ones."""
        ...


class RandomLocal:
    """An untrained local policy of a given size, standing in for a trained one: ReuseEnv's inference cost
    depends on the network's size, not on its weights."""

    def __init__(self, spec: SnakeSpec, device: str, *, hidden_dims: Sequence[int], reach: ReachConfig):
        self.reach = reach
        layers: list[torch.nn.Module] = []
        last = fold_obs_dim(spec.k)
        for h in hidden_dims:
            layers += [torch.nn.Linear(last, h), torch.nn.ELU()]
            last = h
        # Seeded here, after the hidden layers, exactly where the benchmarks' stand-in always seeded (kept so that
        # bench numbers stay comparable): only the output layer's weights follow from seed 0.
        torch.manual_seed(0)
        self.policy = torch.nn.Sequential(*layers, torch.nn.Linear(last, spec.k)).to(device).eval().requires_grad_(False)

    def check_fold_matches(self, spec: SnakeSpec) -> None:
        """Any fold fits an untrained policy of the right size."""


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
