"""Stage drivers behind `modsnake train`: build env + trainer from a stage's preset, train, pick the policy,
evaluate it on held-out goals. Writing the run directory is :class:`~.run_dir.RunDir`'s, the console lines are
:class:`~.progress.Progress`'s (as rsl-rl keeps its runner apart from its logger)."""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import torch

from modsnake_warp.envs import ReachConfig, ReuseConfig
from modsnake_warp.envs.stages import STAGES, Stage, build_env, get_stage
from modsnake_warp.evaluate import HELD_OUT_SEED, VALIDATION_SEED, run_episodes
from modsnake_warp.export_onnx import export_onnx, export_rsl_policy_onnx
from modsnake_warp.policy_io import PolicyDir, load_policy_dir
from modsnake_warp.spec import SnakeSpec
from modsnake_warp.validate import ConfigError

from .presets import (
    check_counts,
    eval_processes,
    load_preset,
    merge,
    resolve_mixed_precision,
    resolve_processes,
    update_threads,
    with_tiers,
)
from .progress import Progress, fmt_steps, fmt_time
from .run_dir import MIXED_PRECISION, RunDir, recorded_env_steps, replaces_kept, selection_score, stack_judged

if TYPE_CHECKING:
    from .ppo import PPOTrainer

#: Seed offset of each torchrun rank's worlds (rank 0 keeps the preset's seed): distinct goal streams per rank.
RANK_SEED_STRIDE = 104_729


def resolve_preset(stage: str, overrides: dict | None, seed=None, num_envs=None, iterations=None,
                   device="cpu") -> dict:
    """The stage's preset on ``device`` (its ``on_device`` tier) with ``overrides`` and the CLI's flags applied,
    validated; a ``reuse`` section comes back in full (today's defaults filled in), the form every env builder and
    saved run reads."""
    preset = with_tiers(load_preset(stage), overrides or {}, device)
    if "reuse" in preset:
        preset["reuse"] = ReuseConfig.from_dict(preset["reuse"]).to_dict()
    for key, value in (("seed", seed), ("num_envs", num_envs), ("iterations", iterations)):
        if value is not None:
            preset[key] = value
    check_counts(preset)
    return preset


def steps_to(history: list, rate: float):
    """First evaluation in ``history`` at or above ``rate``: its (env_steps, wall_s), or (None, None)."""
    for h in history:
        if h["success_rate"] >= rate:
            return h["env_steps"], h["wall_s"]
    return None, None


def stage_spec(stage: str, preset: dict) -> SnakeSpec:
    """The snake a stage trains on: one grounded fold for layer 1, the n-fold snake otherwise."""
    return get_stage(stage).spec_of(SnakeSpec.from_dict(preset["spec"]))


def make_env(stage: str, spec: SnakeSpec, config: dict, num_envs: int, device: str, seed: int, local=None,
             held_out: bool = False, processes: int = 1):
    """The training (or, with ``held_out``, evaluation: no curricula) env of ``stage`` from its resolved config;
    with ``processes`` > 1 its worlds are split over that many CPU worker processes (a ProcessVecEnv; an evaluation
    env's workers draw one process's goals of ``seed``, so its goals do not depend on ``processes``)."""
    if processes > 1:
        from modsnake_warp.envs.multiproc import EnvFactory, ProcessVecEnv

        if device != "cpu":
            raise ConfigError(f"preset.processes: got {processes} on {device}, allowed: 1 off the CPU (one process "
                              "drives a GPU)")
        if local is not None and not os.path.isdir(getattr(local, "path", "")):
            raise ConfigError("preset.processes: the worker processes load the local policy from its directory; "
                              "allowed: 1 for a local policy that has none")
        factory = EnvFactory(stage, spec.to_dict(), config, seed, local_dir=local.path if local is not None else None,
                             evaluation=held_out)
        return ProcessVecEnv(factory, num_envs, processes)
    return build_env(stage, spec, config, num_envs, device, seed, local, held_out=held_out)


