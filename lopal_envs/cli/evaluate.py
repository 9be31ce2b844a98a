"""``lopal-evaluate``: the paper's incremental protocol -> leaderboard CSV, statistics, plots.

Example (the README's main job, a few minutes on 2 cores)::

    lopal-evaluate --env lopal/CarTrack-v0 --out results

the paper's 50 sessions on 2 processes, and the pipe study's six datasets of four::

    lopal-evaluate --sessions 50 --jobs 2 --out results
    lopal-evaluate --env lopal/PipeTrace-v0 --dataset-size 4 --jobs 2 --out results/pipe

and the same on a Ray cluster (``docs/cluster.md``)::

    lopal-evaluate --sessions 50 --backend ray --address auto --out results
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from threadpoolctl import threadpool_limits

import lopal
from lopal.alignment import check_demos
from lopal_envs.cli.arguments import (
    OneLineParser,
    check_env,
    check_output_folder,
    folder_path,
    key_value,
    method_key_value,
    nonnegative_int,
    one_line,
    positive_int,
    report_failures,
    scalar,
)
from lopal_envs.cli.backend import add_backend_options, backend_session, open_backend
from lopal_envs.cli.faults import one_line_faults
from lopal_envs.cli.params import check_method_params
from lopal_envs.demo_checks import check_demos_for_env, task_differences
from lopal_envs.experiments import leaderboard, statistics
from lopal_envs.experiments.lfd import (
    DEFAULT_METHODS,
    EvaluationConfig,
    LfDStudy,
    VideoOptions,
    import_plugins,
    session_order,
)
from lopal_envs.experiments.metrics import demo_metric_for, study_metrics
from lopal_envs.render_details import DETAILS

__all__ = ["build_parser", "main"]

DEFAULT_ENV = "lopal/CarTrack-v0"
PRIMARY_METRIC = "ref_penalty_path_fraction"
OUTPUT_FILES = ("leaderboard.csv", "summary.csv", "statistics.csv", "failures.log")


def _metrics(flag: str) -> list[str]:
    return [m.name for m in study_metrics("lfd") if getattr(m, flag)]


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="lopal-evaluate",
        description=(
            "Run the paper's incremental protocol (Sec. IV): in each session the "
            "demonstrations are added one by one in a seeded random order (or, with "
            "--dataset-size, disjoint datasets are grown one by one); after each "
            "addition every method is fitted and evaluated (its reference scored by the "
            "env's pose penalties, and one closed-loop episode). Rows go to "
            "OUT/leaderboard.csv as each unit finishes (a re-run, or another run on the "
            "same OUT at the same time, skips rows already there), then OUT/summary.csv, "
            "OUT/statistics.csv and the plots are written."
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
    g.add_argument("--sessions", type=positive_int, default=None,
                   help="number of sessions (the paper: 50); default 3, or every dataset "
                        "with --dataset-size")
    g.add_argument("--dataset-size", type=positive_int, default=None, metavar="K",
                   help="sessions are disjoint datasets of K demos, each grown one by one "
                        "(the pipe study: six datasets of four, --dataset-size 4); default: "
                        "every session orders all demos")
    g.add_argument("--max-demos", type=positive_int, default=None, metavar="N",
                   help="largest training set (default: every demonstration)")
    g.add_argument("--seed", type=nonnegative_int, default=0,
                   help="base seed; session s orders the demos with default_rng([seed, s])")
    g.add_argument("--param", type=method_key_value, action="append", default=[],
                   metavar="METHOD.PARAM=VALUE",
                   help="fit parameter of one method (repeatable), e.g. lp-gmr+i.l_th=0.7 "
                        "or rlpd.checkpoint=runs/x/model.zip")
    g.add_argument("--preset", choices=("default", "paper"), default="default",
                   help="parameters of the four LOPAL methods: the project's defaults, or "
                        "the paper's method as written (Table I included; "
                        "docs/fidelity.md); --param overrides it")
    g.add_argument("--policy-param", type=method_key_value, action="append", default=[],
                   metavar="METHOD.PARAM=VALUE",
                   help="parameter of one method's model.policy() (repeatable)")
    g.add_argument("--ref-points", type=positive_int, default=1000, metavar="M",
                   help="reference points (>= 2), evenly spaced in phase, scored open loop")
    g.add_argument("--no-rollout", action="store_true",
                   help="skip the closed-loop episodes (open-loop reference metrics only)")
    g.add_argument("--rollout-max-steps", type=positive_int, default=None, metavar="N",
                   help="cut closed-loop episodes after N steps (default: the env's limit)")
    g.add_argument("--plugin", action="append", default=[], metavar="MODULE",
                   help="import MODULE first, here and in every worker (it may register "
                        "methods or envs); repeatable")
    g = parser.add_argument_group("execution and output")
    g.add_argument("--jobs", type=positive_int, default=None,
                   help="parallel worker processes (default: the cores available; results "
                        "do not depend on it)")
    add_backend_options(g)
    g.add_argument("--out", type=folder_path, default=Path("results"), metavar="DIR",
                   help="output folder")
    g.add_argument("--benchmark", choices=("imperfection",), default=None,
                   help="run a registered benchmark into --out instead of the protocol on "
                        "--demos (imperfection: docs/imperfection.md; uses --out, --jobs, "
                        "--backend, --no-progress)")
    g.add_argument("--no-plots", action="store_true", help="write no figures")
    g.add_argument("--videos", type=nonnegative_int, default=0, metavar="N",
                   help="film every method's closed-loop episode of the first N units to "
                        "OUT/videos/<method>_session<s>_n<n>.mp4 (needs the [video] extra)")
    g.add_argument("--video-fps", type=float, default=10.0, metavar="FPS",
                   help="frame rate of the videos")
    g.add_argument("--video-speed", type=float, default=8.0, metavar="X",
                   help="playback speed of the videos (x real time)")
    g.add_argument("--video-detail", choices=DETAILS, default="fast",
                   help="the pipe's frames: 'fast' draws the robot's collision meshes over a "
                        "scene drawn once, 'full' the visual meshes every frame (~7x a "
                        "frame's cost; the car has one detail)")
    g.add_argument("--plot-metric", default=PRIMARY_METRIC,
                   help="leaderboard column of the first penalties-vs-demos figure and the "
                        f"printed tables (the others plotted: {', '.join(_metrics('plot'))})")
    g.add_argument("--band", choices=("iqr", "std"), default="iqr",
                   help="spread in the penalties-vs-demos figure: median + 25-75%% band, "
                        "or mean +- std")
    g.add_argument("--figure-session", type=nonnegative_int, default=0, metavar="S",
                   help="session whose training set the track figure shows")
    g.add_argument("--figure-demos", type=positive_int, default=None, metavar="N",
                   help="training-set size the track figure shows, at most the largest "
                        "(default: 2, or the largest if smaller)")
    g.add_argument("--stat-metrics", nargs="+", default=_metrics("compare"),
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


def _with_preset(method_params: dict, methods, preset: str) -> dict:
    """``preset`` added to the fit parameters of the LOPAL methods among ``methods``
    (the default preset adds nothing: rows keep the keys they always had)."""
    from lopal.methods import METHODS

    if preset == "default":
        return method_params
    return {**method_params, **{m: {"preset": preset, **method_params.get(m, {})}
                                for m in methods if m in METHODS}}


def _load_demos(args, parser):
    import lopal_envs

    if args.demos is not None:
        if not args.demos.exists():
            parser.error(f"--demos {args.demos}: no such file or folder")
        source, label = args.demos, str(args.demos)
    else:
        try:
            source = lopal_envs.default_demos_dir(args.env)
        except KeyError:
            parser.error(f"--env {args.env} has no shipped demonstrations: pass --demos PATH")
        if not source.is_dir() or not any(source.glob("*.npz")):
            parser.error(f"the shipped demonstrations of {args.env} are missing ({source}): "
                         "pass --demos PATH")
        label = "default"
    try:
        return lopal.load_demos(source), label
    except lopal.DemonstrationError as exc:
        parser.error(f"--demos: {one_line(exc)}")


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


def _plot_metrics(args, config) -> list[str]:
    metrics = [args.plot_metric] + [m for m in _metrics("plot") if m != args.plot_metric]
    return [m for m in metrics if config.rollout or not m.startswith("rollout_")]


def _write_plots(args, study: LfDStudy, rows, out: Path) -> list[Path]:
    from lopal_envs.experiments import plots
    from lopal_envs.experiments.contract import make_study_env

    config, demos = study.config, study.demos
    written = []
    for metric in _plot_metrics(args, config):
        fig = plots.plot_penalties_vs_demos(rows, metric, band=args.band,
                                            methods=list(config.methods))
        path = out / f"{metric}_vs_demos.png"
        fig.savefig(path, dpi=150)
        plots.plt.close(fig)
        written.append(path)
    session, n = args.figure_session, args.figure_demos
    subset = [demos[i] for i in session_order(len(demos), config.seed, session,
                                              config.dataset_size)[:n]]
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
    env = make_study_env(config.env_id, config.env_kwargs)
    try:
        fig = plots.plot_track(env, subset, references,
                               title=f"{config.env_id}: session {session}, {n} demonstration(s)")
    finally:
        env.close()
    path = out / f"track_session{session}_n{n}.png"
    fig.savefig(path, dpi=150)
    plots.plt.close(fig)
    written.append(path)
    return written


def _validate(args, parser) -> tuple[LfDStudy, list[str]]:
    """Every argument and file, checked before anything runs or is written."""
    try:
        import_plugins(args.plugin)
    except ImportError as exc:
        parser.error(one_line(exc))
    methods = [m.lower() for m in args.methods]
    # has_method imports only the plugins asked for: no torch for the default methods
    unknown = [m for m in methods if not lopal.has_method(m)]
    if unknown:
        parser.error(f"unknown method(s) {', '.join(unknown)}; "
                     f"available: {', '.join(lopal.available_methods())}")
    if len(set(methods)) != len(methods):
        parser.error(f"--methods repeats a name: {' '.join(methods)}")
    if args.ref_points < 2:
        parser.error(f"--ref-points must be >= 2 (a reference needs two points), got "
                     f"{args.ref_points}")
    env_kwargs = dict(args.env_kwarg)
    if args.track is not None:
        if "track" in env_kwargs:
            parser.error(f"--track {args.track} and --env-kwarg track="
                         f"{json.dumps(env_kwargs['track'])}: give the track once")
        env_kwargs["track"] = args.track
    check_env(parser, args.env, env_kwargs,
              option="--track / --env-kwarg" if args.track is not None else "--env-kwarg")
    check_output_folder(parser, args.out, files=OUTPUT_FILES)
    columns = leaderboard.Schema.for_study("lfd", ()).columns
    if args.plot_metric not in columns:
        parser.error(f"--plot-metric {args.plot_metric} is not a leaderboard column")
    bad = [m for m in args.stat_metrics if m not in columns]
    if bad:
        parser.error(f"--stat-metrics: not leaderboard columns: {', '.join(bad)}")
    demos, label = _load_demos(args, parser)
    try:
        check_demos_for_env(demos, args.env, env_kwargs)
        check_demos(demos)
    except lopal.DemonstrationError as exc:
        parser.error(f"--demos: {one_line(exc)}")
    differences = task_differences(demos, args.env, env_kwargs)
    if differences:  # a study of its own (taught on one track, scored on another): go on
        print(f"warning: the demonstrations were recorded on another task than the env's "
              f"({'; '.join(differences)}): the methods are scored on the env's, the "
              "demonstrations' own penalties describe theirs", file=sys.stderr)
    method_params = _per_method(args.param, methods, parser, "--param")
    policy_params = _per_method(args.policy_param, methods, parser, "--policy-param")
    check_method_params(parser, "--param", method_params)
    check_method_params(parser, "--policy-param", policy_params, policy=True)
    try:
        config = EvaluationConfig(
            env_id=args.env, env_kwargs=env_kwargs, methods=tuple(methods),
            sessions=args.sessions, max_demos=args.max_demos, seed=args.seed,
            method_params=_with_preset(method_params, methods, args.preset),
            policy_params=policy_params,
            ref_points=args.ref_points, rollout=not args.no_rollout,
            rollout_max_steps=args.rollout_max_steps, demos_label=label,
            dataset_size=args.dataset_size, plugins=tuple(args.plugin),
            videos=VideoOptions(units=args.videos, fps=args.video_fps,
                                speed=args.video_speed, detail=args.video_detail))
        study = LfDStudy(config, tuple(demos))
    except ValueError as exc:
        parser.error(one_line(exc))
    if args.videos:
        import importlib.util

        if importlib.util.find_spec("imageio_ffmpeg") is None:
            parser.error('--videos needs imageio-ffmpeg: pip install -e ".[video]"')
    sessions = config.n_sessions(len(demos))
    if args.figure_session >= sessions:
        parser.error(f"--figure-session {args.figure_session}: the run has sessions "
                     f"0..{sessions - 1}")
    sizes = len(config.n_demos_range(len(demos)))
    if args.figure_demos is None:
        args.figure_demos = min(2, sizes)
    elif args.figure_demos > sizes:
        parser.error(f"--figure-demos {args.figure_demos}: the run's training sets have "
                     f"1..{sizes} demonstration(s)")
    return study, methods


@one_line_faults("lopal-evaluate", interrupted="rows written so far are kept, a re-run "
                                                "resumes")
def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.list_methods:
        try:
            import_plugins(args.plugin)
        except ImportError as exc:
            parser.error(one_line(exc))
        print("\n".join(lopal.available_methods()))
        return 0
    if args.benchmark == "imperfection":
        from lopal_envs.experiments.imperfection import study as imperfection

        backend = open_backend(parser, args.backend, jobs=args.jobs, address=args.address)
        with backend_session(backend):
            return imperfection.main(args.out, backend=backend,
                                     progress=not args.no_progress)
    study, methods = _validate(args, parser)
    config, demos = study.config, study.demos
    backend = open_backend(parser, args.backend, jobs=args.jobs, address=args.address)

    from lopal_envs.experiments.runner import run_study, study_rows

    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    board = out / "leaderboard.csv"
    n_sizes = len(config.n_demos_range(len(demos)))
    n_units = config.n_sessions(len(demos)) * n_sizes
    print(f"{config.env_id}: {len(demos)} demos ({config.demos_label}, set {study.demo_set}), "
          f"{config.n_sessions(len(demos))} session(s) x {n_sizes} training-set sizes = "
          f"{n_units} units, methods {' '.join(methods)}; backend {args.backend} "
          f"({backend.capacity} worker(s)); leaderboard {board}")
    start = time.perf_counter()
    try:
        with backend_session(backend):
            failures = run_study(study, board, backend=backend, progress=not args.no_progress)
        rows = study_rows(study, board)
    except leaderboard.LeaderboardError as exc:
        print(f"lopal-evaluate: error: {one_line(exc)}", file=sys.stderr)
        return 2
    elapsed = time.perf_counter() - start
    print(f"protocol done in {elapsed:.1f} s")

    summary_metrics = [m.name for m in study_metrics("lfd") if m.summary]
    summary = statistics.summarize(rows, summary_metrics,
                                   group_columns=("env", "env_kwargs", "method", "n_demos"))
    leaderboard.write_csv(out / "summary.csv", summary,
                          ["env", "env_kwargs", "method", "n_demos", "metric", "n", "mean",
                           "std", "median", "q25", "q75"])
    group = ["env", "env_kwargs", "n_demos"]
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
        for path in _write_plots(args, study, rows, out):
            print(f"wrote {path}")
    return report_failures(failures, out)


if __name__ == "__main__":
    sys.exit(main())
