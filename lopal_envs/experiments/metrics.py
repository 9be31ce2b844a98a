"""The metric registry (every leaderboard column's one declaration) and the metrics' maths.

A metric is declared once, with :func:`declare`: its column name, unit, meaning, the
studies that report it, and whether it is summarised, compared and plotted by default.
The leaderboard schemas (:class:`~lopal_envs.experiments.leaderboard.Schema`), the
summaries, the default statistics and plots, and the metric tables of the docs all read
it from here (``python -m lopal_envs.experiments.metrics STUDY`` prints the docs table;
a test keeps the docs equal to it). Adding a metric is one :func:`declare` call plus its
computation in the study that reports it.

The computations are pure functions over numpy arrays. Penalties are per point (or per
step) values in [0, 1]; the car's are binary, so a *count* is the sum of the penalties
(the number of penalised points for binary penalties) and a *fraction* is their mean.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass

import numpy as np

__all__ = [
    "METRICS",
    "Metric",
    "declare",
    "demo_metric_for",
    "demo_set_metrics",
    "markdown_table",
    "path_penalty_fraction",
    "penalty_metrics",
    "rollout_metrics",
    "study_metrics",
    "sync_markdown",
    "traced_without_penalty",
    "wall_columns",
]


@dataclass(frozen=True)
class Metric:
    """One leaderboard column that a study computes.

    Attributes
    ----------
    name : str
        Column name.
    unit : str
        Physical unit (``""`` for counts and dimensionless values).
    description : str
        What it means, for the docs.
    studies : tuple of str
        The studies whose leaderboard has this column.
    summary : bool
        Numeric and summarised in ``summary.csv`` (mean, std, median, quartiles).
    compare : bool
        Compared between methods (Wilcoxon, r, CI) by default.
    plot : bool
        Plotted against the number of demonstrations by default.
    timing : bool
        A wall-time measurement: differs between otherwise identical runs.
    """

    name: str
    unit: str
    description: str
    studies: tuple
    summary: bool = True
    compare: bool = False
    plot: bool = False
    timing: bool = False


#: Every declared metric, by name, in declaration order.
METRICS: dict[str, Metric] = {}


def declare(name: str, unit: str, description: str, studies, **flags) -> Metric:
    """Declare a metric (once: a second declaration of a name is an error)."""
    if name in METRICS:
        raise ValueError(f"metric '{name}' is declared twice")
    studies = (studies,) if isinstance(studies, str) else tuple(studies)
    metric = Metric(name, unit, description, studies, **flags)
    METRICS[name] = metric
    return metric


def study_metrics(study: str) -> list[Metric]:
    """The metrics a study reports, in declaration order."""
    out = [m for m in METRICS.values() if study in m.studies]
    if not out:
        raise KeyError(f"no metric is declared for study '{study}'; studies: "
                       f"{', '.join(sorted({s for m in METRICS.values() for s in m.studies}))}")
    return out


def wall_columns() -> set[str]:
    """The row columns that differ between otherwise identical runs: the timing metrics
    and the row's ``timestamp``."""
    return {m.name for m in METRICS.values() if m.timing} | {"timestamp"}


def markdown_table(study: str) -> str:
    """The docs' table of a study's metrics."""
    lines = ["| column | unit | meaning |", "| --- | --- | --- |"]
    for m in study_metrics(study):
        lines.append(f"| `{m.name}` | {m.unit or '-'} | {m.description} |")
    return "\n".join(lines)


# ------------------------------------------------------------ the LfD protocol (Sec. IV)
LFD = "lfd"
declare("demo_order", "", "indices (in the demo set's sorted file order) of the training "
        "demos, in the order they were added", LFD, summary=False)
declare("train_demos", "", "content hash of the training demonstrations, in order "
        "(provenance: equal hashes, equal data)", LFD, summary=False)