@dataclass
class StagePlan:
    """A PPO stage's run, checked and resolved, before anything is built or written (:func:`check_stage`)."""

    stage: str
    entry: Stage  # its registry entry
    preset: dict  # resolved preset
    spec: SnakeSpec  # the snake it trains on
    reach: ReachConfig
    config: dict  # what config.json will hold
    local: PolicyDir | None  # the frozen local policy (layer 2), None for the others or before layer 1 exists
    run: RunDir
    init_checkpoint: str | None = None  # the checkpoint preset.init_from names, checked (layer 2 only)


def check_stage(stage: str, out: str, *, device: str = "cpu", overrides: dict | None = None, seed=None,
                num_envs=None, iterations=None, resume: bool = False, local_dir: str | None = None,
                force: bool = False, local_pending: bool = False, main: bool = True) -> StagePlan:
    """Every check of a :func:`train_stage` run, nothing built or written: the preset and its flags, the snake,
    the frozen local policy (not with ``local_pending``: `pipeline` checks layer 2 before layer 1 has trained it),
    ``out`` (a finished run refused unless ``resume`` or ``force``; a resume must continue the run that is there,
    with its own settings) and the memory the run needs. Raises ConfigError naming the field or flag."""
    from modsnake_warp.budget import check_run_fits
    from modsnake_warp.policy_io import policy_io_sizes

    entry = get_stage(stage)
    if entry.trainer != "ppo":
        ppo = tuple(name for name, e in STAGES.items() if e.trainer == "ppo")
        raise ConfigError(f"stage: got {stage!r}, allowed: {ppo} (train_stage runs PPO stages)")
    if resume and force:
        raise ConfigError("--force: not with --resume, allowed: one of them (--resume continues the run in OUT, "
                          "--force replaces it)")
    if not isinstance(out, str) or not out:
        raise ConfigError(f"--out: got {out!r}, allowed: a directory path")
    preset = resolve_preset(stage, overrides, seed, num_envs, iterations, device)
    run = RunDir(out)
    # "auto" becomes this device's choice (a resumed run's own), so config.json records what the run trains with
    saved = run.saved_preset() if resume else {}  # config.json read once for both
    resolve_mixed_precision(preset["runner"]["algorithm"], device, saved.get(MIXED_PRECISION))
    resolve_processes(preset, device, saved.get("processes"))
    n_set = preset["spec"].get("n", 1)
    if entry.fold_only and n_set != 1:  # spec_of would quietly train one fold: say so instead
        raise ConfigError(f"--set spec.n: got {n_set!r} for 'train {stage}', allowed: 1 (it trains one grounded "
                          "fold; the number of folds is set on 'train global' / 'train flat')")
    spec = stage_spec(stage, preset)
    reach = ReachConfig.from_dict(preset["reach"])
    config = {"stage": stage, "preset": preset, "reach": reach.to_dict(), "device": device}
    local, init_checkpoint = None, None
    if entry.needs_local:
        from .fold_shared import is_fold_shared

        if is_fold_shared(config):
            # It gives theta to every fold, on any n (its policy file runs on other n: eval --set spec.n=N), so
            # neither key may narrow theta; resolve_preset wrote the whole ReuseConfig.
            for key in ("theta_folds", "theta_last_from"):
                if preset["reuse"][key]:
                    raise ConfigError(f"--set reuse.{key}: got {preset['reuse'][key]!r} with runner.actor.class_name "
                                      "FoldSharedMLPModel, allowed: 0 (the fold-shared actor gives theta to every "
                                      "fold, on any n)")
            if reach.observe_phase:
                raise ConfigError("--set reach.observe_phase: got True with runner.actor.class_name "
                                  "FoldSharedMLPModel, allowed: False (the fold-shared actor splits the global row "
                                  "into folds)")
        if not local_pending:
            if local_dir is None:
                raise ConfigError("--local: missing, allowed: a directory written by 'modsnake train local'")
            local = load_policy_dir(local_dir, device, flag="--local")
            if local.stage != "local":
                raise ConfigError(f"--local: {local_dir} holds a {local.stage!r} policy, allowed: a 'local' one")
            local.check_fold_matches(spec)
        config["reuse"] = preset["reuse"]
        if preset.get("init_from") is not None:
            init_checkpoint = _init_checkpoint(preset, spec)
    if resume:
        run.check_resume(stage, preset, local_dir if entry.needs_local else None)
    run.check_fresh(resume=resume, force=force)
    obs_dim, act_dim = policy_io_sizes(stage, spec, config)
    links = spec.dof * (2 if entry.fold_only and reach.base_motion > 0 else 1)  # a carried fold simulates its carrier
    check_run_fits(device=device, worlds=preset["num_envs"], links=links, obs_dim=obs_dim, act_dim=act_dim,
                   steps=preset["runner"]["num_steps_per_env"], eval_worlds=preset["eval_episodes"] if main else 0)
    return StagePlan(stage=stage, entry=entry, preset=preset, spec=spec, reach=reach, config=config, local=local,
                     run=run, init_checkpoint=init_checkpoint)


