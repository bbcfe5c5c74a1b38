"""Which goal stream a benchmark script evaluates on: design studies (zero-theta anchors, theta ablation,
curricula, presets) choose on the validation goals; the held-out goals are for the final reported numbers only,
so a design choice never looks at the test set. Every script that evaluates for design takes ``--goals``."""

from __future__ import annotations

from modsnake_warp.evaluate import HELD_OUT_SEED, VALIDATION_SEED

#: ``--goals`` name -> the seed of that goal stream.
GOAL_SEEDS = {"validation": VALIDATION_SEED, "held-out": HELD_OUT_SEED}
DEFAULT_GOALS = "validation"


def add_goals_flag(parser) -> None:
    """Add ``--goals {validation,held-out}`` (default validation) to an argparse parser."""
    parser.add_argument("--goals", choices=sorted(GOAL_SEEDS), default=DEFAULT_GOALS,
                        help="goal stream: validation (default; for design choices) or held-out (final numbers only)")


def goal_seed(goals: str) -> int:
    """The seed of the goal stream named ``goals``."""
    if goals not in GOAL_SEEDS:
        raise ValueError(f"--goals: got {goals!r}, allowed: {sorted(GOAL_SEEDS)}")
    return GOAL_SEEDS[goals]
