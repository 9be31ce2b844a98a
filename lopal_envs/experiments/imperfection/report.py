"""The imperfection benchmark's tables: per family, method and number of demos, and
LP-GMR+I against the best other method (Wilcoxon signed-rank and rank-biserial r over
the sessions, :func:`lopal_envs.experiments.statistics.paired_test`).

Pure functions over leaderboard rows (text cells, as read from the CSV).
"""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np

from lopal_envs.experiments import leaderboard
from lopal_envs.experiments.statistics import paired_test

__all__ = ["COMPARISON_COLUMNS", "METRICS", "SUMMARY_COLUMNS", "comparison", "family_of",
           "summary", "write_reports"]

#: metric column -> short name in the tables
METRICS = {"ref_penalty_path_fraction": "ref", "rollout_penalty_path_fraction": "closed"}
#: provenance of every written row (as docs/results/ wants: scripts/make_tables.py)
META = ["toolkit_version", "command"]
COMMAND = "lopal-evaluate --benchmark imperfection --out results/imperfection"
SUMMARY_COLUMNS = ["family", "method", "n_demos", "sessions", "ref", "closed",
                   "laps_completed", "demos_mean", *META]
COMPARISON_COLUMNS = ["family", "n_demos", "metric", "sessions", "lp_gmr_i", "best_other",
                      "best_other_value", "r", "p_value", "verdict", *META]
TARGET = "lp-gmr+i"
ALPHA = 0.05


def family_of(row) -> str:
    """The family of a benchmark row (its ``demos`` label ``imperfection/<family>``)."""
    return row["demos"].split("/", 1)[1]


def _number(cell) -> float:
    try:
        return float(cell)
    except (TypeError, ValueError):
        return math.nan


def _by(rows, metric):
    """``{(family, n): {method: {session: value}}}`` of one metric."""
    out = defaultdict(lambda: defaultdict(dict))
    for row in rows:
        out[family_of(row), int(row["n_demos"])][row["method"]][int(row["session"])] = \
            _number(row[metric])
    return out


def summary(rows) -> list[dict]:
    """Mean reference / closed-loop penalised path and laps completed per family,
    method and n (the method rows in the order met)."""
    groups = defaultdict(list)
    for row in rows:
        groups[family_of(row), row["method"], int(row["n_demos"])].append(row)
    out = []
    for (family, method, n), group in groups.items():
        def mean(column, group=group):
            values = [_number(r[column]) for r in group]
            values = [v for v in values if math.isfinite(v)]
            return float(np.mean(values)) if values else math.nan

        completed = [r["rollout_completed"] for r in group
                     if r["rollout_completed"] not in ("", "nan")]  # references only
        out.append({"family": family, "method": method, "n_demos": n,
                    "sessions": len(group), "ref": mean("ref_penalty_path_fraction"),
                    "closed": mean("rollout_penalty_path_fraction"),
                    "laps_completed": (float(np.mean([c in ("True", "1", "1.0")
                                                      for c in completed]))
                                       if completed else math.nan),
                    "demos_mean": mean("demo_penalty_path_fraction_mean")})
    return sorted(out, key=lambda r: (r["family"], r["n_demos"], r["method"]))


def comparison(rows, target: str = TARGET, n_resamples: int = 999) -> list[dict]:
    """``target`` against the other method with the lowest mean, per family, n, metric.

    ``verdict``: ``"best"`` (the lowest mean, or equal), ``"tie"`` (higher, but not
    significantly: Wilcoxon p >= 0.05 over the sessions) or ``"worse"``.
    """
    out = []
    for metric, short in METRICS.items():
        for (family, n), methods in sorted(_by(rows, metric).items()):
            if target not in methods or len(methods) < 2:
                continue
            mine = methods[target]
            if not all(math.isfinite(v) for v in mine.values()):
                continue
            means = {m: float(np.mean(list(v.values()))) for m, v in methods.items()
                     if m != target}
            best = min(means, key=means.get)
            sessions = sorted(set(mine) & set(methods[best]))
            x = np.array([mine[s] for s in sessions])
            y = np.array([methods[best][s] for s in sessions])
            test = paired_test(x, y, n_resamples=n_resamples)
            value = float(x.mean())
            verdict = ("best" if value <= means[best] + 1e-12 else
                       "tie" if not test["p_value"] < ALPHA else "worse")
            out.append({"family": family, "n_demos": n, "metric": short,
                        "sessions": len(sessions), "lp_gmr_i": value, "best_other": best,
                        "best_other_value": means[best], "r": test["r"],
                        "p_value": test["p_value"], "verdict": verdict})
    return out


def write_reports(rows, out, demo_sets=()) -> list:
    """``summary.csv``, ``comparison.csv`` and ``demo_sets.csv`` (``(family, session,
    demo_set hash)`` rows) in ``out``; returns their paths."""
    from pathlib import Path

    out = Path(out)
    meta = {"toolkit_version": ";".join(sorted({r["lopal_version"] for r in rows})),
            "command": COMMAND}
    paths = [out / "summary.csv", out / "comparison.csv", out / "demo_sets.csv"]
    leaderboard.write_csv(paths[0], [{**r, **meta} for r in summary(rows)],
                          SUMMARY_COLUMNS)
    leaderboard.write_csv(paths[1], [{**r, **meta} for r in comparison(rows)],
                          COMPARISON_COLUMNS)
    leaderboard.write_csv(paths[2], [{"family": f, "session": s, "demo_set": h, **meta}
                                     for f, s, h in demo_sets],
                          ["family", "session", "demo_set", *META])
    return paths
