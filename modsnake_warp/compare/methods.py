"""One run per method: reuse (layer 1 with its zero-theta probe, then layer 2), reuse over a trained fold, flat
PPO, A3C and the IK controller, each under the comparison's env-step budget, each returning its curve record."""

from __future__ import annotations

import dataclasses
import os
import time

from ..envs.stages import STAGES, Stage
from ..validate import ConfigError
from .config import (
    QUICK_A3C,
    CompareConfig,
    _layer1_overrides,
    _layer2_overrides,
    _local_overrides,
    _ppo_overrides,
    _spec_overrides,
    iterations_within,
    snake_of,
)


# ---------------------------------------------------------------------- one run per method
def _global_preset(cfg: CompareConfig, seed: int):
    """(overrides, resolved preset, env steps per iteration) of layer 2 on ``cfg``'s snake."""
    from ..envs import ReuseConfig
    from ..train.driver import resolve_preset

    overrides = _layer2_overrides(cfg)
    preset = resolve_preset("global", overrides, seed)
    per_it = (preset["num_envs"] * preset["runner"]["num_steps_per_env"]
              * ReuseConfig.from_dict(preset["reuse"]).decimation)
    return overrides, preset, per_it


def _layer2_settings(cfg: CompareConfig) -> dict:
    """What a reuse run's layer 2 was made with beyond RUN_FIELDS: the resolved ReuseConfig and the θ network, so
    a finished run of another preset is not read back as today's."""
    from ..envs import ReuseConfig

    _, preset, _ = _global_preset(cfg, 0)
    actor = preset["runner"]["actor"]
    # num_envs only when --layer2-envs set it apart: runs from before the flag (and without it) keep matching.
    # num_steps_per_env: the θ decisions an update sees, which the hold alone does not fix (records from before the
    # key are read with LEGACY_STEPS_PER_ENV, see _same_run).
    return {"reuse": ReuseConfig.from_dict(preset["reuse"]).to_dict(), "hidden_dims": list(actor["hidden_dims"]),
            "num_steps_per_env": preset["runner"]["num_steps_per_env"],
            **({"num_envs": preset["num_envs"]} if cfg.layer2_envs is not None else {})}


#: The global preset's num_steps_per_env for each θ hold (reuse.decimation) it was ever paired with before a run's
#: record held the count: 16 with θ every control step (until 121f825), 4 with the 1 s hold (121f825 to fee4e83; from
#: 8 folds on since), 8 with the 0.5 s hold (fee4e83 to 250d935). A record of any other hold is re-run.
LEGACY_STEPS_PER_ENV = {1: 16, 25: 8, 50: 4}


def recorded_layer2(done: dict) -> dict | None:
    """A finished reuse run's ``layer2`` record in today's form (the step count of an older record filled in from
    its hold by :data:`LEGACY_STEPS_PER_ENV`; None when it has no record)."""
    rec = done.get("layer2")
    if not isinstance(rec, dict) or "num_steps_per_env" in rec:
        return rec
    hold = rec["reuse"].get("decimation") if isinstance(rec.get("reuse"), dict) else None
    return {**rec, "num_steps_per_env": LEGACY_STEPS_PER_ENV.get(hold)}


def _layer1_settings(cfg: CompareConfig) -> dict:
    """What a reuse run's layer 1 chose its fold by beyond RUN_FIELDS: the local preset's ``stack_validation``
    (a run recorded before it existed chose on the one fold: 0)."""
    from ..train.driver import resolve_preset

    return {"stack_validation": resolve_preset("local", _layer1_overrides(cfg), 0).get("stack_validation", 0)}


def _layer2(out: str, local_dir: str, cfg: CompareConfig, seed: int, device: str, say, offset: int) -> tuple:
    """Layer 2 over the frozen policy in ``local_dir`` for the whole iterations left of the budget after
    ``offset`` steps: (its Curve, its metrics)."""
    from ..curves import Curve
    from ..train.driver import train_global

    overrides, _, per_it = _global_preset(cfg, seed)
    its = iterations_within(cfg.budget - offset, per_it, "layer-2")
    curve = Curve(cfg.eval_every, cfg.eval_episodes, offset=offset, phase="layer 2")
    global_dir = os.path.join(out, "global")
    say(f"[compare] reuse seed {seed}: layer 2, {its} iterations -> {global_dir}")
    gm = train_global(global_dir, local_dir, device=device, overrides={**overrides, "eval_every": 0}, seed=seed,
                      iterations=its, curve=curve, force=True)
    return curve, gm