declare("ref_points", "", "M, the number of reference points scored open loop", LFD)
declare("ref_penalty_count", "", "sum of the reference's pose penalties", LFD)
declare("ref_penalty_fraction", "", "their mean (points are evenly spaced in phase)", LFD)
declare("ref_penalty_path_fraction", "", "penalised fraction of the reference's path "
        "length (each point weighs half of each adjacent segment); the paper's "
        "\"penalties\" (Fig. 5)", LFD, compare=True, plot=True)
declare("ref_path_length", "pose units", "length of the reference path (for the pipe, "
        "positions and rotation vectors mixed)", LFD)
declare("rollout_seed", "", "env reset seed of the closed-loop episode (the same for all "
        "methods of a unit)", LFD, summary=False)
declare("rollout_steps", "", "steps of the closed-loop episode", LFD)
declare("rollout_penalty_count", "", "sum of the step penalties", LFD)
declare("rollout_penalty_fraction", "", "their mean: the penalised fraction of the "
        "*steps* (eq. 6 slows down where penalties are likely, so this weighs them more)",
        LFD)
declare("rollout_penalty_path_fraction", "", "penalised fraction of the *driven distance* "
        "(trapezoid rule over the poses after each step): the closed-loop analogue of "
        "ref_penalty_path_fraction, scored by path as the paper scores motions", LFD,
        compare=True, plot=True)
declare("rollout_path_length", "pose units", "length of the driven path", LFD)
declare("rollout_traced_without_penalty", "%", "progress gained on steps that ended "
        "without penalty, in percent of the task (the pipe study's \"percentage of the "
        "pipe path traced without penalty\")", LFD)
declare("rollout_progress", "", "info['progress'] at the end of the episode", LFD)
declare("rollout_completed", "", "1 if the task was completed (info['is_success'], or "
        "terminated at full progress)", LFD)
declare("rollout_lap_time", "s", "steps x dt if completed, else nan", LFD)
for _stat, _what in (("mean", "mean"), ("min", "minimum")):
    declare(f"demo_penalty_count_{_stat}", "", f"{_what} over the training demos of their "
            "penalty count", LFD)
    declare(f"demo_penalty_fraction_{_stat}", "", f"{_what} over the training demos of "
            "their penalised fraction of samples", LFD)
    declare(f"demo_penalty_path_fraction_{_stat}", "", f"{_what} over the training demos "
            "of their penalised fraction of path length (the paper's black "
            f"{'dashed' if _stat == 'mean' else 'dotted'} line)", LFD)
declare("fit_time_s", "s", "wall time of lopal.fit", ("lfd", "teaching"), timing=True)
declare("reference_time_s", "s", "wall time of model.reference and its scoring", LFD,
        timing=True)
declare("rollout_time_s", "s", "wall time of the closed-loop episode", LFD, timing=True)

# ------------------------------------------------------------ continuous quality (Sec. II-A)
QUALITY = "quality"
declare("ref_quality_path_mean", "", "mean continuous quality (the env's pose_quality, "
        "info['quality'] of each point, 1 = perfect) along the reference's path, weighted "
        "by path length as ref_penalty_path_fraction; nan for an env without a quality",
        (LFD, QUALITY), compare=True, plot=True)

# ------------------------------------------------------------ the teaching study (Sec. V)
TEACHING = "teaching"
declare("n_demos", "", "demonstrations the model was fitted on (1 + accepted trials)",
        TEACHING)
declare("trial_rejected", "", "1 if the learner refused the trial (e.g. the robot never "
        "moved: zero path length) and it was left out of the dataset, else 0", TEACHING)
declare("performance", "%", "the model's autonomous execution (no user): pipe traced "
        "without penalty (the paper's Fig. 9 measure)", TEACHING)
declare("auto_penalty_fraction", "", "penalised fraction of the autonomous execution's "
        "steps", TEACHING)
