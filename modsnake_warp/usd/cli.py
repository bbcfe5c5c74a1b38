"""``modsnake export-asset`` and ``modsnake export-usd``: the USD asset, and rollouts of a policy as USD.

:func:`record_rollout` steps an environment and records arrays; :mod:`.rollout` turns them into a stage.
Which environment a policy runs in comes from its stage's entry in :data:`~modsnake_warp.envs.stages.STAGES`:
a new stage plugs in there.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..envs.stages import STAGES
from ..runtime import seed_int, setup_runtime
from ..spec import SnakeSpec
from ..validate import MAX_SEED, ConfigError, int_in_range

#: Defaults of ``modsnake export-usd`` (also used by ``modsnake pipeline``).
DEFAULT_ENVS = 4
DEFAULT_SECONDS = 4.0
#: Upper bounds of a rollout, so a typo fails at once instead of running for hours: the rollout length [s], the
#: envs side by side, and the link poses recorded (envs x links x control steps; measured 2026-12-17 on this
#: 2-core CPU: 192k poses took 8 s and 31 MB of USDA, so the bound is about 80 s and 320 MB).
MAX_SECONDS = 3600.0
MAX_ENVS = 4096
MAX_POSES = 2_000_000


def stage_env(spec, pol, num_envs: int, device: str, seed: int, *, stage: str):
    """The env a rollout of ``stage`` steps: a policy directory's own (as ``modsnake eval`` builds it, the frozen
    local policy of layer 2 from ``DIR/local``), or, for random actions (``pol`` None), the stage's default task
    where :attr:`~modsnake_warp.envs.stages.Stage.random_rollout` allows it."""
    from ..envs.stages import build_env, get_stage, policy_env

    entry = get_stage(stage)
    if pol is not None:
        return policy_env(pol, spec, num_envs, device, seed, n_flag=None if entry.fold_only else "--folds")
    if not entry.random_rollout:
        randoms = [name for name, e in STAGES.items() if e.random_rollout]
        raise ConfigError(f"--stage: '{stage}' needs --policy (a trained {stage} policy directory); "
                          f"allowed with --random: {randoms}")
    return build_env(stage, spec, {"reach": {}}, num_envs, device, seed)


#: The stages a rollout can be exported of (from the stage table). Their envs offer ``get_observations()``
#: (a TensorDict with group "policy"), ``step(actions)``, ``num_envs``, ``num_actions``, ``spec`` (the simulated
#: snake), ``sim`` (a :class:`~modsnake_warp.sim.Sim`, recorded through its post-step callbacks) and
#: ``goal_world()`` [E, 3].
ROLLOUT_ENVS: tuple[str, ...] = tuple(name for name, e in STAGES.items() if e.rollout)


@dataclass
class Recording:
    """A recorded rollout: what :func:`modsnake_warp.usd.rollout.write_rollout` takes."""

    link_poses: np.ndarray  # [T, E, D, 7] link frames in each env's world (T = steps + 1; t = 0 before step 1)
    goals: np.ndarray  # [T, E, 3] goals in each env's world [m]
    spec: SnakeSpec  # the simulated snake (one fold for the local stage)
    control_hz: float  # [Hz]
    stage: str  # which env produced it ("local", ...)
    seed: int  # goal stream seed


def rollout_steps(seconds, control_hz: float) -> int:
    """Control steps in ``seconds`` at ``control_hz``; ConfigError naming --seconds unless at least one."""
    if isinstance(seconds, bool) or not isinstance(seconds, (int, float)) or not math.isfinite(seconds) or seconds <= 0:
        raise ConfigError(f"--seconds: got {seconds!r}, allowed: a number > 0 (at least one control step, "
                          f"{1.0 / control_hz:g} s)")
    if seconds > MAX_SECONDS:
        raise ConfigError(f"--seconds: got {seconds!r}, allowed: at most {MAX_SECONDS:g} s")
    steps = round(seconds * control_hz)
    if steps < 1:
        raise ConfigError(f"--seconds: got {seconds!r}, allowed: >= {1.0 / control_hz:g} s (one control step "
                          f"at {control_hz:g} Hz)")
    return steps


def _check_int(flag: str, value, low: int = 1) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ConfigError(f"{flag}: got {value!r}, allowed: an integer >= {low}")


def _check_envs(envs) -> None:
    _check_int("--envs", envs)
    if envs > MAX_ENVS:
        raise ConfigError(f"--envs: got {envs}, allowed: 1..{MAX_ENVS}")


def check_poses(envs: int, links: int, steps: int, control_hz: float) -> None:
    """ConfigError naming --seconds / --envs if a rollout would record more than :data:`MAX_POSES` link poses."""
    poses = envs * links * (steps + 1)
    if poses > MAX_POSES:
        most = MAX_POSES / (envs * links * control_hz)
        raise ConfigError(f"--seconds / --envs: {envs} envs x {links} links x {steps + 1} control steps = {poses} "
                          f"link poses, allowed: at most {MAX_POSES} (fewer envs, or about {most:.0f} s or less)")


def _size_changes(folds, joints) -> dict:
    """SnakeSpec changes from --folds / --joints (None = keep)."""
    for flag, value in (("--folds", folds), ("--joints", joints)):
        if value is not None:
            _check_int(flag, value)
    return {name: v for name, v in (("n", folds), ("k", joints)) if v is not None}


def record_rollout(env, act: Callable, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Run ``env`` with ``act(obs) -> actions`` for ``steps`` control steps; record link poses and goals.

    Returns ``(link_poses [steps+1, E, D, 7], goals [steps+1, E, 3])``: index 0 the state before the first
    control step, index t the state right after control step t. Frames are taken by a post-step callback of
    ``env.sim`` (:meth:`~modsnake_warp.sim.Sim.add_post_step`), so an env that runs several control steps per
    action (layer 2's decimation) is recorded at the control rate, and the last frame of an episode shows its
    final pose and goal (the env's reset comes after it).
    """
    import torch

    poses, goals = [], []

    def grab(sim=None):
        poses.append(env.sim.body_q.detach().clone().cpu().numpy())
        goals.append(env.goal_world().detach().clone().cpu().numpy())

    remove = env.sim.add_post_step(grab)
    try:
        with torch.inference_mode():
            obs = env.get_observations()
            grab()
            while len(poses) <= steps:
                obs, _, _, _ = env.step(act(obs))
    finally:
        remove()
    return np.stack(poses[: steps + 1]).astype(np.float64), np.stack(goals[: steps + 1]).astype(np.float64)