def _run_reuse(out: str, cfg: CompareConfig, seed: int, device: str, say) -> dict:
    """Layer 1 (``cfg.local_iterations`` or the preset's iterations) with the whole-task zero-theta probe, then
    layer 2 until the budget is spent."""
    from ..curves import Curve
    from ..envs import ReachConfig, ReuseConfig
    from ..envs.stack_probe import StackProbe
    from ..evaluate import HELD_OUT_SEED
    from ..policy_io import load_policy_dir
    from ..train.driver import resolve_preset, train_local

    quick = _layer1_overrides(cfg)
    local_its = cfg.local_iterations or (2 if cfg.quick else None)
    local_preset = resolve_preset("local", quick, seed, iterations=local_its)
    _, global_preset, per_global_it = _global_preset(cfg, seed)
    spec = snake_of(cfg)
    local_steps = local_preset["iterations"] * local_preset["num_envs"] * local_preset["runner"]["num_steps_per_env"]
    if cfg.budget - local_steps < per_global_it:
        raise ConfigError(f"--budget: got {cfg.budget}, allowed: more than layer 1's {local_steps} steps plus one "
                          f"layer-2 iteration ({per_global_it} steps) (or a smaller --local-iterations)")

    # the whole stack at theta = 0 with the in-training policy (held-out goals: this is the comparison's curve)
    probe = StackProbe(spec, ReachConfig.from_dict(local_preset["reach"]), ReachConfig.from_dict(global_preset["reach"]),
                       ReuseConfig.from_dict(global_preset["reuse"]), cfg.eval_episodes, device, seed=HELD_OUT_SEED)
    c1 = Curve(cfg.eval_every, cfg.eval_episodes, rewards=False, phase="layer 1 (theta = 0)", evaluate=probe)
    local_dir = os.path.join(out, "local")
    say(f"[compare] reuse seed {seed}: layer 1, {local_steps} steps -> {local_dir}")
    # force: run_one has decided to (re)train this run (no matching curve.json), whatever an earlier one left.
    lm = train_local(local_dir, device=device, overrides=quick, seed=seed, iterations=local_its, curve=c1, force=True)
    # The seam: layer 2 reuses the exported policy.pt (the best validated iteration), not the last iteration
    # that the layer-1 curve judged at its end; the point at the end of layer 1 must be that policy's.
    seam_steps = lm["env_steps"]
    exported = load_policy_dir(local_dir, device)
    c1.points = [p for p in c1.points if p["env_steps"] < seam_steps]
    c1.record(seam_steps, probe.judge(exported.policy), lm["train_wall_s"])
    c1.points[-1]["local_policy_iteration"] = lm["selected_iteration"]
    c2, gm = _layer2(out, local_dir, cfg, seed, device, say, offset=seam_steps)
    return {"points": c1.points + c2.points, "rewards": c2.rewards, "final_success_rate": gm["success_rate"],
            "env_steps": lm["env_steps"] + gm["env_steps"], "layer1_env_steps": lm["env_steps"],
            "local_success_rate": lm["success_rate"], "local_selected_iteration": lm["selected_iteration"],
            "local_iterations_trained": lm["iterations"],
            "train_wall_s": lm["train_wall_s"] + gm["train_wall_s"]}


def _run_reuse_pretrained(out: str, cfg: CompareConfig, seed: int, device: str, say) -> dict:
    """Layer 2 alone over the already-trained local policy in ``cfg.local_dir``: the whole budget is layer 2's
    (the local policy's own training steps are not counted; they are recorded as ``local_env_steps``)."""
    from ..train.run_dir import recorded_env_steps

    local_dir = cfg.local_dir
    if local_dir is None:  # CompareConfig refuses reuse_pretrained without --local; a direct call may not
        raise ConfigError("--local: missing, allowed: the layer-1 policy directory that reuse_pretrained reuses")
    c2, gm = _layer2(out, local_dir, cfg, seed, device, say, offset=0)
    return {"points": c2.points, "rewards": c2.rewards, "final_success_rate": gm["success_rate"],
            "env_steps": gm["env_steps"], "layer1_env_steps": 0, "local_dir": os.path.abspath(local_dir),
            "local_env_steps": recorded_env_steps(local_dir), "train_wall_s": gm["train_wall_s"]}


#: The file a resumable run keeps its curve in while it trains (Curve.keep_in); removed once curve.json is written.
PARTIAL = "curve_partial.json"


