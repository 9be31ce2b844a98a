"""``lopal-evaluate``: the paper's incremental protocol -> leaderboard CSV, statistics, plots.

Example (the README's main job, a few minutes on 2 cores)::

    lopal-evaluate --env lopal/CarTrack-v0 --out results

and the paper's 50 sessions on 2 processes::

    lopal-evaluate --sessions 50 --jobs 2 --out results
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from threadpoolctl import threadpool_limits

import lopal
from lopal_envs.cli.arguments import key_value, method_key_value, positive_int, scalar
from lopal_envs.evaluation import leaderboard, statistics
from lopal_envs.evaluation.metrics import demo_metric_for
from lopal_envs.evaluation.protocol import (
    COLUMNS,
    DEFAULT_METHODS,
    KEY_COLUMNS,
    METRIC_COLUMNS,
    TIMING_COLUMNS,
    EvaluationConfig,
    import_plugins,
    planned_keys,
    run_protocol,
    session_order,
)

__all__ = ["build_parser", "main"]

DEFAULT_ENV = "lopal/CarTrack-v0"
PRIMARY_METRIC = "ref_penalty_path_fraction"
DEFAULT_STAT_METRICS = ("ref_penalty_path_fraction", "rollout_penalty_fraction")
# Numeric columns summarized in summary.csv (text and seed columns are not).
SUMMARY_METRICS = [c for c in METRIC_COLUMNS if c not in ("demo_order", "rollout_seed")] \
    + TIMING_COLUMNS


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lopal-evaluate",
        description=(
            "Run the paper's incremental protocol (Sec. IV): in each session the "
            "demonstrations are added one by one in a seeded random order; after each "
            "addition every method is fitted and evaluated (its reference scored by the "
            "env's pose penalties, and one closed-loop episode). Rows go to "
            "OUT/leaderboard.csv as each unit finishes (a re-run skips rows already "
            "there), then OUT/summary.csv, OUT/statistics.csv and the plots are written."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    g = parser.add_argument_group("task")
    g.add_argument("--env", default=DEFAULT_ENV,
                   help="Gymnasium env id (lopal/CarTrack-v0, lopal/PipeTrace-v0, or one "
                        "registered by a --plugin)")
    g.add_argument("--track", type=scalar, default=None, metavar="SEED",
                   help="passed as the env's 'track' kwarg (car: the track seed); default: "
                        "the env's own default track, the one the shipped demos drive")
    g.add_argument("--env-kwarg", type=key_value, action="append", default=[],
                   metavar="KEY=VALUE",
                   help="extra gym.make kwarg (repeatable; VALUE parsed as JSON when it can "
                        "be, e.g. track_width=12 or pipe=3)")
    g.add_argument("--demos", type=Path, default=None, metavar="PATH",
                   help="folder of .npz demonstrations (lopal.load_demos); default: the "
                        "env's shipped set (lopal_envs.default_demos)")
    g = parser.add_argument_group("protocol")
    g.add_argument("--methods", nargs="+", default=list(DEFAULT_METHODS), metavar="METHOD",
                   help="registered method names (see --list-methods)")
    g.add_argument("--sessions", type=positive_int, default=3,
                   help="number of sessions (the paper: 50)")
    g.add_argument("--max-demos", type=positive_int, default=None, metavar="N",
                   help="largest training set (default: every demonstration)")
    g.add_argument("--seed", type=int, default=0,
                   help="base seed; session s orders the demos with default_rng([seed, s])")
    g.add_argument("--param", type=method_key_value, action="append", default=[],
                   metavar="METHOD.PARAM=VALUE",
                   help="fit parameter of one method (repeatable), e.g. lp-gmr+i.l_th=0.7 "
                        "or rlpd.checkpoint=runs/x/model.zip")
    g.add_argument("--policy-param", type=method_key_value, action="append", default=[],
                   metavar="METHOD.PARAM=VALUE",
                   help="parameter of one method's model.policy() (repeatable)")
    g.add_argument("--ref-points", type=positive_int, default=1000, metavar="M",
                   help="reference points, evenly spaced in phase, scored open loop")
    g.add_argument("--no-rollout", action="store_true",
                   help="skip the closed-loop episodes (open-loop reference metrics only)")
    g.add_argument("--rollout-max-steps", type=positive_int, default=None, metavar="N",
                   help="cut closed-loop episodes after N steps (default: the env's limit)")
    g.add_argument("--plugin", action="append", default=[], metavar="MODULE",
                   help="import MODULE first, here and in every worker (it may register "
                        "methods or envs); repeatable")
    g = parser.add_argument_group("execution and output")
    g.add_argument("--jobs", type=positive_int, default=1,
                   help="parallel worker processes (results do not depend on it)")
    g.add_argument("--out", type=Path, default=Path("results"), metavar="DIR",
                   help="output folder")
    g.add_argument("--no-plots", action="store_true", help="write no figures")
    g.add_argument("--plot-metric", default=PRIMARY_METRIC,
                   help="leaderboard column of the penalties-vs-demos figure and the "
                        "printed tables")
    g.add_argument("--band", choices=("iqr", "std"), default="iqr",
                   help="spread in the penalties-vs-demos figure: median + 25-75%% band, "
                        "or mean +- std")
    g.add_argument("--figure-session", type=int, default=0, metavar="S",
                   help="session whose training set the track figure shows")
    g.add_argument("--figure-demos", type=positive_int, default=2, metavar="N",
                   help="training-set size the track figure shows")
    g.add_argument("--stat-metrics", nargs="+", default=list(DEFAULT_STAT_METRICS),
                   metavar="COLUMN",
                   help="leaderboard columns compared with Wilcoxon tests per n_demos")
    g.add_argument("--bootstrap-resamples", type=positive_int, default=9999, metavar="N",
                   help="resamples of the rank-biserial bootstrap CI")
    g.add_argument("--no-progress", action="store_true", help="no progress bar")
    g.add_argument("--list-methods", action="store_true",
                   help="print the registered methods and exit")
    return parser


def _per_method(items, methods, parser, option) -> dict:
    out: dict = {}
    for method, param, value in items:
        if method not in methods:
            parser.error(f"{option} {method}.{param}: '{method}' is not among --methods "
                         f"({', '.join(methods)})")
        out.setdefault(method, {})[param] = value
    return out


def _load_demos(args, parser):
    import lopal_envs

    if args.demos is not None:
        if not args.demos.exists():
            parser.error(f"--demos {args.demos}: no such file or folder")
        return lopal.load_demos(args.demos), str(args.demos)
    try:
        folder = lopal_envs.default_demos_dir(args.env)
    except KeyError:
        parser.error(f"--env {args.env} has no shipped demonstrations: pass --demos PATH")
    if not folder.is_dir() or not any(folder.glob("*.npz")):
        parser.error(f"the shipped demonstrations of {args.env} are missing ({folder}): "
                     "pass --demos PATH")
    return lopal.load_demos(folder), "default"


def _pivot(rows, metric) -> list[dict]:
    """n_demos x method table of the session mean of ``metric`` + the demos' lines."""
    summary = statistics.summarize(rows, [metric], group_columns=("method", "n_demos"))
    demo = demo_metric_for(metric)
    by_n: dict[int, dict] = {}
    for s in summary:
        by_n.setdefault(int(s["n_demos"]), {"n_demos": int(s["n_demos"])})[s["method"]] = s["mean"]
    if demo is not None:
        for stat in ("mean", "min"):
            lines = statistics.summarize(rows, [f"{demo}_{stat}"], group_columns=("n_demos",))
            for s in lines:
                by_n[int(s["n_demos"])][f"demos ({stat})"] = s["mean"]
    return [by_n[n] for n in sorted(by_n)]


