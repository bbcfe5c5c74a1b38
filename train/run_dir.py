"""RunDir: the output directory of one training run, and everything that writes into it.

``model.pt`` (rsl-rl checkpoint, for ``--resume``), ``model_best.pt`` (the best validated one), ``policy.pt``
(TorchScript), ``spec.json``, ``config.json``, ``metrics.json``, ``tb/`` (TensorBoard) and, for layer 2, a copy
of the frozen local policy under ``local/``. The driver decides what to write and when; this class only writes.
"""

from __future__ import annotations

import json
import os
import shutil

from modsnake_warp.policy_io import read_object, write_json
from modsnake_warp.spec import SnakeSpec
from modsnake_warp.validate import ConfigError

from .presets import TIER_HINTS

#: What a layer-2 directory copies of its local policy's directory (enough to load and judge it).
LOCAL_FILES = ("policy.pt", "spec.json", "config.json", "metrics.json")
#: Preset keys a resume may change: how many more iterations, how often it saves and validates, the update's
#: threads (none of them changes what the policy learns; the validation history records when each evaluation
#: ran).
RESUME_FREE = ("iterations", "runner.save_interval", "eval_every", "update_threads", "keep_validated")
#: The preset key whose "auto" a run resolves per device and a resume takes from the run (train.presets).
MIXED_PRECISION = "runner.algorithm.use_mixed_precision"
#: Preset keys added after runs were saved, with the value those runs trained with: a resume of such a run compares
#: against it instead of "(absent)".
RESUME_DEFAULTS = {MIXED_PRECISION: False}


def selection_score(entry: dict) -> float:
    """What keep_best ranks a validation ``entry`` of a run's history by: the θ = 0 stack's success where the run
    judged one (the local preset's ``stack_validation``), else its own success rate."""
    return entry.get("stack_success_rate", entry["success_rate"])


def stack_judged(entry: dict) -> bool:
    """Whether a validation ``entry`` was judged on its θ = 0 stack too (layer 1 from ``stack_validation_from`` on)."""
    return "stack_success_rate" in entry


def good_alone(entry: dict, history: list[dict], within: float | None) -> bool:
    """Whether a validation ``entry`` may compete on its stack (the local preset's ``stack_validation_alone_within``,
    ``within``): its one-fold success is within ``within`` of the best one-fold success of ``history`` (the
    validations so far, ``entry``'s included). Always true without a stack or a gate: then keep_best ranks by the
    one fold itself."""
    if within is None or not stack_judged(entry):
        return True
    top = max(h["success_rate"] for h in history)
    return entry["success_rate"] >= top - within - 1e-9  # a rate exactly `within` behind counts despite float sums


def replaces_kept(kept: dict | None, entry: dict, history: list[dict], within: float | None) -> bool:
    """Whether keep_best puts the weights of ``entry``, the newest validation of ``history``, in place of those of
    ``kept`` (the entry they were saved at; None when the run holds none): ``entry`` is :func:`good_alone` and scores
    higher (:func:`selection_score`), or a better fold has left ``kept`` more than ``within`` behind alone (that
    better fold is ``entry`` itself, so it replaces it). An entry judged on its stack beats one that was not (the
    validations before the local preset's ``stack_validation_from``): their two scores are of different tasks."""
    if kept is not None and stack_judged(entry) and not stack_judged(kept):
        return True  # the first probed validation, whatever the gate: later ones are gated against it
    if kept is not None and not good_alone(kept, history, within):
        kept = None
    return good_alone(entry, history, within) and (kept is None or selection_score(entry) > selection_score(kept))


def kept_entry(history: list[dict], within: float | None = None) -> dict | None:
    """The validation entry whose weights keep_best holds after ``history`` (in order), as a run keeps them online
    (:func:`replaces_kept` at every validation). None for an empty history."""
    kept = None
    for i, entry in enumerate(history):
        if replaces_kept(kept, entry, history[:i + 1], within):
            kept = entry
    return kept