def _resume_point(out: str, curve, meta: dict, preset: dict, its: int, say) -> int:
    """The iteration to continue a killed run in ``out`` from: its checkpoint's, when the curve it kept
    (:data:`PARTIAL`) was made by this very run (``meta``: run_one's settings and the device), reaches the checkpoint,
    and the checkpoint is of this run's preset (its env steps those of its iterations, ``check_resume`` passes) and
    short of its ``its`` iterations; ``curve`` then holds the points up to there. 0: start afresh."""
    import json

    from ..train.run_dir import RunDir, checkpoint_state

    path, ckpt = os.path.join(out, PARTIAL), os.path.join(out, "model.pt")
    if not (os.path.isfile(path) and os.path.isfile(ckpt)):
        return 0
    try:
        with open(path) as f:
            saved = json.load(f)
    except (OSError, ValueError):
        return 0
    state = checkpoint_state(ckpt)
    per_it = preset["num_envs"] * preset["runner"]["num_steps_per_env"]
    if ({k: saved.get(k) for k in meta} != meta or not saved.get("points") or state is None
            or not 0 < state["iteration"] < its or state.get("env_steps") != state["iteration"] * per_it
            or int(saved.get("stage_steps", -1)) < state["env_steps"]):
        return 0
    try:
        RunDir(out).check_resume("flat", preset, None)
    except ConfigError as e:  # the preset changed since (a --set, a new default): this run cannot go on
        say(f"[compare] {meta['method']} seed {meta['seed']}: not resuming the killed run ({e}); starting afresh")
        return 0
    curve.restore(saved, state["env_steps"])
    say(f"[compare] {meta['method']} seed {meta['seed']}: resuming the killed run at iteration {state['iteration']} "
        f"({state['env_steps'] / 1e6:.2f}M steps, {len(curve.points)} held-out points kept)")
    return int(state["iteration"])


def _run_flat(out: str, cfg: CompareConfig, seed: int, device: str, say, meta: dict | None = None) -> dict:
    """Flat PPO under the budget. With ``meta`` (run_one's settings of this run) the run is resumable: its curve is
    kept in :data:`PARTIAL` as it trains, and a run killed before it finished continues from its last checkpoint."""
    from ..curves import Curve
    from ..train.driver import resolve_preset, train_stage

    overrides = _ppo_overrides(cfg)
    preset = resolve_preset("flat", overrides, seed)
    its = iterations_within(cfg.budget, preset["num_envs"] * preset["runner"]["num_steps_per_env"], "flat PPO")
    curve = Curve(cfg.eval_every, cfg.eval_episodes, phase="flat PPO")
    kept = {**meta, "device": device} if meta is not None else None
    done = _resume_point(out, curve, kept, preset, its, say) if kept is not None else 0
    if done == 0:  # _resume_point left the curve untouched
        for stale in ("model.pt", "model_best.pt"):  # an earlier run's, which a later resume must never take
            if os.path.isfile(os.path.join(out, stale)):
                os.remove(os.path.join(out, stale))
    if kept is not None:
        curve.keep_in(os.path.join(out, PARTIAL), kept)
    say(f"[compare] flat seed {seed}: {its - done} iterations -> {out}")
    m = train_stage("flat", out, device=device, overrides={**overrides, "eval_every": 0}, seed=seed,
                    iterations=its - done, curve=curve, force=not done, resume=bool(done))
    return {"points": curve.points, "rewards": curve.rewards, "final_success_rate": m["success_rate"],
            "env_steps": m["env_steps"], "train_wall_s": m["train_wall_s"],
            "total_wall_s": m["total_wall_s"],  # every session of the run
            **({"resumed_from_iteration": done} if done else {})}


def _run_a3c(out: str, cfg: CompareConfig, seed: int, device: str, say) -> dict:
    from ..curves import Curve
    from ..train.a3c import A3CConfig
    from ..train.driver import train_a3c_stage
    from ..train.presets import load_preset
    from ..validate import from_dict

    a3c = {**load_preset("a3c")["a3c"], **(QUICK_A3C["a3c"] if cfg.quick else {})}
    ac = from_dict(A3CConfig, {**a3c, "total_env_steps": cfg.budget}, "A3CConfig")
    # A worker starts a rollout while the shared count is below total_env_steps and adds its steps after it, so
    # all workers together can pass the total by workers x one rollout: stop that much early to stay within.
    chunk = ac.worlds_per_worker * ac.n_steps
    cap = cfg.budget - ac.workers * chunk + 1
    if cap < chunk:
        raise ConfigError(f"--budget: {cfg.budget} steps leave no room for A3C's {ac.workers} workers x one rollout "
                          f"({chunk} steps each), allowed: a larger --budget")
    overrides = {**(QUICK_A3C if cfg.quick else {}), "a3c": {**a3c, "total_env_steps": cap}, **_spec_overrides(cfg)}
    curve = Curve(cfg.eval_every, cfg.eval_episodes, phase="A3C")
    say(f"[compare] a3c seed {seed}: {cfg.budget} steps -> {out}")
    # A3C's workers share CPU tensors (Hogwild): it runs on the CPU whatever --device the PPO methods use.
    m = train_a3c_stage(out, device="cpu", overrides=overrides, seed=seed, curve=curve, force=True)
    return {"points": curve.points, "rewards": curve.rewards, "final_success_rate": m["success_rate"],
            "env_steps": m["env_steps"], "train_wall_s": m["train_wall_s"]}