def train_stage(stage: str, out: str, *, device: str = "cpu", overrides: dict | None = None, seed=None,
                num_envs=None, iterations=None, resume: bool = False, local_dir: str | None = None,
                quiet: bool = False, curve=None, force: bool = False) -> dict:
    """Train the PPO stage ``stage`` (e.g. "local": layer 1; "global": layer 2 over the frozen policy in
    ``local_dir``) into ``out``; returns the metrics also written to ``out/metrics.json``.

    With a :class:`~modsnake_warp.curves.Curve`, the policy is also judged on held-out goals at the curve's
    env-step intervals (on this stage's own task unless the curve brings its own ``evaluate``); its points and
    reward trend go into the metrics as ``curve`` and ``reward_trend``.

    Under ``torchrun`` (WORLD_SIZE > 1) every rank steps its own worlds (its own goal seed; on CUDA its own GPU,
    cuda:LOCAL_RANK) and PPO averages the gradients over ranks; only rank 0 evaluates, prints and writes.

    Four steps: check (:func:`check_stage`, before ``out`` is created), set up (:func:`_set_up`: envs, trainer,
    the run directory, a resumed checkpoint), the loop (:class:`_Iterations`: validation, best checkpoint,
    progress), finish (:func:`_finish`: export, held-out test, metrics). The exported policy is the best validated
    one whose weights this run holds (a resumed run drops a model_best.pt a killed session left behind), and
    metrics.json names its iteration; Ctrl-C saves the checkpoint and exports that policy too."""
    from .ppo import dist_ranks

    rank, local_rank, world = dist_ranks()
    main = rank == 0
    if world > 1 and str(device).startswith("cuda"):
        device = f"cuda:{local_rank}"  # one GPU per rank
    plan = check_stage(stage, out, device=device, overrides=overrides, seed=seed, num_envs=num_envs,
                       iterations=iterations, resume=resume, local_dir=local_dir, force=force, main=main)
    progress = Progress(stage, quiet=quiet or not main)
    s = _set_up(plan, device=device, rank=rank, world=world, resume=resume, local_dir=local_dir, progress=progress)
    hook = _Iterations(plan, s, device=device, main=main, curve=curve, progress=progress)
    try:
        s.trainer.learn(plan.preset["iterations"], hook)
    except KeyboardInterrupt:
        if main:
            _save_interrupted(plan, s, device, progress)
        sys.exit(130)
    if hasattr(s.env, "close"):
        s.env.close()  # worker processes of a ProcessVecEnv
    if not main:
        st = s.trainer.state
        return {"stage": stage, "rank": rank, "world_size": world, "env_steps": st.env_steps,
                "iterations": st.iteration}
    return _finish(plan, s, device=device, world=world, curve=curve, progress=progress)


@dataclass
class _Session:
    """What :func:`_set_up` built for one session of a run."""

    env: Any
    eval_env: Any  # validation goals (rank 0 only; None on the others)
    trainer: PPOTrainer
    t_start: float
    best: list  # [selection score, iteration] of the weights in model_best.pt (this run's own; run_dir.selection_score)
    end_it: int  # the iteration this session ends at (where it started + the preset's iterations)
    stack_probe: Any = None  # layer 1 with preset.stack_validation: the θ = 0 stack each validation also judges