class RunDir:
    """The directory ``path`` of one run (written by rank 0 only under torchrun)."""

    def __init__(self, path: str):
        self.path = path
        self.checkpoint = os.path.join(path, "model.pt")
        self.best_checkpoint = os.path.join(path, "model_best.pt")
        self.tensorboard = os.path.join(path, "tb")
        self.policy = os.path.join(path, "policy.pt")
        self.validated = os.path.join(path, "checkpoints")  # keep_validated: one policy directory per validation

    def validated_dir(self, iteration: int) -> str:
        """The policy directory of the weights validated at ``iteration`` (the preset's ``keep_validated``)."""
        return os.path.join(self.validated, f"it_{iteration:05d}")

    def save_validated(self, trainer, entry: dict) -> str:
        """Write the weights just validated (``entry``: their history entry) as a policy directory of their own,
        loadable as any other (``eval --policy``, ``train global --local``): policy.pt, this run's spec.json and
        config.json, and a metrics.json of the iteration, its env steps and its validation. Returns its path."""
        out = self.validated_dir(entry["iteration"])
        os.makedirs(out, exist_ok=True)
        trainer.runner.export_policy_to_jit(out, "policy.pt")
        for name in ("spec.json", "config.json"):
            shutil.copyfile(os.path.join(self.path, name), os.path.join(out, name))
        write_json(os.path.join(out, "metrics.json"), {"iteration": entry["iteration"],
                                                       "env_steps": entry["env_steps"], "validation": entry})
        return out

    def check_resumable(self) -> None:
        """ConfigError naming --resume unless an earlier run left a checkpoint here."""
        if not os.path.isfile(self.checkpoint):
            raise ConfigError(f"--resume: no checkpoint at {self.checkpoint}, allowed: a directory of an earlier "
                              "'modsnake train'")

    def check_resume(self, stage: str, preset: dict, local_dir: str | None) -> None:
        """ConfigError naming --resume unless the run here can be continued as it was trained: a checkpoint, the
        same stage, the same resolved preset apart from :data:`RESUME_FREE`, and for layer 2 the
        same frozen local policy. A resume that changed the seed, the worlds or a --set value would write its
        config.json and metrics.json as if the whole run had used the new values."""
        self.check_resumable()
        path = os.path.join(self.path, "config.json")
        if not os.path.isfile(path):
            raise ConfigError(f"--resume: {self.path} has no config.json, allowed: a directory written by 'modsnake "
                              "train' (a checkpoint alone does not say how its run was trained)")
        saved = read_object(path, "config.json")
        if saved.get("stage") != stage:
            raise ConfigError(f"--resume: {self.path} holds a {saved.get('stage')!r} run, allowed: 'train "
                              f"{saved.get('stage')}' to continue it (or a new --out for a {stage!r} run)")
        if "reuse" in preset and "reuse" in saved.get("preset", {}):
            self._check_same_reuse(saved, preset["reuse"])
        before = _trained_with(saved)
        after = _flat(preset)
        for key in sorted(set(before) | set(after)):
            # from_folds, on_device: the tiers are compared as the values they resolved to (reuse, runner,
            # num_envs), so a run saved before a tier existed or changed resumes where its own values are given
            if key in RESUME_FREE or key.split(".")[0] in ("reuse", *TIER_HINTS):
                continue
            if before.get(key, "(absent)") != after.get(key, "(absent)"):
                raise ConfigError(f"--resume: {self.path} was trained with {key}={before.get(key, '(absent)')!r}, "
                                  f"this command gives {after.get(key, '(absent)')!r}; allowed: the run's own "
                                  "settings (repeat its --seed / --num-envs / --set flags; a resume may change only "
                                  f"{', '.join(RESUME_FREE)})")
        if local_dir is not None:
            mine = os.path.join(self.path, "local", "policy.pt")
            theirs = os.path.join(local_dir, "policy.pt")
            if os.path.isfile(mine) and os.path.isfile(theirs) and not _same_bytes(mine, theirs):
                raise ConfigError(f"--resume: --local {local_dir} is not the fold policy {self.path} was trained "
                                  f"over, allowed: {os.path.join(self.path, 'local')}")

    def saved_preset(self) -> dict:
        """The preset the run here trained with, as dotted keys (:data:`RESUME_DEFAULTS` filled in for a run saved
        before a key); empty without a config.json."""
        path = os.path.join(self.path, "config.json")
        if not os.path.isfile(path):
            return {}
        return _trained_with(read_object(path, "config.json"))

    def saved_sessions(self, resume: bool) -> list:
        """The sessions config.json recorded before this one (only when resuming; a fresh run has none)."""
        path = os.path.join(self.path, "config.json")
        if not resume or not os.path.isfile(path):
            return []
        return list(read_object(path, "config.json").get("sessions", []))

    def _check_same_reuse(self, config: dict, reuse: dict) -> None:
        """ConfigError naming --resume if the run here (its config.json, ``config``) trained layer 2 with other theta
        settings than ``reuse`` (a resumed run would continue, and record, the new ones as if it had always used
        them)."""
        from modsnake_warp.envs.config import ReuseConfig

        saved = config.get("reuse")
        if saved is None:
            return
        before = ReuseConfig.from_saved(saved).to_dict()
        diff = sorted(k for k in reuse if before.get(k) != reuse[k])
        if diff:
            got = ", ".join(f"reuse.{k}={reuse[k]!r}" for k in diff)
            was = " ".join(f"--set reuse.{k}={before.get(k)}" for k in diff)
            raise ConfigError(f"--resume: {self.path} trained with other theta settings than {got}, allowed: the "
                              f"same ones ({was})")

    def check_fresh(self, *, resume: bool, force: bool) -> None:
        """ConfigError naming --out if a finished (or interrupted) run's policy.pt is here and neither --resume
        nor --force says what to do with it: a new run would silently replace its policy."""
        if not resume and not force and os.path.isfile(self.policy):
            raise ConfigError(f"--out: {self.path} holds a trained policy ({os.path.basename(self.policy)}), "
                              "allowed: a new directory, --resume to continue that run, or --force to replace it")

    def adopt_best(self, state, within: float | None = None) -> tuple[float, int | None]:
        """After a resume: (selection score, iteration) of the weights in ``model_best.pt`` if they belong to the
        resumed run's history (``state``, a TrainState) and are the validation keep_best keeps of it
        (:func:`kept_entry`, ``within`` the preset's ``stack_validation_alone_within``); else the file is from a
        later, killed session (or missing) and is removed: (-1.0, None). The exported policy is then never one
        whose metrics name another iteration."""
        if not os.path.isfile(self.best_checkpoint):
            return -1.0, None
        saved_at = checkpoint_iteration(self.best_checkpoint)
        kept = kept_entry(state.history, within)
        if saved_at is not None and saved_at <= state.iteration and kept is not None \
                and kept["iteration"] == saved_at:
            return selection_score(kept), saved_at
        os.remove(self.best_checkpoint)
        return -1.0, None

    def drop_best(self) -> None:
        """A fresh run (--force into an old directory) starts without the old run's best checkpoint."""
        if os.path.isfile(self.best_checkpoint):
            os.remove(self.best_checkpoint)

    def create(self) -> None:
        """Make the directory (and its parents); ConfigError naming --out if that is not possible."""
        try:
            os.makedirs(self.path, exist_ok=True)
        except OSError as e:
            raise ConfigError(f"--out: cannot create {self.path} ({e.strerror})") from None

    def copy_local_policy(self, local_dir: str) -> None:
        """Copy the frozen local policy's files into ``local/``: a layer-2 directory is self-contained."""
        os.makedirs(os.path.join(self.path, "local"), exist_ok=True)
        for name in LOCAL_FILES:
            src, dst = os.path.join(local_dir, name), os.path.join(self.path, "local", name)
            if os.path.isfile(src) and os.path.abspath(src) != os.path.abspath(dst):
                shutil.copyfile(src, dst)

    def write_run(self, spec: SnakeSpec, config: dict) -> None:
        """``spec.json`` (the simulated snake) and ``config.json`` (stage, resolved preset, task configs)."""
        write_json(os.path.join(self.path, "spec.json"), spec.to_dict())
        write_json(os.path.join(self.path, "config.json"), config)

    def write_metrics(self, metrics: dict) -> None:
        """``metrics.json``: final held-out success and the run's accounting."""
        write_json(os.path.join(self.path, "metrics.json"), metrics)