declare("auto_progress", "", "final progress of the autonomous execution", TEACHING)
declare("auto_steps", "", "steps of the autonomous execution", TEACHING)
declare("auto_completed", "", "1 if the autonomous execution reached the pipe's end",
        TEACHING)
declare("user_energy", "J", "positive mechanical work of the user's wrench on the handle "
        "during the trial (the paper's Fig. 10)", TEACHING)
declare("user_peak_force", "N", "largest user force of the trial", TEACHING)
declare("user_correction_time", "s", "time the user spent correcting", TEACHING)
declare("user_impulse", "N s", "integral of the applied force magnitude over the trial "
        "(physical-demand proxy: holding and pressing count, unlike mechanical work)",
        TEACHING)
declare("user_force_sq_integral", "N^2 s", "time integral of the squared force: a "
        "muscle-effort proxy (effort grows faster than linearly with force)", TEACHING)
declare("user_cocontraction_time", "s", "time the user co-contracted (stiffened the arm "
        "against a robot that did not yield)", TEACHING)
declare("user_corrections", "", "corrections started (mental-demand proxy: decisions to "
        "intervene)", TEACHING)
declare("led_red_unattended_time", "s", "time the red LED asked for a correction while "
        "the user was not correcting (mental-demand proxy; 0 by construction in modes "
        "without the LED)", TEACHING)
declare("friction_energy", "J", "energy the FR3's joint friction dissipated during the "
        "trial (what guiding the arm costs on top of the task)", TEACHING)
declare("trial_steps", "", "steps of the teaching trial", TEACHING)
declare("trial_duration", "s", "duration of the teaching trial", TEACHING)
declare("trial_performance", "%", "pipe traced without penalty during the trial itself",
        TEACHING)
declare("trial_progress", "", "progress along the pipe (0-1) at the end of the trial "
        "(did the participant get to the end?)", TEACHING)
declare("trial_penalty_fraction", "", "penalised fraction of the trial's steps", TEACHING)
declare("trial_mean_compliance", "", "mean of 1 - alpha_h over the trial", TEACHING)
declare("trial_led_time", "s", "time the red LED was on (speed scale below the LED "
        "threshold)", TEACHING)
declare("trial_max_gap", "m", "largest probe-pipe gap of the trial", TEACHING)
declare("trial_time_s", "s", "wall time of the teaching trial", TEACHING, timing=True)
declare("eval_time_s", "s", "wall time of the autonomous execution", TEACHING,
        timing=True)

# ------------------------------------------------------------ RLPD (lopal-train-rlpd)
RLPD = "rlpd"
declare("episodes_to_penalty_free", "", "training episodes up to and including the first "
        "penalty-free complete one (nan: none)", RLPD)
declare("steps_to_penalty_free", "", "env steps until the end of that episode", RLPD)
declare("episodes", "", "training episodes of the run", RLPD)
declare("steps", "", "env steps of the run", RLPD)
declare("eval_return", "", "return of the last deterministic evaluation", RLPD)
declare("eval_penalty", "", "step penalties of the last evaluation", RLPD)
declare("eval_progress", "", "final progress of the last evaluation", RLPD)


# ------------------------------------------------------------------------- the maths
def _check_penalties(penalties, poses=None, what="penalties") -> np.ndarray:
    penalties = np.asarray(penalties, dtype=np.float64)
    if penalties.ndim != 1 or penalties.size == 0:
        raise ValueError(f"{what} must be a non-empty 1-D array, got shape {penalties.shape}")
    if not np.all(np.isfinite(penalties)):
        raise ValueError(f"{what} contain NaN or inf")
    if poses is not None:
        poses = np.asarray(poses, dtype=np.float64)
        if poses.ndim != 2 or poses.shape[0] != penalties.shape[0]:
            raise ValueError(
                f"poses must have shape (M, d) with M = len({what}) = {penalties.shape[0]}, "
                f"got {poses.shape}")
    return penalties