def _init_checkpoint(preset: dict, spec: SnakeSpec) -> str:
    """The checkpoint ``preset.init_from`` names, checked (train/fold_shared.check_init_from)."""
    from .fold_shared import check_init_from

    path = preset["init_from"]
    if not isinstance(path, str) or not path:
        raise ConfigError(f"preset.init_from: got {path!r}, allowed: null or a 'train global' run directory")
    return check_init_from(path, preset["runner"], spec.k, ReuseConfig.from_dict(preset["reuse"]).theta_per_fold(spec.k))


def _set_up(plan: StagePlan, *, device: str, rank: int, world: int, resume: bool, local_dir: str | None,
            progress: Progress) -> _Session:
    """The envs and the trainer; then (rank 0) the run directory, created only now that every check passed,
    with the resumed checkpoint, the frozen local policy's copy and config.json (its sessions)."""
    from .fold_shared import init_from, resolve_models
    from .ppo import PPOTrainer

    main = rank == 0
    stage, preset, spec, config, local, run = plan.stage, plan.preset, plan.spec, plan.config, plan.local, plan.run
    torch.manual_seed(preset["seed"])
    t_start = time.time()
    env = make_env(stage, spec, config, preset["num_envs"], device, preset["seed"] + RANK_SEED_STRIDE * rank, local,
                   processes=preset["processes"])
    # the validation worlds split over the same processes (the same goals as in one): on 6-8 folds the
    # validations were 40-60 % of a layer-2 run in one process (docs/lab/main_job.md)
    eval_env = make_env(stage, spec, config, preset["eval_episodes"], device, VALIDATION_SEED, local,
                        held_out=True, processes=eval_processes(preset, device)) if main else None
    runner = resolve_models(preset["runner"], stage, spec.k,
                            ReuseConfig.from_dict(config["reuse"]).theta_per_fold(spec.k) if "reuse" in config else 0)
    trainer = PPOTrainer(env, runner, log_dir=run.tensorboard if main else None, device=device,
                         update_threads=update_threads(preset, device))
    trainer.session_start = t_start
    if plan.init_checkpoint is not None and not resume:
        init_from(trainer, plan.init_checkpoint, spec.n, ReuseConfig.from_dict(config["reuse"]).theta_per_fold(spec.k))
    if main:
        run.create()  # only now: every configuration error above left nothing behind
    best = [-1.0, None]
    if resume:
        trainer.load(run.checkpoint)
        progress.say(f"resumed {run.checkpoint} at iteration {trainer.state.iteration}, "
                     f"{fmt_steps(trainer.state.env_steps)} steps")
        if main:
            best[:] = run.adopt_best(trainer.state, preset.get("stack_validation_alone_within"))
    elif main:
        run.drop_best()
    if local is not None and main:  # the global policy directory carries its frozen local policy
        assert local_dir is not None
        run.copy_local_policy(local_dir)
        config["local_steps"] = recorded_env_steps(local_dir)
    if main:  # each session of the run: where it started and on what (a resumed run keeps its earlier ones)
        config["sessions"] = [*run.saved_sessions(resume), {"from_iteration": trainer.state.iteration,
                                                             "device": device, "world_size": world}]
        run.write_run(spec, config)
    procs = f" in {preset['processes']} processes" if preset["processes"] > 1 else ""
    solver = getattr(env, "solver_name", None) or getattr(env, "sim").solver_name
    ranks = f" x {world} ranks" if world > 1 else ""
    progress.say(f"{plan.entry.describe(spec)}, {preset['num_envs']} worlds{procs}{ranks} on {device} ({solver}), "
                 f"{preset['iterations']} iterations x {trainer.steps_per_iteration} steps; {preset['eval_episodes']} "
                 f"validation goals while training, {preset['eval_episodes']} held-out at the end; writing "
                 f"{run.path}")
    end_it = trainer.state.iteration + preset["iterations"]
    return _Session(env=env, eval_env=eval_env, trainer=trainer, t_start=t_start, best=best, end_it=end_it,
                    stack_probe=_stack_probe(plan, device, end_it) if main else None)


