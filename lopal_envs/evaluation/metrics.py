"""Penalty metrics of generated references, closed-loop rollouts and demonstrations.

Pure functions over numpy arrays. Penalties are per point (or per step) values in
[0, 1]; the car's are binary, so a *count* is the sum of the penalties (the number of
penalised points for binary penalties) and a *fraction* is their mean.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "demo_metric_for",
    "demo_set_metrics",
    "path_penalty_fraction",
    "penalty_metrics",
    "rollout_metrics",
]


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
                f"got {poses.shape}"
            )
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


def rollout_metrics(penalties, progress: float, completed: bool, dt: float | None) -> dict:
    """Metrics of one closed-loop episode.

    Parameters
    ----------
    penalties : ndarray, shape (N,)
        Penalty after each step.
    progress : float
        Task progress in [0, 1] at the end of the episode (``info["progress"]``).
    completed : bool
        Whether the task was completed (see :func:`lopal_envs.evaluation.protocol`).
    dt : float or None
        Control period in seconds; ``None`` gives a NaN lap time.

    Returns
    -------
    dict
        ``steps``, ``penalty_count`` (sum of the step penalties), ``penalty_fraction``,
        ``progress``, ``completed``, ``lap_time`` (``steps * dt`` if completed, else NaN).
    """
    penalties = _check_penalties(penalties, what="rollout penalties")
    steps = int(penalties.shape[0])
    lap_time = steps * float(dt) if (completed and dt is not None) else math.nan
    return {
        "steps": steps,
        "penalty_count": float(penalties.sum()),
        "penalty_fraction": float(penalties.mean()),
        "progress": float(progress),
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
            return "demo_penalty_" + metric[len(prefix):]
    return None
