"""The paper's evaluation figures, headless (matplotlib's Agg backend).

- :func:`plot_penalties_vs_demos`: penalties against the number of demonstrations per
  method, with the spread over sessions and the demos' own mean / minimum as black
  dashed / dotted lines (the paper's Fig. 5).
- :func:`plot_track`: the task geometry with demonstrations, their penalised samples
  (red) and each method's generated motion for one training set (the paper's Fig. 4).
- :func:`plot_training`: an online learner's episodes (final progress, penalised or
  not) against env steps, with its evaluations and the first penalty-free episode.
- :func:`plot_seeds`: per-seed values of an online learner's result columns (e.g. the
  episodes to the first penalty-free lap) with their mean +- std over the seeds.
"""

from __future__ import annotations

import math
import textwrap
from collections import defaultdict
from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")  # before pyplot: never open a window (headless machines, workers)

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from lopal_envs.experiments.metrics import demo_metric_for  # noqa: E402

__all__ = ["method_style", "plot_penalties_vs_demos", "plot_seeds", "plot_track",
           "plot_training"]

# The paper's colours (Fig. 4-5); other methods get the default colour cycle.
_PAPER_STYLES = {
    "gmr": {"color": "tab:blue", "linestyle": "--"},
    "p-gmr": {"color": "tab:gray", "linestyle": "-"},
    "lp-gmr": {"color": "tab:green", "linestyle": "--"},
    "lp-gmr+i": {"color": "tab:orange", "linestyle": ":"},
    "tlfsd": {"color": "tab:pink", "linestyle": "-"},
    "rlpd": {"color": "tab:purple", "linestyle": "-."},
}


def method_style(method: str, index: int) -> dict:
    """Line colour and style of a method (paper colours where it has them)."""
    style = _PAPER_STYLES.get(method.lower())
    if style is not None:
        return dict(style)
    return {"color": f"C{(index + 6) % 10}", "linestyle": "-"}