def _policy_act(pol, env):
    """The deterministic action function of a loaded policy; ConfigError if it does not fit ``env``."""
    import torch

    def act(obs):
        return pol.policy(obs["policy"])

    obs = env.get_observations()
    want = (env.num_envs, env.num_actions)
    try:
        with torch.inference_mode():
            out = act(obs)
    except Exception as e:  # TorchScript raises RuntimeError on a shape mismatch
        msg = str(e).strip().splitlines()[-1] if str(e).strip() else type(e).__name__
        raise ConfigError(
            f"--policy: {pol.path}/policy.pt does not take this env's observations [{env.num_envs}, "
            f"{obs['policy'].shape[-1]}] ({msg[:120]}); allowed: a policy trained for this spec"
        ) from None
    if tuple(out.shape) != want:
        raise ConfigError(
            f"--policy: {pol.path}/policy.pt returns actions of shape {tuple(out.shape)}, allowed: {want} "
            f"(the env's action size)"
        )
    return act


def _random_act(env, seed: int):
    import torch

    gen = torch.Generator(device=env.device).manual_seed(int(seed))
    clip = env.cfg.action_clip if hasattr(env, "cfg") else 1.0

    def act(obs):
        return (torch.rand(env.num_envs, env.num_actions, generator=gen, device=env.device) * 2.0 - 1.0) * clip

    return act