def _stats_pivot(stats_rows) -> list[dict]:
    """n_demos x method-pair table of ``"r (p)"`` cells."""
    by_n: dict[int, dict] = {}
    for s in stats_rows:
        cell = f"{s['r']:+.2f} ({s['p_value']:.3g})"
        by_n.setdefault(int(s["n_demos"]), {"n_demos": int(s["n_demos"])})[
            f"{s['method_a']} vs {s['method_b']}"] = cell
    return [by_n[n] for n in sorted(by_n)]


def _write_plots(args, config, demos, rows, out: Path) -> list[Path]:
    from lopal_envs.evaluation import plots
    from lopal_envs.evaluation.protocol import EnvCache

    written = []
    metrics = [args.plot_metric]
    if config.rollout and args.plot_metric != "rollout_penalty_fraction":
        metrics.append("rollout_penalty_fraction")
    for metric in metrics:
        fig = plots.plot_penalties_vs_demos(rows, metric, band=args.band,
                                            methods=list(config.methods))
        path = out / f"{metric}_vs_demos.png"
        fig.savefig(path, dpi=150)
        plots.plt.close(fig)
        written.append(path)
    session = min(args.figure_session, config.sessions - 1)
    n = min(args.figure_demos, len(config.n_demos_range(len(demos))))
    subset = [demos[i] for i in session_order(len(demos), config.seed, session)[:n]]
    references = {}
    for method in config.methods:
        try:
            with threadpool_limits(1):  # as in the protocol
                model = lopal.fit(subset, method, **config.method_params.get(method, {}))
        except Exception as exc:  # already reported by the protocol
            print(f"track figure: {method} skipped ({type(exc).__name__}: {exc})")
            continue
        if hasattr(model, "reference"):
            references[method] = model.reference(config.ref_points).poses
    envs = EnvCache(config.env_id, config.env_kwargs)
    try:
        fig = plots.plot_track(envs.any(), subset, references,
                               title=f"{config.env_id}: session {session}, {n} demonstration(s)")
    finally:
        envs.close()
    path = out / f"track_session{session}_n{n}.png"
    fig.savefig(path, dpi=150)
    plots.plt.close(fig)
    written.append(path)
    return written


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        import_plugins(args.plugin)
    except ImportError as exc:
        parser.error(str(exc))
    if args.list_methods:
        print("\n".join(lopal.available_methods()))
        return 0
    methods = [m.lower() for m in args.methods]
    # has_method imports only the plugins asked for: no torch for the default methods
    unknown = [m for m in methods if not lopal.has_method(m)]
    if unknown:
        parser.error(f"unknown method(s) {', '.join(unknown)}; "
                     f"available: {', '.join(lopal.available_methods())}")
    if len(set(methods)) != len(methods):
        parser.error(f"--methods repeats a name: {' '.join(methods)}")
    env_kwargs = dict(args.env_kwarg)
    if args.track is not None:
        env_kwargs["track"] = args.track
    import gymnasium as gym

    import lopal_envs  # noqa: F401  (registers the env ids)

    if args.env not in gym.registry:
        parser.error(f"unknown env id '{args.env}'; registered lopal envs: "
                     f"{', '.join(sorted(e for e in gym.registry if e.startswith('lopal')))}")
    try:
        demos, label = _load_demos(args, parser)
    except lopal.DemonstrationError as exc:
        parser.error(f"bad demonstrations: {exc}")
    recorded = {json.dumps(d.meta["track"]) for d in demos if "track" in d.meta}
    if "track" in env_kwargs and recorded and recorded != {json.dumps(env_kwargs["track"])}:
        print(f"warning: the demonstrations were recorded on track(s) {', '.join(recorded)}, "
              f"not on --track {json.dumps(env_kwargs['track'])}: their penalties do not "
              "describe this track", file=sys.stderr)
    config = EvaluationConfig(
        env_id=args.env, env_kwargs=env_kwargs, methods=tuple(methods),
        sessions=args.sessions, max_demos=args.max_demos, seed=args.seed,
        method_params=_per_method(args.param, methods, parser, "--param"),
        policy_params=_per_method(args.policy_param, methods, parser, "--policy-param"),
        ref_points=args.ref_points, rollout=not args.no_rollout,
        rollout_max_steps=args.rollout_max_steps, demos_label=label,
        plugins=tuple(args.plugin),
    )
    if args.plot_metric not in COLUMNS:
        parser.error(f"--plot-metric {args.plot_metric} is not a leaderboard column")
    bad = [m for m in args.stat_metrics if m not in COLUMNS]
    if bad:
        parser.error(f"--stat-metrics: not leaderboard columns: {', '.join(bad)}")

    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    board = out / "leaderboard.csv"
    n_units = config.sessions * len(config.n_demos_range(len(demos)))
    print(f"{config.env_id}: {len(demos)} demos ({label}), {config.sessions} session(s) x "
          f"{len(config.n_demos_range(len(demos)))} training-set sizes = {n_units} units, "
          f"methods {' '.join(methods)}; jobs {args.jobs}; leaderboard {board}")
    start = time.perf_counter()
    try:
        failures = run_protocol(config, demos, board, jobs=args.jobs,
                                progress=not args.no_progress)
    except leaderboard.LeaderboardError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    elapsed = time.perf_counter() - start
    print(f"protocol done in {elapsed:.1f} s")

    wanted = set(planned_keys(config, len(demos)))
    rows = [r for r in leaderboard.read_rows(board)
            if leaderboard.row_key(r, KEY_COLUMNS) in wanted]
    summary = statistics.summarize(rows, SUMMARY_METRICS)
    leaderboard.write_csv(out / "summary.csv", summary,
                          ["env", "track", "method", "n_demos", "metric", "n", "mean", "std",
                           "median", "q25", "q75"])
    group = ["env", "track", "n_demos"]
    stats_rows = []
    for metric in args.stat_metrics:
        stats_rows += statistics.compare_methods(
            rows, metric, group_columns=group, methods=list(methods),
            n_resamples=args.bootstrap_resamples, seed=args.seed)
    leaderboard.write_csv(out / "statistics.csv", stats_rows,
                          group + statistics.STATISTICS_COLUMNS)

    print(f"\nmean {args.plot_metric} over sessions (summary: {out / 'summary.csv'})")
    pivot = _pivot(rows, args.plot_metric)
    columns = ["n_demos"] + [m for m in methods if any(m in p for p in pivot)] \
        + [c for c in ("demos (mean)", "demos (min)") if any(c in p for p in pivot)]
    print(statistics.format_table(pivot, columns))
    table = _stats_pivot([s for s in stats_rows if s["metric"] == args.plot_metric])
    if table:
        print(f"\nWilcoxon signed-rank on {args.plot_metric} per n_demos, paired over "
              f"sessions: rank-biserial r (p); r < 0: the first method has fewer; CIs and "
              f"other metrics in {out / 'statistics.csv'}")
        print(statistics.format_table(table, list(table[0])))
    if not args.no_plots and rows:
        for path in _write_plots(args, config, demos, rows, out):
            print(f"wrote {path}")
    if failures:
        print(f"\n{len(failures)} method fit(s) failed (not written; a re-run retries them):",
              file=sys.stderr)
        for f in failures:
            print(f"  {f}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
