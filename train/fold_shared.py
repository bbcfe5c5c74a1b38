"""A global policy shared across folds (issue #29's lever 4, after Shared Modular Policies, Huang et al. 2020).

One MLP maps each fold's own row of the global observation, with the chain-wide part and the fold's place in
the chain, to that fold's theta; the same weights serve every fold, so the network does not depend on n: a
policy trained on 4 folds runs on 8 (``modsnake eval --set spec.n=8`` of a global run on 4). The critic is the
same network with one output per fold, averaged over the folds.

Select it with ``--set runner.actor.class_name=FoldSharedMLPModel`` (and the same for ``runner.critic``) in
``modsnake train global``.
"""

from __future__ import annotations

import copy

import torch
from rsl_rl.models.mlp_model import MLPModel
from rsl_rl.modules import MLP, EmpiricalNormalization
from rsl_rl.utils import resolve_class
from torch import nn

#: Observation columns common to every fold (kernels/observations.py's global row): goal, last tip, their
#: difference and its tanh, all in the mount frame.
COMMON = 12


def fold_feature_dim(k: int, theta_per_fold: int) -> int:
    """Length of one fold's feature row: the common 12, the fold's tip (mount frame) and the goal in its base
    frame (6), its q and scaled qd (2k), its current theta (P), its base (the tip before it, 3) and its place
    (folds before it, folds after it: 2)."""
    return COMMON + 6 + 2 * k + theta_per_fold + 3 + 2


def folds_of(width: int, k: int, theta_per_fold: int) -> int:
    """n of a global observation row of ``width`` columns (kernels/observations.global_obs_dim inverted)."""
    per = 6 + 2 * k + theta_per_fold
    n = (width - COMMON) // per
    if n < 1 or COMMON + n * per != width:
        raise ValueError(f"FoldSharedMLPModel: an observation of {width} columns is not a global row of k={k}, "
                         f"P={theta_per_fold} (12 + n * {per})")
    return n


def fold_features(x: torch.Tensor, k: int, theta_per_fold: int) -> torch.Tensor:
    """x [B, 12 + n (6 + 2k + P)] (a global observation row) -> [B, n, fold_feature_dim(k, P)], fold i's row:
    x[0:12], fold i's (tip, goal in its base), q_i, qd_i, theta_i, fold i-1's tip (zeros for i = 0), (i, n-1-i)."""
    B, G = x.shape[0], x.shape[1]
    c0 = 12  # COMMON (TorchScript compiles no module globals)
    P = theta_per_fold
    n = (G - c0) // (6 + 2 * k + P)
    f = torch.arange(n, device=x.device).unsqueeze(1)  # [n, 1]
    c = c0 + 6 * n
    common = torch.arange(c0, device=x.device).unsqueeze(0).expand(n, c0)
    own = c0 + 6 * f + torch.arange(6, device=x.device)
    q = c + k * f + torch.arange(k, device=x.device)
    qd = q + n * k
    th = c + 2 * n * k + P * f + torch.arange(P, device=x.device)
    # The base of fold i is the tip of fold i - 1; fold 0's is the mount origin: column G of the padded row (0).
    prev = torch.where(f > 0, c0 + 6 * (f - 1) + torch.arange(3, device=x.device), torch.full_like(f, G))
    idx = torch.cat([common, own, q, qd, th, prev], dim=1)  # [n, F - 2]
    padded = torch.cat([x, torch.zeros(B, 1, dtype=x.dtype, device=x.device)], dim=1)
    rows = padded[:, idx]  # [B, n, F - 2]
    place = torch.cat([f, n - 1 - f], dim=1).to(x.dtype).unsqueeze(0).expand(B, n, 2)
    return torch.cat([rows, place], dim=2)