def _stack_probe(plan: StagePlan, device: str, last_iteration: int):
    """The θ = 0 stack of ``preset.stack_validation`` folds that layer 1's validation also judges (None when 0, or
    when the run ends at ``last_iteration`` before ``stack_validation_from``: no validation would run it)."""
    folds = plan.preset.get("stack_validation", 0)
    if not folds or last_iteration < plan.preset.get("stack_validation_from", 0):
        return None
    episodes = plan.preset["eval_episodes"]  # the first stack_validation_episodes of them (None: all)
    if plan.preset.get("stack_validation_episodes") is not None:
        episodes = min(episodes, plan.preset["stack_validation_episodes"])
    return stack_probe(plan.spec, plan.reach, folds, episodes, device,
                       processes=eval_processes({**plan.preset, "eval_episodes": episodes}, device))


def stack_probe(fold_spec: SnakeSpec, reach: ReachConfig, folds: int, episodes: int, device: str,
                seed: int = VALIDATION_SEED, processes: int = 1):
    """A :class:`~modsnake_warp.envs.stack_probe.StackProbe` of a layer-1 run (its fold ``fold_spec``, its task
    ``reach``): that fold on ``folds`` folds under the default global preset's task of that n (its anchors, taper
    and episode; no taper over an absolute-action fold), ``episodes`` goals of stream ``seed`` (validation by
    default), its worlds over ``processes`` CPU workers."""
    from modsnake_warp.envs.stack_probe import StackProbe

    glob = resolve_preset("global", {"spec": {"n": folds}})  # the preset of that n (from_folds)
    return StackProbe(fold_spec.replace(n=folds), reach, ReachConfig.from_dict(glob["reach"]),
                      ReuseConfig.from_dict(glob["reuse"]), episodes, device, seed=seed, processes=processes)


class _Iterations:
    """The loop's per-iteration hook (rank 0): the curve's held-out points, validation every ``eval_every`` and at
    the end (keeping the best validated weights in model_best.pt), the checkpoint, the progress line."""

    def __init__(self, plan: StagePlan, s: _Session, *, device: str, main: bool, curve, progress: Progress):
        self.plan, self.s, self.main, self.curve, self.progress = plan, s, main, curve, progress
        trainer = s.trainer
        self.end_it = s.end_it
        if curve is not None and main:
            if curve.evaluate is None:
                curve_env = make_env(plan.stage, plan.spec, plan.config, curve.episodes, device, HELD_OUT_SEED,
                                     plan.local, held_out=True)
                curve.evaluate = lambda pol: run_episodes(curve_env, lambda obs: pol(obs))
            if not curve.points:  # a resumed run's curve (Curve.restore) has its start point already
                curve.start(trainer.policy(), trainer.state.wall_s)
        progress.begin(trainer.state.iteration, self.end_it, trainer.state.wall_s)
        if main and plan.preset.get("eval_start") and trainer.state.iteration == 0:
            progress.say(f"validation of the starting policy (iteration 0): {100 * self.validate(trainer)['success_rate']:.1f}%")

    def validate(self, tr) -> dict:
        """One validation evaluation, recorded in the history (and returned: its entry); the best one's weights
        saved to model_best.pt."""
        policy = tr.policy()
        res = run_episodes(self.s.eval_env, lambda obs: policy(obs))
        entry = {"iteration": tr.state.iteration, "env_steps": tr.state.env_steps, "wall_s": round(tr.state.wall_s, 2),
                 "success_rate": res["success_rate"], "mean_final_distance_m": res["mean_final_distance_m"]}
        if self.s.stack_probe is not None and tr.state.iteration >= self.plan.preset.get("stack_validation_from", 0):
            stack = self.s.stack_probe(policy)
            entry.update(stack_success_rate=stack["success_rate"],
                         stack_mean_final_distance_m=stack["mean_final_distance_m"])
        tr.state.history.append(entry)
        if self.plan.preset.get("keep_validated"):
            self.plan.run.save_validated(tr, entry)
        best, history = self.s.best, tr.state.history
        kept = next((h for h in history if h["iteration"] == best[1]), None)  # None: model_best.pt holds none
        if self.plan.preset["keep_best"] and replaces_kept(
                kept, entry, history, self.plan.preset.get("stack_validation_alone_within")):
            tr.save(self.plan.run.best_checkpoint)  # PPO can collapse late (measured on layer 2): keep the best
            best[:] = [selection_score(entry), tr.state.iteration]
        return entry

    def __call__(self, tr, info) -> None:
        it = info["iteration"]
        if not self.main:
            return
        preset = self.plan.preset
        if self.curve is not None:
            self.curve.after_iteration(tr.policy(), info, last=it == self.end_it)
        every = preset["eval_every"]
        entry = self.validate(tr) if (every and it % every == 0) or it == self.end_it else {}
        if it % preset["runner"]["save_interval"] == 0:
            tr.save(self.plan.run.checkpoint)
        self.progress.iteration(info, entry.get("success_rate"), stack=entry.get("stack_success_rate"),
                                stack_folds=preset.get("stack_validation", 0))


