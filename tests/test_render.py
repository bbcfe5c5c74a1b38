"""`modsnake render`: a rollout drawn headless as GIF / MP4; frames counted, folds in their USD colours,
sub-goals mapped to world like the fold frames."""

import os
import re

import numpy as np
import pytest
import torch
from PIL import Image
from reference import transform7_to_matrix

from modsnake_warp import SnakeSpec
from modsnake_warp.envs import ReachConfig
from modsnake_warp.render import _rotate, render_rollout
from modsnake_warp.usd.asset import fold_color
from modsnake_warp.validate import ConfigError


def gif_frames(path):
    im = Image.open(path)
    frames = []
    for i in range(getattr(im, "n_frames", 1)):
        im.seek(i)
        frames.append(np.asarray(im.convert("RGB")))
    return frames


def has_color(frame, rgb, tol=12):
    want = np.round(255 * np.asarray(rgb)).astype(int)
    return bool((np.abs(frame.astype(int) - want).max(axis=-1) <= tol).any())


def test_render_random_local_gif(tmp_path):
    out = str(tmp_path / "r.gif")
    res = render_rollout(None, out, seconds=0.4, fps=25, size_px=160)
    # 0.4 s at 50 Hz = 20 control steps, every 2nd one drawn, plus the start.
    assert res["frames"] == 11 and res["stage"] == "local" and (res["n"], res["k"]) == (1, 6)
    frames = gif_frames(out)
    assert len(frames) == 11 and frames[0].shape == (160, 160, 3)
    assert 5_000 < os.path.getsize(out) == res["bytes"] < 2_000_000
    assert any(not np.array_equal(frames[0], f) for f in frames[1:]), "the arm must move"
    assert has_color(frames[-1], fold_color(0)) and not has_color(frames[-1], fold_color(1))
    assert sorted(os.listdir(tmp_path)) == ["r.gif"]


def test_render_global_policy_draws_every_fold_and_its_subgoal(tmp_path):
    from test_usd import _policy_dir

    pol = _policy_dir(tmp_path / "pol", SnakeSpec(), ReachConfig(episode_s=0.2), "global")
    out = str(tmp_path / "g.gif")
    res = render_rollout(pol, out, envs=2, fps=50, size_px=160)  # default: one episode (2 folds: 0.4 s = 20 steps)
    assert res["frames"] == 21 and res["stage"] == "global" and res["n"] == 2
    frames = gif_frames(out)
    assert len(frames) == 21 and frames[0].shape == (160, 320, 3)
    assert has_color(frames[5], fold_color(0)) and has_color(frames[5], fold_color(1))


def test_subgoal_to_world_matches_the_transform_matrix():
    gen = np.random.default_rng(0)
    q = gen.normal(size=(5, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    p, v = gen.normal(size=(5, 3)), gen.normal(size=(5, 3))
    got = p + _rotate(q, v)
    for i in range(5):
        M = transform7_to_matrix(np.concatenate([p[i], q[i]]))
        np.testing.assert_allclose(got[i], (M @ np.append(v[i], 1.0))[:3], atol=1e-12)


def test_render_mp4(tmp_path):
    ffmpeg = pytest.importorskip("imageio_ffmpeg")
    out = str(tmp_path / "r.mp4")
    res = render_rollout(None, out, seconds=0.2, fps=25, size_px=128)
    assert res["frames"] == 6 and os.path.getsize(out) > 1_000
    assert ffmpeg.count_frames_and_secs(out)[0] == 6


def test_render_bad_input_is_one_line_and_writes_nothing(tmp_path):
    lit = re.escape
    for kw, pattern in [
        ({"out": str(tmp_path / "x.png")}, lit("--out: extension '.png'")),
        ({"out": str(tmp_path / "no" / "x.gif")}, "--out: folder .* does not exist"),
        ({"out": str(tmp_path / "x.gif"), "fps": 0}, lit("--fps: got 0")),
        ({"out": str(tmp_path / "x.gif"), "envs": 9}, lit("--envs: got 9, allowed: 1..4")),
        ({"out": str(tmp_path / "x.gif"), "stage": "local", "folds": 3}, lit("--folds: got 3 for the local stage")),
    ]:
        with pytest.raises(ConfigError, match=pattern) as err:
            render_rollout(None, **kw)
        assert "\n" not in str(err.value)
    assert os.listdir(tmp_path) == []


def test_random_rollout_with_folds_simulates_them():
    from modsnake_warp.usd.cli import run_rollout

    rec = run_rollout(None, 1, 0.1, folds=3)
    assert rec.spec.n == 3 and rec.stage == "flat" and rec.link_poses.shape[2] == 18
    assert torch.isfinite(torch.as_tensor(rec.link_poses)).all()