class FoldSharedMLPModel(MLPModel):
    """rsl-rl model whose one MLP runs on every fold's feature row (:func:`fold_features`).

    As actor (``output_dim`` = n P) it returns the folds' theta side by side, fold-major as ReuseEnv reads them;
    as critic (``output_dim`` = 1) the mean of the per-fold values. The observation normalizer is shared across
    folds too (statistics over all folds' rows). ``fold_k`` and ``theta_per_fold`` (the snake's k and the reuse
    setting's P) come from the trainer, which knows the env."""

    def __init__(self, obs, obs_groups: dict[str, list[str]], obs_set: str, output_dim: int,
                 hidden_dims: tuple[int, ...] | list[int] = (256, 256), activation: str = "elu",
                 obs_normalization: bool = False, distribution_cfg: dict | None = None, *, fold_k: int,
                 theta_per_fold: int) -> None:
        nn.Module.__init__(self)
        self.obs_groups, self.obs_dim = self._get_obs_dim(obs, obs_groups, obs_set)
        self.fold_k, self.theta_per_fold = int(fold_k), int(theta_per_fold)
        n = folds_of(self.obs_dim, self.fold_k, self.theta_per_fold)
        if output_dim == n * self.theta_per_fold:
            self.per_fold_out, self.reduce = self.theta_per_fold, False
        elif output_dim == 1:
            self.per_fold_out, self.reduce = 1, True
        else:
            raise ValueError(f"FoldSharedMLPModel: output_dim {output_dim}, allowed: n * P = "
                             f"{n * self.theta_per_fold} (actor) or 1 (critic)")
        feat = fold_feature_dim(self.fold_k, self.theta_per_fold)
        self.obs_normalization = obs_normalization
        self.obs_normalizer = EmpiricalNormalization(feat) if obs_normalization else nn.Identity()
        self.distribution = None
        if distribution_cfg is not None:
            dist_class, dist_cfg = resolve_class(distribution_cfg)
            self.distribution = dist_class(output_dim, **dist_cfg)
            if self.distribution.input_dim != output_dim:
                raise ValueError("FoldSharedMLPModel: the distribution must take the mean alone "
                                 f"(GaussianDistribution), got input_dim {self.distribution.input_dim}")
        self.mlp = MLP(feat, self.per_fold_out, hidden_dims, activation)

    def get_latent(self, obs, masks=None, hidden_state=None) -> torch.Tensor:
        """[B, n, F]: every fold's feature row, normalized."""
        x = torch.cat([obs[g] for g in self.obs_groups], dim=-1)
        return self.obs_normalizer(fold_features(x, self.fold_k, self.theta_per_fold))

    def forward(self, obs, masks=None, hidden_state=None, stochastic_output: bool = False) -> torch.Tensor:
        """theta [B, n P] (actor) or value [B, 1] (critic)."""
        out = _combine(self.mlp(self.get_latent(obs, masks, hidden_state)), self.reduce)
        if self.distribution is not None:
            if stochastic_output:
                self.distribution.update(out)
                return self.distribution.sample()
            return self.distribution.deterministic_output(out)
        return out

    def update_normalization(self, obs) -> None:
        """Normalizer statistics over every fold's row of the batch."""
        if self.obs_normalization:
            x = torch.cat([obs[g] for g in self.obs_groups], dim=-1)
            rows = fold_features(x, self.fold_k, self.theta_per_fold)
            self.obs_normalizer.update(rows.reshape(-1, rows.shape[-1]))  # type: ignore[operator]

    def as_jit(self) -> nn.Module:
        """A TorchScript-able copy taking the concatenated observation [B, G] for any n."""
        return _ExportFoldShared(self)

    def as_onnx(self, verbose: bool) -> nn.Module:
        """The export module, with what rsl-rl's ONNX export asks of it."""
        return _OnnxFoldShared(self, verbose)


def _combine(out: torch.Tensor, reduce: bool) -> torch.Tensor:
    """[B, n, o] per-fold outputs -> [B, 1] (their mean, reduce) or [B, n o] (fold-major)."""
    if reduce:
        return out.mean(dim=1)
    return out.reshape(out.shape[0], -1)


class _ExportFoldShared(nn.Module):
    """Deterministic actor for TorchScript: normalizer, per-fold MLP, mean action; n read from the input width."""

    def __init__(self, model: FoldSharedMLPModel) -> None:
        super().__init__()
        self.fold_k, self.theta_per_fold, self.reduce = model.fold_k, model.theta_per_fold, model.reduce
        self.obs_normalizer = copy.deepcopy(model.obs_normalizer)
        self.mlp = copy.deepcopy(model.mlp)
        self.deterministic_output = (model.distribution.as_deterministic_output_module()
                                     if model.distribution is not None else nn.Identity())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        rows = self.obs_normalizer(fold_features(x, self.fold_k, self.theta_per_fold))
        return self.deterministic_output(_combine(self.mlp(rows), self.reduce))

    @torch.jit.export
    def reset(self) -> None:
        """No recurrent state."""


