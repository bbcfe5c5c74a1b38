"""``modsnake render``: a rollout as an animation (GIF or MP4), drawn headless on the CPU.

What a frame shows, per environment (one panel each): the snake's links as a 3D polyline coloured per fold with
the USD export's colours (:func:`modsnake_warp.usd.asset.fold_color`), its joints as dots, the goal as a red
star and, for layer 2 (a global policy), each fold's current sub-goal as a cross in its fold's colour, with the
fading track of where that sub-goal has been. The title gives the time and the last tip's distance to the goal.

Drawing: matplotlib (``mpl_toolkits.mplot3d``, Agg backend): already a dependency, needs no display or GPU, and
its 3D axes are enough for a polyline arm. Encoding: GIF with Pillow (matplotlib depends on it, so nothing new
to install); MP4 with ``imageio-ffmpeg`` (it ships its own ffmpeg binary, ~70 MB, so it is an optional extra:
``pip install 'modsnake-warp[mp4]'``). Recording steps the env once per control step, as the USD export does.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import TYPE_CHECKING, cast

import numpy as np

from .runtime import seed_int
from .spec import SnakeSpec
from .validate import ConfigError, out_file

if TYPE_CHECKING:
    from mpl_toolkits.mplot3d import Axes3D

#: Extensions ``render`` writes.
RENDER_EXTENSIONS = (".gif", ".mp4")
GOAL_COLOR = (0.90, 0.10, 0.10)
#: Most frames of one animation (two minutes at the default rate): a typo in --seconds fails at once.
MAX_FRAMES = 3000
DEFAULT_FPS = 25  # frames per second of the animation (every second control step at 50 Hz) [1/s]


@dataclass
class RenderRecording:
    """What a frame is drawn from (T frames, E envs, D links, n folds), positions in each env's world [m]."""

    points: np.ndarray  # [T, E, D + 1, 3]: joint positions (link origins) and the last tip
    goals: np.ndarray  # [T, E, 3]
    subgoals: np.ndarray | None  # [T, E, n, 3] each fold's sub-goal in world (layer 2 only)
    spec: SnakeSpec  # the simulated snake
    stage: str
    dt: float  # time between frames [s]


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v [..., 3] by unit quaternions q [..., 4] (x, y, z, w)."""
    u, w = q[..., :3], q[..., 3:4]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def check_render_out(out: str) -> str:
    """Refuse an output path with another extension or outside an existing, writable folder (before anything is
    simulated); MP4 also needs imageio-ffmpeg. Returns the absolute path."""
    path = out_file("--out", out, RENDER_EXTENSIONS)
    ext = os.path.splitext(path)[1].lower()
    if ext == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401  # pyright: ignore[reportMissingImports]  (optional extra mp4)
        except ImportError:
            raise ConfigError("--out: .mp4 needs the package imageio-ffmpeg (pip install 'modsnake-warp[mp4]'), "
                              "allowed without it: .gif") from None
    return path


def record_render(env, act, steps: int, every: int = 1, stage: str = "") -> RenderRecording:
    """Run ``env`` with ``act(obs)`` for ``steps`` control steps; keep every ``every``-th control step (and the
    start) as a frame. Frames are taken by a post-step callback of ``env.sim`` (as
    :func:`modsnake_warp.usd.cli.record_rollout` does), so layer 2's decimated steps are drawn at the control rate."""
    import torch

    sim = env.sim
    spec = env.spec
    points, goals, subgoals = [], [], []
    count = [0]
    has_sub = hasattr(env, "subgoal")

    def grab():
        body = sim.body_q.detach().cpu().numpy().astype(np.float64)  # [E, D, 7]
        tip = sim.fold_tip[:, -1, :3].detach().cpu().numpy().astype(np.float64)
        points.append(np.concatenate([body[:, :, :3], tip[:, None, :]], axis=1))
        goals.append(env.goal_world().detach().cpu().numpy().astype(np.float64))
        if has_sub:
            base = sim.fold_base.detach().cpu().numpy().astype(np.float64)  # [E, n, 7]
            sub = env.subgoal.detach().cpu().numpy().astype(np.float64)  # [E, n, 3] in each fold's base frame
            subgoals.append(base[..., :3] + _rotate(base[..., 3:], sub))

    def on_step(_sim=None):
        count[0] += 1
        if count[0] % every == 0 and count[0] <= steps:
            grab()

    remove = sim.add_post_step(on_step)
    try:
        with torch.inference_mode():
            obs = env.get_observations()
            grab()
            while count[0] < steps:
                obs, _, _, _ = env.step(act(obs))
    finally:
        remove()
    return RenderRecording(points=np.stack(points), goals=np.stack(goals),
                           subgoals=np.stack(subgoals) if has_sub else None, spec=spec, stage=stage,
                           dt=every / spec.control_hz)


