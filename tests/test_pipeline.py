"""`modsnake pipeline --quick`: layer 1 -> layer 2 -> held-out eval -> USD rollout, end to end."""

import json
import os

import pytest

from modsnake_warp.cli import main


def test_pipeline_quick_end_to_end(tmp_path, capsys):
    out = str(tmp_path / "p")
    assert main(["pipeline", "--quick", "--out", out, "--folds", "3"]) == 0
    text = capsys.readouterr().out
    assert "[pipeline] final held-out success rate" in text
    assert f"USD rollout of the trained policy: {out}/rollout.usda" in text or "rollout.usda" in text
    for f in ("local/policy.pt", "global/policy.pt", "global/local/policy.pt", "global/metrics.json", "rollout.usda"):
        assert os.path.isfile(os.path.join(out, f)), f
    with open(os.path.join(out, "global", "spec.json")) as f:
        assert json.load(f)["n"] == 3  # --folds reaches layer 2
    with open(os.path.join(out, "local", "spec.json")) as f:
        assert json.load(f)["n"] == 1  # layer 1 is always one fold
    with open(os.path.join(out, "local", "config.json")) as f:
        # ... kept by a stack of at least the local preset's 8 folds (the one fold for every n), or of the snake's
        assert json.load(f)["preset"]["stack_validation"] == 8


def test_pipeline_folds_must_be_positive(capsys):
    with pytest.raises(SystemExit):
        main(["pipeline", "--quick", "--folds", "0"])
    assert "--folds" in capsys.readouterr().err