def _save_interrupted(plan: StagePlan, s: _Session, device: str, progress: Progress) -> None:
    """Ctrl-C: the checkpoint, the best validated policy so far exported, metrics.json marked interrupted."""
    trainer, run, best, preset = s.trainer, plan.run, s.best, plan.preset
    trainer.save(run.checkpoint)
    st = trainer.state
    selected = export_selected(trainer, run, best[1] if preset["keep_best"] else None)
    run.write_metrics({"stage": plan.stage, "interrupted": True, "selected_iteration": selected,
                       "selected_validation": best[0] if selected == best[1] else None,
                       "env_steps": st.env_steps, "iterations": st.iteration,
                       "train_wall_s": round(st.wall_s, 2), "total_wall_s": round(trainer.total_wall_s(), 2),
                       "history": st.history, "device": device, "seed": preset["seed"]})
    what = (f"the best validated policy so far (iteration {selected})" if selected == best[1] else
            f"the current policy (iteration {selected}; none validated yet)")
    progress.say(f"interrupted at iteration {st.iteration}; checkpoint saved to {run.checkpoint} "
                 f"(--resume); {run.policy} and policy.onnx hold {what}")


def _finish(plan: StagePlan, s: _Session, *, device: str, world: int, curve, progress: Progress) -> dict:
    """The checkpoint, the selected policy exported, the held-out test, metrics.json; returns the metrics."""
    trainer, run, preset, st = s.trainer, plan.run, plan.preset, s.trainer.state
    trainer.save(run.checkpoint)
    selected = export_selected(trainer, run, s.best[1] if preset["keep_best"] else None)
    test_env = make_env(plan.stage, plan.spec, plan.config, preset["eval_episodes"], device, HELD_OUT_SEED,
                        plan.local, held_out=True, processes=eval_processes(preset, device))
    final = run_episodes(test_env, lambda obs: trainer.policy()(obs))
    for env in (test_env, s.eval_env, s.stack_probe):
        if hasattr(env, "close"):
            env.close()  # worker processes of a ProcessVecEnv
    s90, t90 = steps_to(st.history, 0.9)
    metrics = {
        "stage": plan.stage,
        "success_rate": final["success_rate"],
        "mean_final_distance_m": final["mean_final_distance_m"],
        "median_final_distance_m": final["median_final_distance_m"],
        "success_rate_reach_relative": final["success_rate_reach_relative"],  # the threshold per 1.2 m of arm
        "eval_episodes": final["episodes"],
        "env_steps": st.env_steps,
        "iterations": st.iteration,
        "train_wall_s": round(st.wall_s, 2),  # collection + updates, every session of the run
        "total_wall_s": round(trainer.total_wall_s(), 2),  # the run's processes, every session (>= train_wall_s)
        "session_wall_s": round(time.time() - s.t_start, 2),  # this process only
        "selected_iteration": selected,
        # what keep_best chose it by: the one fold's validation, or the θ = 0 stack of that many folds (among the
        # folds as good alone as the best so far, where the preset gates it)
        "selected_by": _selected_by(preset, next((h for h in st.history if h["iteration"] == selected), None)),
        "env_steps_to_90": s90,  # first validation evaluation at >= 90 %
        "train_wall_s_to_90": t90,
        "history": st.history,
        "device": device,
        "seed": preset["seed"],
        "world_size": world,  # torchrun ranks (env_steps counts every rank's worlds)
    }
    if plan.entry.needs_local:
        metrics["local_env_steps"] = plan.config["local_steps"]
    if curve is not None:
        metrics["curve"], metrics["reward_trend"] = curve.points, curve.rewards
    run.write_metrics(metrics)
    progress.say(f"done: held-out success {100 * final['success_rate']:.1f}% (policy of iteration {selected}) "
                 f"(median final distance {1e3 * final['median_final_distance_m']:.1f} mm) after "
                 f"{fmt_steps(st.env_steps)} steps, {fmt_time(st.wall_s)} training; policy in {run.path}/policy.pt")
    return metrics


