"""`modsnake compare`: the reuse method against flat PPO and A3C under one env-step budget, over seeds.

Every (method, seed) run writes ``OUT/METHOD/seedS/curve.json`` (held-out success at fixed env-step intervals and
the task-reward trend); a run whose file exists is skipped, so an interrupted comparison continues where it
stopped. The report reads those files only: ``curves.csv``, ``rewards.csv``, ``summary.json`` (steps to 80 % and
90 % per method and seed, their interquartile mean and 95 % bootstrap interval, the flat / reuse ratio) and the
two figures ``success.png`` and ``reward.png``. :func:`scaling_report` reads several comparison directories (one
per snake size, ``--folds N``) and plots steps to the targets against the snake's DOF.

The reuse method's steps include layer 1's: its curve runs over the whole budget, first the zero-theta stack
with the local policy as it trains (what layer 2 starts from), then the global policy over the frozen one. The
seam point, at the end of layer 1, judges the very local policy that layer 2 then reuses (the exported,
best-validated one), not the last iteration's. ``reuse_pretrained`` is layer 2 alone over a local policy the
user already has (``--local DIR``): its curve starts at zero and its budget is all layer 2.

No step past the budget is trained or counted: PPO iterations are rounded down to fit, A3C's workers stop one
rollout each early (their last rollouts run asynchronously), and any point past the budget (a run from before
these rules) is dropped from every figure and number. Every
steps-to-X figure is the first held-out evaluation at or above X, so it is known only to within the gap between
evaluations: the report states that step resolution beside it.

The package: :mod:`.config` (methods, CompareConfig, run directories, presets), :mod:`.methods` (one run per
method), :mod:`.runs` (running and resuming runs, :func:`compare`), :mod:`.report` (curves, summaries, the table
and figures), :mod:`.scaling` (steps to the targets against DOF).
"""

from ..envs.stack_probe import LiveLocal
from .config import DEFAULT_METHODS, METHODS, CompareConfig, config_from_flags, only_arg, parse_only, run_dir, snake_of
from .methods import RUNNERS
from .report import discover, format_table, report, summarize
from .runs import compare, run_one, run_parallel
from .scaling import format_scaling_table, scaling_report

__all__ = ["DEFAULT_METHODS", "METHODS", "RUNNERS", "CompareConfig", "LiveLocal", "compare", "config_from_flags",
           "discover", "format_scaling_table", "format_table", "only_arg", "parse_only", "report", "run_dir",
           "run_one", "run_parallel", "scaling_report", "snake_of", "summarize"]