def _float(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def plot_penalties_vs_demos(rows: Sequence[Mapping], metric: str = "ref_penalty_path_fraction",
                            *, band: str = "iqr", methods: Sequence[str] | None = None,
                            demo_metric: str | None = None, ax=None, title: str | None = None,
                            ylabel: str | None = None):
    """Penalties per number of demonstrations, one line and band per method (Fig. 5).

    Parameters
    ----------
    rows : sequence of mapping
        Leaderboard rows of one env (``method``, ``n_demos`` and ``metric`` columns).
    metric : str
    band : {"iqr", "std"}
        ``"iqr"``: median line, 25-75 % band; ``"std"``: mean line, mean +- std band.
    methods : sequence of str, optional
        Which methods and in which order (default: order of appearance).
    demo_metric : str, optional
        Column of the demos' reference lines; default :func:`demo_metric_for`. The
        session mean of ``<demo_metric>_mean`` is drawn black dashed, of ``_min`` dotted.
    ax : matplotlib Axes, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    if band not in ("iqr", "std"):
        raise ValueError(f"band must be 'iqr' or 'std', got '{band}'")
    values: dict[str, dict[int, list[float]]] = defaultdict(lambda: defaultdict(list))
    demo_lines: dict[str, dict[int, list[float]]] = defaultdict(lambda: defaultdict(list))
    demo_metric = demo_metric or demo_metric_for(metric)
    seen_sessions: set = set()
    order: list[str] = []
    for row in rows:
        method, n = str(row["method"]), int(float(row["n_demos"]))
        if method not in order:
            order.append(method)
        values[method][n].append(_float(row[metric]))
        session = (row.get("session"), row.get("seed"), n)
        if demo_metric is not None and session not in seen_sessions:
            seen_sessions.add(session)  # one demo value per training set, not per method
            for stat in ("mean", "min"):
                demo_lines[stat][n].append(_float(row.get(f"{demo_metric}_{stat}")))
    if ax is None:
        fig, ax = plt.subplots(figsize=(6.4, 4.0), constrained_layout=True)
    else:
        fig = ax.figure
    for i, method in enumerate(methods if methods is not None else order):
        if method not in values:
            continue
        ns = np.array(sorted(values[method]))
        data = [np.array(values[method][n], dtype=float) for n in ns]
        data = [d[np.isfinite(d)] for d in data]
        keep = np.array([d.size > 0 for d in data])
        if not keep.any():
            continue
        ns = ns[keep]
        data = [d for d in data if d.size]
        if band == "iqr":
            centre = np.array([np.median(d) for d in data])
            low = np.array([np.percentile(d, 25) for d in data])
            high = np.array([np.percentile(d, 75) for d in data])
        else:
            centre = np.array([d.mean() for d in data])
            spread = np.array([d.std(ddof=1) if d.size > 1 else 0.0 for d in data])
            low, high = centre - spread, centre + spread
        style = method_style(method, i)
        ax.plot(ns, centre, marker="o", markersize=3, label=method, color=style["color"],
                linestyle="-")
        ax.fill_between(ns, low, high, color=style["color"], alpha=0.2, linewidth=0)
    for stat, linestyle, label in (("mean", "--", "demos (mean)"), ("min", ":", "demos (min)")):
        if stat not in demo_lines:
            continue
        ns = np.array(sorted(demo_lines[stat]))
        line = np.array([np.nanmean(demo_lines[stat][n]) if np.isfinite(demo_lines[stat][n]).any()
                         else np.nan for n in ns])
        if np.isfinite(line).any():
            ax.plot(ns, line, color="black", linestyle=linestyle, label=label)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("number of demonstrations")
    ax.set_ylabel(ylabel or metric)
    spread_name = "median, 25-75 %" if band == "iqr" else "mean +- std"
    ax.set_title(title or f"{metric} ({spread_name} over sessions)", fontsize=9)
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:  # an all-NaN metric draws no line to name
        ax.legend(fontsize=8)
    return fig


def _centerline(unwrapped):
    """The task's centerline and the object holding it (the env, its ``track`` or ``pipe``).

    The car's track calls it ``centerline``, the pipe geometry ``points``.
    """
    for candidate in (unwrapped, getattr(unwrapped, "track", None),
                      getattr(unwrapped, "pipe", None)):
        for name in ("centerline", "points"):
            line = getattr(candidate, name, None) if candidate is not None else None
            if isinstance(line, np.ndarray) and line.ndim == 2 and line.shape[1] in (2, 3):
                return line, candidate
    return None, None


def _draw_geometry(ax, unwrapped, dims: tuple[int, int]) -> None:
    """Draw the task geometry the env exposes: a centerline, and road borders if it has a width."""
    centerline, geometry = _centerline(unwrapped)
    if centerline is None:
        return
    line = np.asarray(centerline, dtype=float)[:, list(dims)]
    steps = np.linalg.norm(np.diff(line, axis=0), axis=1)
    # A closed loop (the car's track) ends one ordinary segment away from its start.
    closed = bool(np.linalg.norm(line[-1] - line[0]) < 3.0 * max(np.median(steps), 1e-12))
    if closed:
        line = np.vstack([line, line[:1]])
    width = getattr(geometry, "track_width", None)
    if width is not None:
        tangent = np.gradient(line, axis=0)
        if closed:  # periodic differences at the seam
            tangent[0] = tangent[-1] = line[1] - line[-2]
        tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-12)
        normal = np.column_stack([-tangent[:, 1], tangent[:, 0]])
        for side in (1.0, -1.0):
            border = line + side * 0.5 * float(width) * normal
            ax.plot(border[:, 0], border[:, 1], color="tan", linewidth=1.0, zorder=1)
    ax.plot(line[:, 0], line[:, 1], color="0.7", linewidth=0.6, linestyle=(0, (4, 4)),
            zorder=1)


def plot_track(env, demos: Sequence, references: Mapping[str, np.ndarray], *, ax=None,
               title: str | None = None, dims: tuple[int, int] = (0, 1)):
    """The task with demonstrations, their penalties and each method's motion (Fig. 4).

    Parameters
    ----------
    env : gymnasium.Env
        Its ``unwrapped`` (or ``unwrapped.track`` / ``unwrapped.pipe``) may expose a
        ``centerline`` or ``points`` array (K, 2 or 3) and ``track_width``; what it has
        is drawn.
    demos : sequence of lopal.Demonstration
        Drawn in black, penalised samples as red dots.
    references : mapping of str to ndarray, shape (M, d)
        Generated poses per method.
    dims : tuple of int
        Pose dimensions on the axes (x-y by default; the pipe's 3-D positions project).

    Returns
    -------
    matplotlib.figure.Figure
    """
    if ax is None:
        fig, ax = plt.subplots(figsize=(7.0, 6.0), constrained_layout=True)
    else:
        fig = ax.figure
    _draw_geometry(ax, env.unwrapped, dims)
    i, j = dims
    for k, demo in enumerate(demos):
        ax.plot(demo.poses[:, i], demo.poses[:, j], color="black", linewidth=0.8,
                label="demonstrations" if k == 0 else None, zorder=2)
        bad = demo.penalties > 0
        ax.scatter(demo.poses[bad, i], demo.poses[bad, j], s=6, color="red", zorder=3,
                   label="penalties" if k == 0 else None)
    for index, (method, poses) in enumerate(references.items()):
        poses = np.asarray(poses, dtype=float)
        style = method_style(method, index)
        ax.plot(poses[:, i], poses[:, j], color=style["color"], linestyle=style["linestyle"],
                linewidth=1.6, label=method, zorder=4)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(f"pose[{i}]")
    ax.set_ylabel(f"pose[{j}]")
    if title:
        ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8, loc="best")
    return fig


def plot_training(episodes: Sequence[Mapping], evaluations: Sequence[Mapping] = (), *,
                  first_penalty_free: Mapping | None = None, title: str = ""):
    """Learning curve of an online run (``lopal-train-rlpd``'s ``episodes.csv``).

    Parameters
    ----------
    episodes : sequence of mapping
        Rows with ``timesteps`` (env steps at the episode's end), ``progress``,
        ``penalty`` (sum of the step penalties); strings are accepted (CSV rows).
    evaluations : sequence of mapping
        Rows with ``timesteps`` and ``progress`` (deterministic evaluations).
    first_penalty_free : mapping, optional
        ``{"episodes": n, "steps": t}``: marked with a vertical line.
    title : str

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, ax = plt.subplots(figsize=(7, 3.6))
    t = np.array([_float(r["timesteps"]) for r in episodes])
    progress = np.array([_float(r["progress"]) for r in episodes])
    clean = np.array([_float(r["penalty"]) == 0.0 for r in episodes], dtype=bool)
    ax.scatter(t[~clean], progress[~clean], s=14, color="tab:red", label="episode with penalties")
    ax.scatter(t[clean], progress[clean], s=14, color="tab:green", label="penalty-free episode")
    if len(evaluations):
        ax.plot([_float(r["timesteps"]) for r in evaluations],
                [_float(r["progress"]) for r in evaluations], "k.-", lw=1,
                label="evaluation (deterministic)")
    if first_penalty_free:
        ax.axvline(first_penalty_free["steps"], color="tab:green", ls="--", lw=1,
                   label=f"first penalty-free lap: episode {first_penalty_free['episodes']}")
    ax.set_xlabel("env steps")
    ax.set_ylabel("final progress (fraction of the lap)")
    ax.set_ylim(-0.02, 1.05)
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    return fig


def plot_seeds(rows: Sequence[Mapping], metrics: Sequence[str], *,
               labels: Mapping[str, str] | None = None, title: str = ""):
    """One panel per metric: each seed's value, and the mean +- std over the seeds.

    Parameters
    ----------
    rows : sequence of mapping
        One row per seed with ``seed`` and the ``metrics`` (strings accepted: CSV rows;
        NaN, e.g. a seed that never reached a penalty-free lap, is listed, not drawn).
    metrics : sequence of str
    labels : mapping, optional
        ``{metric: axis label}``; default: the column name.
    title : str

    Returns
    -------
    matplotlib.figure.Figure
    """
    labels = dict(labels or {})
    fig, axes = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics), 3.6),
                             squeeze=False, layout="constrained")
    rows = sorted(rows, key=lambda r: int(r["seed"]))
    seeds = [str(r["seed"]) for r in rows]
    for ax, metric in zip(axes[0], metrics, strict=True):
        values = np.array([_float(r[metric]) for r in rows])
        reached = np.isfinite(values)
        x = np.arange(len(rows))
        ax.plot(x[reached], values[reached], "o", color="tab:purple", label="seed")
        top = values[reached].max() if reached.any() else 1.0
        if reached.sum() > 1:
            mean, std = values[reached].mean(), values[reached].std(ddof=1)
            text = (f"{mean:,.0f} +- {std:,.0f}" if abs(mean) >= 100 else
                    f"{mean:.3g} +- {std:.2g}")
            ax.axhline(mean, color="k", lw=1, label=f"mean {text} (n={int(reached.sum())})")
            ax.axhspan(mean - std, mean + std, color="k", alpha=0.1)
            top = max(top, mean + std)
        missing = [s for s, ok in zip(seeds, reached, strict=True) if not ok]
        ax.set_xticks(x, seeds)
        ax.set_xlim(-0.5, len(rows) - 0.5)
        ax.set_xlabel("seed" + (f" (none reached: {', '.join(missing)})" if missing else ""))
        ax.set_ylabel(textwrap.fill(labels.get(metric, metric), 32))
        ax.set_ylim(0, 1.15 * top)  # the highest point and the band clear of the frame
        ax.legend(fontsize=8, loc="lower right")
    if title:
        fig.suptitle(title, fontsize=10)
    return fig