def _trained_with(config: dict) -> dict:
    """A saved run's config.json ``config`` as the flat preset it trained with (dotted keys), :data:`RESUME_DEFAULTS`
    filled in for keys added after it was saved."""
    saved = {**RESUME_DEFAULTS, **_flat(config.get("preset", {}))}
    if "stack_validation" in saved:  # a layer-1 run saved before stack_validation_episodes probed every goal
        saved.setdefault("stack_validation_episodes", None)
        saved.setdefault("stack_validation_alone_within", None)  # and before the one-fold gate: none
        saved.setdefault("stack_validation_from", 0)  # and before the probe's first iteration: from the first
    return saved


def _flat(d: dict, prefix: str = "") -> dict:
    """``{"a": {"b": 1}}`` -> ``{"a.b": 1}``."""
    out = {}
    for key, value in d.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def _same_bytes(a: str, b: str) -> bool:
    with open(a, "rb") as fa, open(b, "rb") as fb:
        return fa.read() == fb.read()


def checkpoint_state(path: str) -> dict | None:
    """The TrainState (as a dict) a checkpoint written by PPOTrainer.save holds, None if unreadable."""
    import torch

    try:
        ck = torch.load(path, map_location="cpu", weights_only=False)
        state = dict(ck["infos"]["train_state"])
        state["iteration"] = int(state["iteration"])
        return state
    except Exception:  # a truncated or foreign file: treated as stale by the caller
        return None


def checkpoint_iteration(path: str) -> int | None:
    """The iteration a checkpoint written by PPOTrainer.save was saved at (its TrainState), None if unreadable."""
    state = checkpoint_state(path)
    return None if state is None else int(state["iteration"])


def recorded_env_steps(policy_dir: str):
    """Env steps the policy in ``policy_dir`` took to train (its metrics.json), None if not recorded. A local
    policy's steps count in the reuse method's budget."""
    try:
        with open(os.path.join(policy_dir, "metrics.json")) as f:
            return json.load(f).get("env_steps")
    except (OSError, ValueError):
        return None