def path_penalty_fraction(poses, penalties) -> float:
    """Fraction of the path length that is penalised.

    Each point carries half the length of each segment next to it, so that a segment
    between a penalised and a free point counts half (the trapezoid rule over the
    path's arc length). Where the path has no length (a single point, or a pose that
    never moves) the plain mean of the penalties is returned.

    Parameters
    ----------
    poses : ndarray, shape (M, d)
    penalties : ndarray, shape (M,)

    Returns
    -------
    float
        In [0, 1] for penalties in [0, 1].
    """
    penalties = _check_penalties(penalties, poses)
    poses = np.asarray(poses, dtype=np.float64)
    segments = np.linalg.norm(np.diff(poses, axis=0), axis=1)
    total = float(segments.sum())
    if total <= 0.0:
        return float(penalties.mean())
    weights = np.zeros(penalties.shape[0])
    weights[:-1] += 0.5 * segments
    weights[1:] += 0.5 * segments
    return float(np.dot(weights, penalties) / total)


def penalty_metrics(poses, penalties) -> dict:
    """Count, fraction and path-length fraction of the penalties along a path.

    Parameters
    ----------
    poses : ndarray, shape (M, d)
    penalties : ndarray, shape (M,)

    Returns
    -------
    dict
        ``count`` (sum of penalties), ``fraction`` (mean penalty), ``path_fraction``
        (:func:`path_penalty_fraction`), ``path_length`` (sum of segment lengths).
    """
    penalties = _check_penalties(penalties, poses)
    poses = np.asarray(poses, dtype=np.float64)
    return {
        "count": float(penalties.sum()),
        "fraction": float(penalties.mean()),
        "path_fraction": path_penalty_fraction(poses, penalties),
        "path_length": float(np.linalg.norm(np.diff(poses, axis=0), axis=1).sum()),
    }


def traced_without_penalty(progress, penalties) -> float:
    """Percentage of the task traced without penalty in one episode.

    The progress gained by each step counts if the step ended without penalty:
    ``100 * sum(max(diff(progress), 0) * (1 - penalty))``.

    Parameters
    ----------
    progress : ndarray, shape (N + 1,)
        ``info["progress"]`` at reset and after every step (in [0, 1]).
    penalties : ndarray, shape (N,)
        ``info["penalty"]`` after every step.

    Returns
    -------
    float
        In [0, 100].
    """
    progress = np.asarray(progress, dtype=np.float64)
    penalties = np.asarray(penalties, dtype=np.float64)
    if progress.ndim != 1 or penalties.shape != (progress.size - 1,):
        raise ValueError(f"traced_without_penalty: need progress (N + 1,) and penalties "
                         f"(N,), got {progress.shape} and {penalties.shape}")
    gained = np.clip(np.diff(progress), 0.0, None)
    return float(100.0 * np.sum(gained * (1.0 - penalties)))


def rollout_metrics(poses, penalties, progress, completed: bool, dt: float | None) -> dict:
    """Metrics of one closed-loop episode.

    Parameters
    ----------
    poses : ndarray, shape (N, d)
        Pose after each step.
    penalties : ndarray, shape (N,)
        Penalty after each step.
    progress : ndarray, shape (N + 1,)
        ``info["progress"]`` at reset and after each step.
    completed : bool
        Whether the task was completed.
    dt : float or None
        Control period in seconds; ``None`` gives a NaN lap time.

    Returns
    -------
    dict
        ``steps``, ``penalty_count``, ``penalty_fraction`` (by steps),
        ``penalty_path_fraction`` (by driven distance), ``path_length``,
        ``traced_without_penalty`` (%), ``progress`` (final), ``completed``, ``lap_time``
        (``steps * dt`` if completed, else NaN).
    """
    penalties = _check_penalties(penalties, poses, what="rollout penalties")
    m = penalty_metrics(poses, penalties)
    steps = int(penalties.shape[0])
    lap_time = steps * float(dt) if (completed and dt is not None) else math.nan
    progress = np.asarray(progress, dtype=np.float64)
    return {
        "steps": steps,
        "penalty_count": m["count"],
        "penalty_fraction": m["fraction"],
        "penalty_path_fraction": m["path_fraction"],
        "path_length": m["path_length"],
        "traced_without_penalty": traced_without_penalty(progress, penalties),
        "progress": float(progress[-1]),
        "completed": bool(completed),
        "lap_time": lap_time,
    }


