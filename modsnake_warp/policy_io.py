"""Trained policy directories: what `modsnake train` writes and what eval / layer 2 load.

A directory holds ``policy.pt`` (TorchScript, observation normalizer baked in: [B, obs_dim] -> [B, actions],
loadable with torch alone), ``policy.onnx`` (the same policy as ONNX, dynamic batch, see
:mod:`modsnake_warp.export_onnx`), ``model.pt`` (the rsl-rl checkpoint, for resuming), ``spec.json``, ``config.json``
and ``metrics.json``.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass

import torch

from .envs.config import ReachConfig
from .spec import SnakeSpec
from .validate import ConfigError

#: SnakeSpec fields that change what a fold policy sees or commands; they must match to reuse it.
FOLD_FIELDS = ("k", "link_length", "link_radius", "axis_pattern", "limit_lower", "limit_upper", "target_margin")


@dataclass
class PolicyDir:
    """A loaded policy directory."""

    path: str
    stage: str  # "local", ...
    spec: SnakeSpec
    reach: ReachConfig
    config: dict
    policy: torch.jit.ScriptModule

    def check_fold_matches(self, spec: SnakeSpec) -> None:
        """Raise ConfigError if ``spec``'s folds differ from the ones this policy was trained on."""
        for name in FOLD_FIELDS:
            mine, theirs = getattr(self.spec, name), getattr(spec, name)
            if mine != theirs:
                raise ConfigError(
                    f"policy {self.path}: SnakeSpec.{name} is {theirs!r} here but the policy was trained with "
                    f"{mine!r}; allowed: the training value"
                )


def write_json(path: str, obj) -> None:
    """Write ``obj`` as JSON atomically (temp file, then rename)."""
    tmp = f"{path}.tmp"
    with open(tmp, "w") as f:
        json.dump(obj, f, indent=2)
        f.write("\n")
    os.replace(tmp, path)


def _read_json(path: str, what: str):
    try:
        with open(path) as f:
            return json.load(f)
    except FileNotFoundError:
        raise ConfigError(f"policy: {what} missing at {path}, allowed: a directory written by 'modsnake train'") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ConfigError(f"policy: {path} is not valid JSON ({e})") from None


def load_policy_dir(path: str, device: str = "cpu") -> PolicyDir:
    """Load a policy directory; a missing or corrupt piece raises ConfigError naming it."""
    if not os.path.isdir(path):
        raise ConfigError(f"--policy: {path} is not a directory, allowed: a directory written by 'modsnake train'")
    config = _read_json(os.path.join(path, "config.json"), "config.json")
    spec = SnakeSpec.from_dict(_read_json(os.path.join(path, "spec.json"), "spec.json"))
    reach = ReachConfig.from_dict(config.get("reach", {}))
    file = os.path.join(path, "policy.pt")
    if not os.path.isfile(file):
        raise ConfigError(f"policy: policy.pt missing at {file}, allowed: a directory written by 'modsnake train'")
    try:
        policy = torch.jit.load(file, map_location=device).eval()
        for p in policy.parameters():  # frozen: never updated, never handed to an optimizer
            p.requires_grad_(False)
    except Exception as e:  # TorchScript raises RuntimeError, ValueError, ... on a bad file
        raise ConfigError(f"policy: {file} is not a TorchScript policy ({type(e).__name__})") from None
    return PolicyDir(path=path, stage=config.get("stage", "local"), spec=spec, reach=reach, config=config,
                     policy=policy)
