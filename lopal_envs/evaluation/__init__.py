"""Evaluation: the paper's incremental protocol, leaderboard CSV, statistics and plots.

- :mod:`~lopal_envs.evaluation.protocol`: sessions x growing demo sets x methods
  (``run_protocol``, ``evaluate_unit``, the leaderboard ``COLUMNS``).
- :mod:`~lopal_envs.evaluation.metrics`: penalty metrics of references, rollouts, demos.
- :mod:`~lopal_envs.evaluation.leaderboard`: file-locked, resumable CSV (env-generic).
- :mod:`~lopal_envs.evaluation.statistics`: Wilcoxon signed-rank, rank-biserial r,
  bootstrap CI, summaries (method-generic).
- :mod:`~lopal_envs.evaluation.plots`: the paper's Fig. 4 and Fig. 5 (imported on use:
  it loads matplotlib).
"""

from lopal_envs.evaluation.leaderboard import (
    LeaderboardError,
    append_rows,
    existing_keys,
    read_rows,
    write_csv,
)
from lopal_envs.evaluation.metrics import (
    demo_set_metrics,
    path_penalty_fraction,
    penalty_metrics,
    rollout_metrics,
)
from lopal_envs.evaluation.protocol import (
    COLUMNS,
    DEFAULT_METHODS,
    KEY_COLUMNS,
    EvaluationConfig,
    evaluate_unit,
    run_protocol,
    session_order,
)
from lopal_envs.evaluation.statistics import (
    compare_methods,
    paired_test,
    rank_biserial,
    summarize,
)

__all__ = [
    "COLUMNS",
    "DEFAULT_METHODS",
    "KEY_COLUMNS",
    "EvaluationConfig",
    "LeaderboardError",
    "append_rows",
    "compare_methods",
    "demo_set_metrics",
    "evaluate_unit",
    "existing_keys",
    "paired_test",
    "path_penalty_fraction",
    "penalty_metrics",
    "rank_biserial",
    "read_rows",
    "rollout_metrics",
    "run_protocol",
    "session_order",
    "summarize",
    "write_csv",
]