def _run_ik(out: str, cfg: CompareConfig, seed: int, device: str, say) -> dict:
    """The textbook ceiling: resolved-rate damped-least-squares IK of the whole chain (controllers.ResolvedRateIK)
    on the held-out goals, every control step, through the same joint-target path; no learning, so one point at
    0 env steps (its seed does not change it: the controller is deterministic)."""
    from ..controllers import IKConfig, ResolvedRateIK
    from ..envs import FlatEnv, ReachConfig
    from ..evaluate import HELD_OUT_SEED, run_episodes
    from ..train.presets import load_preset

    spec = snake_of(cfg)
    # The flat baseline's task (its episode, success rule), as its held-out evaluation runs it, with targets.
    task = dataclasses.replace(ReachConfig.from_dict(load_preset("flat")["reach"]).held_out(), action_mode="absolute")
    ik = IKConfig()
    say(f"[compare] ik seed {seed}: {cfg.eval_episodes} held-out goals on {spec.n} folds -> {out}")
    env = FlatEnv(spec, task, num_envs=cfg.eval_episodes, device=device, seed=HELD_OUT_SEED)
    t0 = time.time()
    r = run_episodes(env, ResolvedRateIK(env, ik).act)
    point = {"env_steps": 0, "success_rate": r["success_rate"], "mean_final_distance_m": r["mean_final_distance_m"],
             "train_wall_s": 0.0, "phase": "ik"}
    return {"points": [point], "rewards": [], "final_success_rate": r["success_rate"], "env_steps": 0,
            "median_final_distance_m": r["median_final_distance_m"], "ik": ik.to_dict(),
            "train_wall_s": 0.0, "eval_wall_s": round(time.time() - t0, 1)}


def _skrl_runner(method: str):
    """A compare runner of an skrl method on the flat task under the budget, with the flat preset's settings:
    skrl_ppo (train/skrl_ppo.py), mappo / ippo (train/skrl_mappo.py: one shared-parameter agent per fold)."""
    label = {"skrl_ppo": "skrl PPO", "mappo": "skrl MAPPO", "ippo": "skrl IPPO"}[method]

    def run(out: str, cfg: CompareConfig, seed: int, device: str, say) -> dict:
        try:
            import skrl  # noqa: F401  (the ecosystem extra)

            from ..curves import Curve
            from ..train.skrl_mappo import train_skrl_mappo
            from ..train.skrl_ppo import train_skrl_ppo
        except ImportError:
            raise ConfigError(f"--methods {method}: needs skrl and gymnasium, allowed: pip install -e "
                              "'.[ecosystem]'") from None
        from ..train.presets import load_preset

        overrides = _local_overrides(cfg)
        preset = load_preset("flat")
        num_envs = overrides.get("num_envs", preset["num_envs"])
        per = num_envs * preset["runner"]["num_steps_per_env"]
        its = iterations_within(cfg.budget, per, label)
        curve = Curve(cfg.eval_every, cfg.eval_episodes, phase=label)
        say(f"[compare] {method} seed {seed}: {its} updates of {num_envs} worlds -> {out}")
        common = {"num_envs": num_envs, "env_steps": its * per, "seed": seed, "device": device,
                  "spec": {"n": cfg.folds}, "eval_episodes": cfg.eval_episodes, "quiet": True, "curve": curve}
        if method == "skrl_ppo":
            m = train_skrl_ppo("flat", out, **common)
        else:
            m = train_skrl_mappo(out, algorithm=method, **common)
        return {"points": curve.points, "rewards": curve.rewards, "final_success_rate": m["success_rate"],
                "env_steps": m["env_steps"], "train_wall_s": m["train_wall_s"]}

    return run


def _runner_of(stage: Stage):
    """How a method is run, from its last stage's entry: over a frozen local policy (layers 1 and 2), one PPO
    stage, or A3C."""
    if stage.needs_local:
        return _run_reuse
    return _run_flat if stage.trainer == "ppo" else _run_a3c


#: Method name -> ``runner(out, cfg, seed, device, say) -> curve dict``; reuse_pretrained is the reuse method's
#: layer 2 alone (its stage is the same as reuse's last one). The RESUMABLE ones also take ``meta=`` (run_one's
#: settings of the run) and continue a killed run from its last checkpoint.
RESUMABLE = ("flat",)
RUNNERS = {**{e.compare_method: _runner_of(e) for e in STAGES.values() if e.compare_method},
           "reuse_pretrained": _run_reuse_pretrained, "ik": _run_ik,
           **{m: _skrl_runner(m) for m in ("skrl_ppo", "mappo", "ippo")}}