def demo_set_metrics(demos) -> dict:
    """Mean and minimum penalty metrics over a set of demonstrations.

    These are the paper's reference lines in Fig. 5 (black dashed: mean, dotted: min).

    Parameters
    ----------
    demos : sequence of lopal.Demonstration
        Each with ``poses (N, d)`` and ``penalties (N,)``.

    Returns
    -------
    dict
        ``{count,fraction,path_fraction}_{mean,min}`` over the demos, each computed per
        demo with :func:`penalty_metrics`.
    """
    if len(demos) == 0:
        raise ValueError("demo_set_metrics needs at least one demonstration")
    per_demo = [penalty_metrics(d.poses, d.penalties) for d in demos]
    out = {}
    for name in ("count", "fraction", "path_fraction"):
        values = np.array([m[name] for m in per_demo])
        out[f"{name}_mean"] = float(values.mean())
        out[f"{name}_min"] = float(values.min())
    return out


def demo_metric_for(metric: str) -> str | None:
    """The demo column a method's metric compares with (``ref_penalty_x`` -> ``demo_penalty_x``).

    Leaderboard rows hold ``<demo column>_mean`` and ``_min``; ``None`` where the metric
    has no demo counterpart.
    """
    for prefix in ("ref_penalty_", "rollout_penalty_"):
        if metric.startswith(prefix):
            candidate = "demo_penalty_" + metric[len(prefix):]
            return candidate if f"{candidate}_mean" in METRICS else None
    return None


def sync_markdown(text: str) -> str:
    """``text`` with every ``<!-- metrics:STUDY -->`` ... ``<!-- /metrics -->`` block
    replaced by :func:`markdown_table` of that study (how the docs stay equal to the
    registry: ``python -m lopal_envs.experiments.metrics --write docs/*.md``)."""
    import re

    def table(match):
        return f"{match.group(1)}\n{markdown_table(match.group(2))}\n{match.group(3)}"

    return re.sub(r"(<!-- metrics:(\w+) -->)\n(?:.*?\n)?(<!-- /metrics -->)", table, text,
                  flags=re.S)


def main(argv=None) -> int:
    """``python -m lopal_envs.experiments.metrics``: print or refresh the docs' tables."""
    import argparse
    from pathlib import Path

    parser = argparse.ArgumentParser(
        prog="python -m lopal_envs.experiments.metrics",
        description="Print the metric tables of the studies (markdown), or rewrite the "
                    "tables inside docs files from the registry (a test checks they match).")
    studies = list(dict.fromkeys(s for m in METRICS.values() for s in m.studies))
    parser.add_argument("studies", nargs="*", metavar="STUDY",
                        help=f"studies to print ({', '.join(studies)}); default: all")
    parser.add_argument("--write", nargs="+", type=Path, metavar="DOC.md", default=None,
                        help="rewrite the metric tables in these markdown files instead")
    args = parser.parse_args(argv)
    unknown = [name for name in args.studies if name not in studies]
    if unknown:
        parser.error(f"unknown study {', '.join(unknown)}; studies: {', '.join(studies)}")
    if args.write:
        for path in args.write:
            if not path.is_file():
                parser.error(f"--write: {path} is not a file")
            path.write_text(sync_markdown(path.read_text()))
        return 0
    for name in args.studies or studies:
        print(f"### {name}\n\n{markdown_table(name)}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