def build_rollout_env(policy_dir: str | None, envs: int, device: str = "cpu", seed: int | None = None, *,
                      stage: str | None = None, folds: int | None = None, joints: int | None = None):
    """The env and action function of a rollout: ``(env, act, stage, seed)``; see :func:`run_rollout`.

    With ``policy_dir`` None (random actions) the stage defaults to "local" (one grounded fold) unless
    ``folds`` > 1 asks for more folds: then "flat" (random joint targets on the whole n-fold snake). A
    fold-only stage with ``folds`` > 1 is refused instead of silently simulating one fold."""
    from ..evaluate import HELD_OUT_SEED

    _check_envs(envs)
    seed = HELD_OUT_SEED if seed is None else seed
    int_in_range("--seed", seed, 0, MAX_SEED)
    changes = _size_changes(folds, joints)
    pol = None
    if policy_dir is not None:
        from ..policy_io import load_policy_dir

        pol = load_policy_dir(policy_dir, device)
        if stage is not None and stage != pol.stage:
            raise ConfigError(f"--stage: got {stage!r} but {policy_dir} is a {pol.stage!r} policy; allowed: "
                              f"{pol.stage!r} (or leave --stage out)")
        stage = pol.stage
        spec = pol.spec.replace(**changes)
        pol.check_fold_matches(spec)
    else:
        stage = stage or ("flat" if (folds or 1) > 1 else "local")
        spec = SnakeSpec(**changes)
    if stage not in ROLLOUT_ENVS:
        what = f"{policy_dir} is a {stage!r} policy" if pol is not None else f"--stage: got {stage!r}"
        raise ConfigError(f"{what}, which has no rollout export yet; allowed stages: {sorted(ROLLOUT_ENVS)}")
    if STAGES[stage].fold_only and (folds or 1) > 1:
        raise ConfigError(f"--folds: got {folds} for the {stage} stage, allowed: 1 (one grounded fold; "
                          "--stage flat for random actions on an n-fold snake)")
    env = stage_env(spec, pol, envs, device, seed, stage=stage)
    act = _policy_act(pol, env) if pol is not None else _random_act(env, seed)
    return env, act, stage, seed


def run_rollout(policy_dir: str | None, envs: int, seconds: float, device: str = "cpu", seed: int | None = None,
                *, stage: str | None = None, folds: int | None = None, joints: int | None = None) -> Recording:
    """Roll out the policy in ``policy_dir`` (or random actions when None) and record it.

    ``envs`` environments for ``seconds`` (``seconds * control_hz`` control steps), goals from ``seed``
    (default: the held-out seed of ``modsnake eval``). With a policy the snake is the policy's own spec,
    with ``folds`` / ``joints`` replacing n / k when given (refused if the folds then differ from training);
    for random actions it is the default spec with those replacements, in ``stage`` (default "local", or
    "flat" when ``folds`` > 1).
    """
    _check_envs(envs)
    rollout_steps(seconds, SnakeSpec(**_size_changes(folds, joints)).control_hz)  # bad --seconds: before building
    env, act, stage, seed = build_rollout_env(policy_dir, envs, device, seed, stage=stage, folds=folds, joints=joints)
    steps = rollout_steps(seconds, env.spec.control_hz)
    check_poses(envs, env.spec.dof, steps, env.spec.control_hz)
    poses, goals = record_rollout(env, act, steps)
    return Recording(link_poses=poses, goals=goals, spec=env.spec, control_hz=env.spec.control_hz, stage=stage,
                     seed=seed)


def export_policy_rollout(policy_dir_or_None: str | None, envs: int, seconds: float, out: str, device: str = "cpu",
                          seed: int | None = None, *, stage: str | None = None, folds: int | None = None,
                          joints: int | None = None, spacing: float | None = None) -> str:
    """Roll out a policy directory (or random actions for None) and write the rollout to ``out`` as USD.

    Every argument is checked (ConfigError naming the flag) before anything is simulated, and the file is
    written to a temp file and renamed, so a failure leaves nothing behind. Returns the absolute path written.
    See :func:`run_rollout` for the rollout and :func:`modsnake_warp.usd.rollout.build_rollout_stage` for
    the stage.
    """
    from . import check_out_path
    from .rollout import write_rollout

    check_out_path("--out", out)  # fail before minutes of simulation, not after
    _check_envs(envs)
    if spacing is not None and (isinstance(spacing, bool) or not isinstance(spacing, (int, float))
                                or not math.isfinite(spacing) or spacing < 0):
        raise ConfigError(f"--spacing: got {spacing!r}, allowed: a number >= 0 [m]")
    device = setup_runtime(device)
    rec = run_rollout(policy_dir_or_None, envs, seconds, device, seed, stage=stage, folds=folds, joints=joints)
    meta = {"policy": os.path.abspath(policy_dir_or_None) if policy_dir_or_None else None,
            "actions": "policy (deterministic)" if policy_dir_or_None else "random",
            "stage": rec.stage, "seed": rec.seed, "seconds": float(seconds), "device": device}
    return write_rollout(out, rec.link_poses, rec.goals, rec.spec, rec.control_hz, spacing=spacing, metadata=meta)


