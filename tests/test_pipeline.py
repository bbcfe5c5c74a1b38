"""`modsnake pipeline --quick`: layer 1 -> layer 2 -> held-out eval -> USD rollout, end to end."""

import os

from modsnake_warp.cli import main


def test_pipeline_quick_end_to_end(tmp_path, capsys):
    out = str(tmp_path / "p")
    assert main(["pipeline", "--quick", "--out", out]) == 0
    text = capsys.readouterr().out
    assert "[pipeline] final held-out success rate" in text
    assert f"USD rollout of the trained policy: {out}/rollout.usda" in text or "rollout.usda" in text
    for f in ("local/policy.pt", "global/policy.pt", "global/local/policy.pt", "global/metrics.json", "rollout.usda"):
        assert os.path.isfile(os.path.join(out, f)), f