def _selected_by(preset: dict, entry: dict | None) -> str:
    """metrics.json's ``selected_by``: what keep_best ranked the validations by (``entry``: the selected one's
    validation, None when it had none)."""
    if not preset["keep_best"]:
        return "last iteration"
    if not preset.get("stack_validation"):
        return "validation"
    if entry is not None and not stack_judged(entry):  # no probe ran (a probed entry replaces unprobed ones)
        return f"validation (no stack probe before stack_validation_from, iteration {preset['stack_validation_from']})"
    within = preset.get("stack_validation_alone_within")
    gate = "" if within is None else f", within {within:g} of the best one-fold validation so far"
    start = f", from iteration {preset['stack_validation_from']}" if preset.get("stack_validation_from") else ""
    return f"stack_validation ({preset['stack_validation']} folds{start}{gate})"


def export_selected(trainer, run: RunDir, best_iteration: int | None) -> int:
    """Write policy.pt and policy.onnx of the best validated weights (model_best.pt, when they are not the current
    ones) or of the current ones; returns the iteration the written weights were saved at, read from the file
    that is exported, so the label cannot drift from the weights. model.pt stays the last checkpoint."""
    selected = trainer.state.iteration
    if best_iteration is not None and best_iteration != selected and os.path.isfile(run.best_checkpoint):
        selected = trainer.load_weights(run.best_checkpoint)
    trainer.runner.export_policy_to_jit(run.path, os.path.basename(run.policy))
    export_rsl_policy_onnx(trainer.runner, run.path)  # the same actor for runtimes without torch
    return selected


def train_local(out: str, **kwargs) -> dict:
    """Train layer 1 (one grounded fold) into ``out`` (see :func:`train_stage`)."""
    return train_stage("local", out, **kwargs)


def train_global(out: str, local_dir: str, **kwargs) -> dict:
    """Train layer 2 over the frozen local policy in ``local_dir`` into ``out`` (see :func:`train_stage`)."""
    return train_stage("global", out, local_dir=local_dir, **kwargs)


