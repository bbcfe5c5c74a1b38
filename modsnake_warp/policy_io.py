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

#: SnakeSpec fields that change what a fold policy sees or commands (geometry, limits) or how its joints answer
#: (control rate, drive gains and profile, armature, target slew rate, gravity): they must match to reuse it.
#: Not here: n (the reuse itself), base_pose, the solver and its substeps, the joint-limit spring and graph
#: capture, which a user may change to test a policy (e.g. ``eval --set spec.solver=mujoco``).
FOLD_FIELDS = ("k", "link_length", "link_radius", "link_density", "axis_pattern", "limit_lower", "limit_upper",
               "target_margin", "control_hz", "gain_profile", "target_ke", "target_kd", "armature",
               "max_target_rate", "gravity", "gravity_compensation")
#: The stages a policy directory may hold.
POLICY_STAGES = ("local", "global", "flat", "a3c")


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


def read_object(path: str, what: str) -> dict:
    """The JSON object in ``path`` (``what`` names the file in errors); ConfigError if unreadable or not an object."""
    obj = _read_json(path, what)
    if not isinstance(obj, dict):
        raise ConfigError(f"policy: {path} holds a JSON {type(obj).__name__}, allowed: a JSON object "
                          "(a file written by 'modsnake train')")
    return obj


def policy_io_sizes(stage: str, spec: SnakeSpec, config: dict) -> tuple[int, int]:
    """(observation size, action size) of a ``stage`` policy on ``spec`` (a global one's from its ``reuse``)."""
    from .envs.config import ReachConfig, ReuseConfig
    from .kernels.observations import fold_obs_dim, global_obs_dim

    if stage == "local":
        return fold_obs_dim(spec.k), spec.k
    phase = ReachConfig.from_saved(config["reach"]).observe_phase  # from_saved: False in runs saved before it existed
    if stage == "global":
        reuse = ReuseConfig.from_saved(config["reuse"])
        P = reuse.theta_per_fold(spec.k)
        return global_obs_dim(spec.n, spec.k, P, phase), reuse.steered_folds(spec.n) * P
    return global_obs_dim(spec.n, spec.k, spec.k, phase), spec.dof  # flat and a3c act on every joint


def _check_policy_sizes(policy, file: str, stage: str, spec: SnakeSpec, config: dict) -> None:
    """Run the policy once on zeros of the size spec.json implies; a mismatch is one line naming the file."""
    obs_dim, act_dim = policy_io_sizes(stage, spec, config)
    where = (f"policy: {file} does not fit its spec.json / config.json (a {stage} policy of n={spec.n}, "
             f"k={spec.k} takes [B, {obs_dim}] and returns [B, {act_dim}])")
    try:
        with torch.inference_mode():
            out = policy(torch.zeros(2, obs_dim, device=next(iter(policy.parameters()), torch.zeros(())).device))
    except Exception as e:  # noqa: BLE001  (TorchScript raises RuntimeError on a shape mismatch)
        raise ConfigError(f"{where}: it fails on that input ({type(e).__name__}); allowed: the files of one "
                          "'modsnake train' run") from None
    if not isinstance(out, torch.Tensor) or tuple(out.shape) != (2, act_dim):
        got = tuple(out.shape) if isinstance(out, torch.Tensor) else type(out).__name__
        raise ConfigError(f"{where}: it returns {got} for a batch of 2; allowed: the files of one 'modsnake train' run")


def load_policy_dir(path: str, device: str = "cpu", flag: str = "--policy") -> PolicyDir:
    """Load a policy directory; a missing, corrupt or disagreeing piece raises ConfigError naming the file.

    Besides each file's shape (config.json and spec.json JSON objects, spec and task fields valid), the
    policy is run once on a zero observation of the size spec.json implies for its stage, so a policy.pt from
    another run (or a spec.json edited to another n or k) is caught here, not as a tensor-size error later.
    ``flag`` is the command-line flag that named ``path`` (``--local`` for ``train global``)."""
    if not os.path.isdir(path):
        raise ConfigError(f"{flag}: {path} is not a directory, allowed: a directory written by 'modsnake train'")
    config_file, spec_file = os.path.join(path, "config.json"), os.path.join(path, "spec.json")
    config = read_object(config_file, "config.json")
    if "stage" not in config:
        raise ConfigError(f"policy: {config_file}: missing field 'stage', allowed: one of {POLICY_STAGES} (the files "
                          "'modsnake train' writes)")
    stage = config["stage"]
    if stage not in POLICY_STAGES:
        raise ConfigError(f"policy: {config_file}: stage is {stage!r}, allowed: {POLICY_STAGES}")
    try:
        spec = SnakeSpec.from_saved(read_object(spec_file, "spec.json"))
    except ConfigError as e:
        if str(e).startswith("policy: "):
            raise
        raise ConfigError(f"policy: {spec_file}: {e}") from None
    try:
        if "reach" not in config:
            raise ConfigError("missing section 'reach', allowed: the task the run trained on (the files 'modsnake "
                              "train' writes)")
        reach = ReachConfig.from_saved(config["reach"])
        if stage == "global":
            from .envs.config import ReuseConfig

            if "reuse" not in config:
                raise ConfigError("missing section 'reuse', allowed: the theta settings the run trained with")
            ReuseConfig.from_saved(config["reuse"])
    except ConfigError as e:
        raise ConfigError(f"policy: {config_file}: {e}") from None
    if stage == "local" and spec.n != 1:
        raise ConfigError(f"policy: {spec_file}: SnakeSpec.n is {spec.n} for a local policy, allowed: 1 (one "
                          "grounded fold)")
    file = os.path.join(path, "policy.pt")
    if not os.path.isfile(file):
        raise ConfigError(f"policy: policy.pt missing at {file}, allowed: a directory written by 'modsnake train'")
    try:
        policy = torch.jit.load(file, map_location=device).eval()
        for p in policy.parameters():  # frozen: never updated, never handed to an optimizer
            p.requires_grad_(False)
    except Exception as e:  # TorchScript raises RuntimeError, ValueError, ... on a bad file
        raise ConfigError(f"policy: {file} is not a TorchScript policy ({type(e).__name__})") from None
    _check_policy_sizes(policy, file, stage, spec, config)
    return PolicyDir(path=path, stage=stage, spec=spec, reach=reach, config=config, policy=policy)