# ---------------------------------------------------------------------------------------------- commands
def cmd_export_asset(args) -> int:
    """``modsnake export-asset``: write the UsdPhysics asset of an n x k snake."""
    from .asset import write_asset

    spec = SnakeSpec(**_size_changes(args.folds, args.joints))
    path = write_asset(spec, args.out)
    print(f"[export-asset] wrote {path}: {spec.n} folds x {spec.k} joints, {spec.dof} capsule links", flush=True)
    return 0


def cmd_export_usd(args) -> int:
    """``modsnake export-usd``: roll a policy (or random actions) out and write the stage."""
    path = export_policy_rollout(None if args.random else args.policy, args.envs, args.seconds, args.out,
                                 args.device, args.seed, stage=args.stage, folds=args.folds, joints=args.joints,
                                 spacing=args.spacing)
    what = "random actions" if args.random else f"policy {args.policy}"
    print(f"[export-usd] wrote {path}: {args.envs} envs x {args.seconds:g} s of {what}", flush=True)
    return 0


def add_usd_commands(subparsers) -> None:
    """Register ``export-asset`` and ``export-usd`` on the ``modsnake`` parser's subparsers."""
    ea = subparsers.add_parser("export-asset", help="write the snake as a USD physics asset (UsdPhysics articulation)",
                               description="Write an n x k snake as a USD physics asset (UsdPhysics articulation "
                                           "with its joints, limits and drives).")
    ea.add_argument("--folds", type=int, default=2, help="folds n (default 2)")
    ea.add_argument("--joints", type=int, default=6, help="revolute joints per fold k (default 6)")
    ea.add_argument("--out", required=True, help="output file: .usda (text), .usdc or .usd (binary)")
    ea.set_defaults(func=cmd_export_asset)

    ex = subparsers.add_parser("export-usd", help="roll a policy out and write a time-sampled USD stage",
                               description="Roll a policy (or random actions) out and write a time-sampled USD stage "
                                           "(link transforms, goal markers), envs side by side.")
    src = ex.add_mutually_exclusive_group(required=True)
    src.add_argument("--policy", help="a directory written by 'modsnake train'")
    src.add_argument("--random", action="store_true", help="random actions instead of a policy")
    ex.add_argument("--envs", type=int, default=DEFAULT_ENVS, help=f"environments side by side (default {DEFAULT_ENVS})")
    ex.add_argument("--seconds", type=float, default=DEFAULT_SECONDS,
                    help=f"rollout length [s] (default {DEFAULT_SECONDS:g}); one time code per control step")
    ex.add_argument("--out", required=True, help="output file: .usda (text), .usdc or .usd (binary)")
    ex.add_argument("--device", default="cpu", help="cpu or cuda:N (default cpu)")
    ex.add_argument("--seed", type=seed_int("--seed"), default=None, help="goal stream seed (default: the held-out seed of eval)")
    ex.add_argument("--stage", default=None, help=f"env to roll out, one of {sorted(ROLLOUT_ENVS)} "
                    "(default: the policy's stage; for --random local, or flat with --folds > 1)")
    ex.add_argument("--folds", type=int, default=None, help="folds n (default: the policy's; for --random 1, one grounded fold; more roll out --stage flat)")
    ex.add_argument("--joints", type=int, default=None, help="joints per fold k (default: the policy's, 6 for --random)")
    ex.add_argument("--spacing", type=float, default=None, help="distance between envs along x [m] (default: 2 reaches + 0.3)")
    ex.set_defaults(func=cmd_export_usd)


__all__ = ["ROLLOUT_ENVS", "Recording", "add_usd_commands", "build_rollout_env", "export_policy_rollout",
           "record_rollout", "run_rollout"]