def train_a3c_stage(out: str, *, device: str = "cpu", overrides: dict | None = None, seed=None,
                    quiet: bool = False, curve=None, force: bool = False) -> dict:
    """Train the A3C baseline (asynchronous workers on CPU) into ``out``: TorchScript actor, spec, config,
    metrics with the held-out success of the deterministic actor.

    With a :class:`~modsnake_warp.curves.Curve`, the shared actor is copied at the curve's env-step intervals
    while the workers run and each copy is judged on held-out goals afterwards (judging it during the run would
    take the workers' cores)."""
    import copy
    import dataclasses

    from modsnake_warp.kernels.observations import global_obs_dim
    from modsnake_warp.validate import from_dict as build

    from .a3c import A3CConfig, ActorCritic, train_a3c

    if device != "cpu":
        raise ConfigError(f"--device: got {device!r}, allowed: 'cpu' (A3C workers share CPU tensors)")
    entry = get_stage("a3c")
    preset = merge(load_preset("a3c"), overrides or {})
    if seed is not None:
        preset["seed"] = seed
    cfg = build(A3CConfig, {**preset["a3c"], "seed": preset["seed"]}, "A3CConfig")
    spec = entry.spec_of(SnakeSpec.from_dict(preset["spec"]))
    reach = ReachConfig.from_dict(preset["reach"])
    progress = Progress("a3c", quiet=quiet)
    run = RunDir(out)
    run.check_fresh(resume=False, force=force)  # A3C has no --resume
    run.create()

    obs_dim, act_dim = global_obs_dim(spec.n, spec.k, spec.k, reach.observe_phase), spec.dof  # FlatEnv's, unbuilt
    progress.say(f"{spec.n}x{spec.k} snake, {cfg.workers} workers x {cfg.worlds_per_worker} worlds, "
                 f"{cfg.total_env_steps} env steps; writing {out}")
    t0 = time.time()
    snapshots = []  # (env steps, wall s, actor state)
    progress_line = {"next": 0}

    def on_progress(model, env_steps, mean_reward):
        if curve is not None:
            if env_steps == 0 or curve.due(env_steps):
                snapshots.append((env_steps, time.time() - t0, copy.deepcopy(model.actor.state_dict())))
                curve.mark(env_steps)
            curve.add_reward(env_steps, mean_reward)
        if env_steps >= progress_line["next"]:
            progress_line["next"] += max(cfg.total_env_steps // 20, 1)
            rate = env_steps / max(time.time() - t0, 1e-9)
            rew = "" if mean_reward is None else f"  reward {mean_reward:+.3f}"
            progress.say(f"steps {fmt_steps(env_steps):>6}/{fmt_steps(cfg.total_env_steps)}{rew}  "
                         f"{rate / 1e3:.1f}k steps/s")

    shared, updates, steps, adam_steps = train_a3c(cfg, spec.to_dict(), reach.to_dict(), obs_dim, act_dim,
                                                   on_progress=on_progress)
    wall = time.time() - t0
    actor = shared.actor.eval()
    config = {"stage": "a3c", "preset": preset, "reach": reach.to_dict(), "a3c": dataclasses.asdict(cfg),
              "device": device}
    if curve is not None:
        snapshots.append((steps, wall, copy.deepcopy(actor.state_dict())))
        judge = ActorCritic(obs_dim, act_dim, cfg.hidden, cfg.init_std).actor.eval()
        curve_env = build_env("a3c", spec, config, curve.episodes, "cpu", HELD_OUT_SEED, held_out=True)
        for env_steps, at, state in snapshots:
            judge.load_state_dict(state)
            with torch.no_grad():
                res = run_episodes(curve_env, lambda obs: judge(obs["policy"]))
            curve.record(env_steps, res, at)
        rates = " ".join(f"{100 * p['success_rate']:.0f}%" for p in curve.points)
        progress.say(f"judged {len(snapshots)} snapshots on {curve.episodes} held-out goals: {rates}")
    traced = torch.jit.trace(actor, torch.zeros(1, obs_dim))
    traced.save(run.policy)  # pyright: ignore[reportAttributeAccessIssue]  (trace's return type is a union)
    export_onnx(actor, obs_dim, os.path.join(run.path, "policy.onnx"))
    test_env = build_env("a3c", spec, config, preset["eval_episodes"], "cpu", HELD_OUT_SEED, held_out=True)
    with torch.no_grad():
        final = run_episodes(test_env, lambda obs: actor(obs["policy"]))
    run.write_run(spec, config)
    metrics = {"stage": "a3c", "success_rate": final["success_rate"],
               "mean_final_distance_m": final["mean_final_distance_m"], "eval_episodes": final["episodes"],
               "env_steps": steps, "train_wall_s": round(wall, 2), "updates_per_worker": updates,
               "shared_adam_steps": adam_steps, "seed": preset["seed"]}
    if curve is not None:
        metrics["curve"], metrics["reward_trend"] = curve.points, curve.rewards
    run.write_metrics(metrics)
    progress.say(f"done: held-out success {100 * final['success_rate']:.1f}% after {fmt_steps(steps)} steps, "
                 f"{fmt_time(wall)}; updates per worker {updates}; policy in {out}/policy.pt")
    return metrics