class _OnnxFoldShared(_ExportFoldShared):
    is_recurrent: bool = False

    def __init__(self, model: FoldSharedMLPModel, verbose: bool) -> None:
        super().__init__(model)
        self.verbose = verbose
        self.input_size = model.obs_dim

    def get_dummy_inputs(self) -> tuple[torch.Tensor]:
        return (torch.zeros(1, self.input_size),)

    @property
    def input_names(self) -> list[str]:
        return ["obs"]

    @property
    def output_names(self) -> list[str]:
        return ["actions"]


#: The name a preset gives this model in ``runner.actor.class_name`` / ``runner.critic.class_name``.
NAME = "FoldSharedMLPModel"


def resolve_models(runner: dict, stage: str, k: int, theta_per_fold: int) -> dict:
    """``runner`` with each model named :data:`NAME` replaced by this class and the fold layout it needs (the
    snake's k, the reuse setting's P); a stage other than layer 2 naming it raises ConfigError."""
    from modsnake_warp.validate import ConfigError

    out = dict(runner)
    for key in ("actor", "critic"):
        if runner[key]["class_name"] != NAME:
            continue
        if stage != "global":
            raise ConfigError(f"preset.runner.{key}.class_name: {NAME} is a layer-2 (train global) model, got stage "
                              f"{stage!r}; allowed: MLPModel")
        out[key] = {**runner[key], "class_name": FoldSharedMLPModel, "fold_k": k, "theta_per_fold": theta_per_fold}
    return out


def is_fold_shared(config: dict) -> bool:
    """Whether a saved run's config.json names this model for its actor (its policy then runs on any n)."""
    try:
        return config["preset"]["runner"]["actor"]["class_name"] == NAME
    except (KeyError, TypeError):
        return False


def check_init_from(path: str, runner: dict, k: int, theta_per_fold: int) -> str:
    """The checkpoint ``preset.init_from`` names (a fold-shared layer-2 run: its model_best.pt, else model.pt),
    checked against this run: both models fold-shared, the same k and theta size; ConfigError otherwise."""
    import os

    from modsnake_warp.policy_io import load_policy_dir
    from modsnake_warp.validate import ConfigError

    where = "preset.init_from"
    if any(runner[key]["class_name"] != NAME for key in ("actor", "critic")):
        raise ConfigError(f"{where}: needs runner.actor.class_name and runner.critic.class_name {NAME} (its weights "
                          "then fit any n); allowed: null with MLPModel")
    pol = load_policy_dir(path, flag=where)
    if pol.stage != "global" or not is_fold_shared(pol.config):
        raise ConfigError(f"{where}: {path} holds a {pol.stage!r} policy of another network, allowed: a 'train "
                          f"global' run with {NAME}")
    from modsnake_warp.envs.config import ReuseConfig

    theirs = ReuseConfig.from_saved(pol.config["reuse"]).theta_per_fold(pol.spec.k)
    if (pol.spec.k, theirs) != (k, theta_per_fold):
        raise ConfigError(f"{where}: {path} has k={pol.spec.k} and {theirs} theta per fold, this run k={k} and "
                          f"{theta_per_fold}; allowed: the same fold and reuse.theta")
    for name in ("model_best.pt", "model.pt"):
        if os.path.isfile(os.path.join(path, name)):
            return os.path.join(path, name)
    raise ConfigError(f"{where}: {path} has no model.pt, allowed: a run directory with its checkpoint")


def init_from(trainer, checkpoint: str, n: int, theta_per_fold: int) -> None:
    """Start ``trainer``'s actor and critic from a fold-shared checkpoint of any n (fine-tuning a policy trained on
    fewer folds): the networks and normalizers as they are; the action std, one per theta column, becomes the
    checkpoint's per-fold mean on each of this run's n folds. The optimizer starts afresh."""
    ck = torch.load(checkpoint, map_location=str(trainer.env.device), weights_only=False)
    actor = dict(ck["actor_state_dict"])
    for key in ("distribution.std_param", "distribution.log_std_param"):
        if key in actor:
            per_fold = actor[key].reshape(-1, theta_per_fold).mean(dim=0)
            actor[key] = per_fold.repeat(n)
    trainer.alg.get_policy().load_state_dict(actor)
    trainer.alg.critic.load_state_dict(ck["critic_state_dict"])