def draw_frames(rec: RenderRecording, size_px: int = 360, trail: int = 12):
    """Yield every frame of ``rec`` as an RGB array [H, W, 3] uint8 (one panel per env, side by side)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .usd.asset import fold_color

    spec = rec.spec
    T, E = rec.points.shape[:2]
    n, k = spec.n, spec.k
    reach = spec.dof * spec.link_length
    dpi = 100
    fig = Figure(figsize=(E * size_px / dpi, size_px / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    axes = [cast("Axes3D", fig.add_subplot(1, E, e + 1, projection="3d")) for e in range(E)]
    fig.subplots_adjust(left=0.0, right=1.0, bottom=0.02, top=0.86, wspace=0.0)
    legend = "goal: red star, sub-goal of each fold: x in its colour" if rec.subgoals is not None else "goal: red star"
    fig.text(0.5, 0.01, legend, ha="center", fontsize=7)
    for t in range(T):
        for e, ax in enumerate(axes):
            ax.cla()
            mount = rec.points[0, e, 0]
            # Goals lie within reach of the mount; the arm starts upright, so below the mount needs less room.
            for axis, c, lo, hi in zip("xyz", mount, (-0.75, -0.75, -0.35), (0.75, 0.75, 1.0)):
                getattr(ax, f"set_{axis}lim")(c + lo * reach, c + hi * reach)
                getattr(ax, f"set_{axis}ticklabels")([])
            ax.set_box_aspect((1.5, 1.5, 1.35))
            ax.view_init(elev=20.0, azim=-60.0)
            pts = rec.points[t, e]
            for i in range(n):
                seg = pts[i * k: (i + 1) * k + 1]
                color = fold_color(i)
                ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], color=color, linewidth=3.0)
                ax.scatter(seg[:-1, 0], seg[:-1, 1], seg[:-1, 2], color=color, s=10, depthshade=False)
                if rec.subgoals is not None:
                    track = rec.subgoals[max(0, t - trail): t + 1, e, i]
                    ax.plot(track[:, 0], track[:, 1], track[:, 2], color=color, linewidth=1.0, alpha=0.5)
                    sg = rec.subgoals[t, e, i]
                    ax.scatter([sg[0]], [sg[1]], [sg[2]], color=color, marker="x", s=60, depthshade=False)
            g = rec.goals[t, e]
            ax.scatter([g[0]], [g[1]], [g[2]], color=GOAL_COLOR, marker="*", s=120, depthshade=False)
            ax.scatter([mount[0]], [mount[1]], [mount[2]], color="black", marker="s", s=30, depthshade=False)
            dist = float(np.linalg.norm(pts[-1] - g))
            ax.set_title(f"{rec.stage} {n}x{k}   t = {t * rec.dt:4.2f} s\ntip to goal {100 * dist:4.1f} cm", fontsize=9)
        canvas.draw()
        yield np.asarray(canvas.buffer_rgba())[..., :3].copy()


def write_animation(frames, out: str, fps: int) -> int:
    """Encode RGB frames to ``out`` (.gif with Pillow, .mp4 with imageio-ffmpeg) via a temp file and a rename;
    returns the number of frames written."""
    ext = os.path.splitext(out)[1].lower()
    tmp = f"{out}.tmp{ext}"
    count = 0
    try:
        if ext == ".gif":
            from PIL import Image

            images = [Image.fromarray(f) for f in frames]
            count = len(images)
            # An adaptive palette per frame and no frame merging: every frame is kept (the count is checkable).
            images[0].save(tmp, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0,
                           optimize=False, disposal=1)
        else:
            import imageio_ffmpeg  # pyright: ignore[reportMissingImports]  (optional extra mp4)

            writer = None
            for f in frames:
                if writer is None:
                    h, w = f.shape[:2]
                    writer = imageio_ffmpeg.write_frames(tmp, (w, h), fps=fps, codec="libx264", pix_fmt_out="yuv420p",
                                                         macro_block_size=8, quality=7)
                    writer.send(None)
                writer.send(np.ascontiguousarray(f))
                count += 1
            if writer is not None:
                writer.close()
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return count


def render_rollout(policy_dir: str | None, out: str, *, envs: int = 1, seconds: float | None = None,
                   device: str = "cpu", seed: int | None = None, stage: str | None = None, folds: int | None = None,
                   joints: int | None = None, fps: int = DEFAULT_FPS, size_px: int = 360) -> dict:
    """Roll out a policy directory (or random actions for None) and write it to ``out`` (.gif / .mp4).

    ``seconds`` defaults to one episode of the task. Every argument is checked (ConfigError naming the flag)
    before anything is simulated. Returns ``{"path", "frames", "fps", "stage", "n", "k", "bytes"}``.
    """
    from .runtime import setup_runtime
    from .usd.cli import build_rollout_env, rollout_steps

    path = check_render_out(out)
    for flag, value, low in (("--fps", fps, 1), ("--size", size_px, 64)):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise ConfigError(f"{flag}: got {value!r}, allowed: an integer >= {low}")
    if isinstance(envs, int) and not isinstance(envs, bool) and envs > 4:
        raise ConfigError(f"--envs: got {envs}, allowed: 1..4 (one panel each)")
    device = setup_runtime(device)
    env, act, stage, seed = build_rollout_env(policy_dir, envs, device, seed, stage=stage, folds=folds, joints=joints)
    hz = env.spec.control_hz
    if seconds is None:
        seconds = env.max_episode_length * getattr(env, "control_steps_per_step", 1) / hz
    steps = rollout_steps(seconds, hz)
    every = max(1, round(hz / fps))
    if steps // every + 1 > MAX_FRAMES:
        raise ConfigError(f"--seconds: got {seconds!r}, {steps // every + 1} frames at {hz / every:g} fps, allowed: "
                          f"at most {MAX_FRAMES} frames (about {MAX_FRAMES * every / hz:.0f} s)")
    rec = record_render(env, act, steps, every, stage)
    frames = write_animation(draw_frames(rec, size_px), path, max(1, round(hz / every)))
    return {"path": path, "frames": frames, "fps": max(1, round(hz / every)), "stage": stage, "n": rec.spec.n,
            "k": rec.spec.k, "bytes": os.path.getsize(path), "seconds": float(seconds)}


def cmd_render(args) -> int:
    """``modsnake render``: roll out and write the animation."""
    res = render_rollout(None if args.random else args.policy, args.out, envs=args.envs, seconds=args.seconds,
                         device=args.device, seed=args.seed, stage=args.stage, folds=args.folds, joints=args.joints,
                         fps=args.fps, size_px=args.size)
    what = "random actions" if args.random else f"policy {args.policy}"
    print(f"[render] wrote {res['path']}: {res['frames']} frames at {res['fps']} fps, {res['stage']} "
          f"{res['n']}x{res['k']}, {what}, {res['bytes'] / 1e3:.0f} kB", flush=True)
    return 0


def add_render_command(subparsers) -> None:
    """Register ``render`` on the ``modsnake`` parser's subparsers."""
    r = subparsers.add_parser("render", help="roll a policy (or random actions) out and draw it as a GIF or MP4 "
                                             "(headless, CPU)",
                              description="Roll a policy (or random actions) out and draw it as a GIF or MP4: "
                                          "headless, CPU drawing, one panel per env.")
    src = r.add_mutually_exclusive_group(required=True)
    src.add_argument("--policy", help="a directory written by 'modsnake train'")
    src.add_argument("--random", action="store_true", help="random actions instead of a policy")
    r.add_argument("--out", required=True, help="output file: .gif (Pillow) or .mp4 (needs imageio-ffmpeg)")
    r.add_argument("--envs", type=int, default=1, help="environments, one panel each (default 1, at most 4)")
    r.add_argument("--seconds", type=float, default=None, help="rollout length [s] (default: one episode)")
    r.add_argument("--fps", type=int, default=DEFAULT_FPS, help=f"frames per second (default {DEFAULT_FPS})")
    r.add_argument("--size", type=int, default=360, help="panel size [px] (default 360)")
    r.add_argument("--device", default="cpu", help="cpu or cuda:N for the rollout (default cpu; drawing is CPU)")
    r.add_argument("--seed", type=seed_int("--seed"), default=None, help="goal stream seed (default: the held-out seed of eval)")
    r.add_argument("--stage", default=None, help="env to roll out (default: the policy's stage; for --random "
                                                 "local, or flat with --folds > 1)")
    r.add_argument("--folds", type=int, default=None, help="folds n (default: the policy's, 1 for --random)")
    r.add_argument("--joints", type=int, default=None, help="joints per fold k (default: the policy's, 6 for --random)")
    r.set_defaults(func=cmd_render)
