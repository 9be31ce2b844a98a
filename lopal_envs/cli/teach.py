"""``lopal-teach``: the teaching study of Sec. V (Algorithm 2) with simulated participants.

Example (the default protocol: 4 modes x 8 participants x 3 trials on 2 processes)::

    lopal-teach --jobs 2 --out runs/teach

and a quick look at one participant::

    lopal-teach --modes lopal sa-gmr --participants P1 --trials 1 --out runs/quick

and on a Ray cluster (``docs/cluster.md``)::

    lopal-teach --backend ray --address auto --out runs/teach
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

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
)
from lopal_envs.cli.backend import add_backend_options, backend_session, open_backend
from lopal_envs.cli.faults import one_line_faults
from lopal_envs.cli.params import check_method_params
from lopal_envs.experiments import leaderboard, statistics

__all__ = ["build_parser", "main"]

ARBITRATION_OPTIONS = (("a", "wrench_a"), ("b", "wrench_b"), ("c", "wrench_c"),
                       ("r_plus", "r_plus"), ("r_minus", "r_minus"),
                       ("r_q_minus", "r_q_minus"), ("rise_on", "rise_on"))
OUTPUT_FILES = ("leaderboard.csv", "summary.csv", "statistics.csv", "claims.csv",
                "failures.log")


def build_parser() -> argparse.ArgumentParser:
    from lopal_envs.experiments.teaching.config import HUMAN, TEACHING_MODES
    from lopal_envs.pipe.user import PARTICIPANTS

    parser = OneLineParser(
        prog="lopal-teach",
        description=(
            "Incremental teaching on lopal/PipeTrace-v0 (Sec. V, Algorithm 2): for every "
            "teaching mode and simulated participant, start from the same low-performance "
            "demonstration, run TRIALS teaching trials (the robot executes the current "
            "model under shared autonomy and the participant corrects it; in gc the "
            "participant demonstrates alone), refit after each, and score the model's "
            "autonomous execution after each. Rows go to OUT/leaderboard.csv as units "
            "finish (a re-run, or another run on the same OUT, skips rows already "
            "there), then OUT/summary.csv, OUT/statistics.csv, OUT/claims.csv and the "
            "plots."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    g = parser.add_argument_group("protocol")
    g.add_argument("--modes", nargs="+", default=list(TEACHING_MODES),
                   choices=list(TEACHING_MODES), metavar="MODE",
                   help=f"teaching modes ({', '.join(TEACHING_MODES)})")
    g.add_argument("--participants", nargs="+", default=list(PARTICIPANTS),
                   choices=[*PARTICIPANTS, HUMAN], metavar="NAME",
                   help=f"simulated participants ({', '.join(PARTICIPANTS)}), or '{HUMAN}': "
                        "you, guiding the robot with the mouse in the pipe env's window "
                        "(drag the handle; space pause, r restart, Enter keep the trial, "
                        "q quit; the red LED asks for a correction)")
    g.add_argument("--trials", type=positive_int, default=3,
                   help="teaching trials per participant and mode (the paper: 3)")
    g.add_argument("--seed", type=nonnegative_int, default=0, help="base seed of every episode")
    g.add_argument("--pipe", type=nonnegative_int, default=0, metavar="SEED",
                   help="pipe of lopal/PipeTrace-v0 (its 'pipe' kwarg)")
    g.add_argument("--env-kwarg", type=key_value, action="append", default=[],
                   metavar="KEY=VALUE",
                   help="extra gym.make kwarg of the pipe env (repeatable), e.g. "
                        "n_substeps=1 for the paper's 1 kHz control loop")
    g.add_argument("--initial-demo", type=Path, default=None, metavar="NPZ",
                   help="initial low-performance demonstration; default: recorded once "
                        "per run from a careless instructor in gravity compensation")
    g.add_argument("--gc-method", default="lp-gmr+i", metavar="METHOD",
                   help="learner scoring the data collected in gc mode")
    g.add_argument("--param", type=method_key_value, action="append", default=[],
                   metavar="METHOD.PARAM=VALUE",
                   help="fit parameter of a learner (repeatable), e.g. gmr.n_components=20")
    g.add_argument("--preset", choices=("default", "paper"), default="default",
                   help="parameters of the learners: the project's defaults, or the paper's "
                        "method as written (Table I; docs/fidelity.md); --param overrides it")
    g.add_argument("--max-steps", type=positive_int, default=None, metavar="N",
                   help="cut every episode after N steps (default: the env's limit, 2000)")
    g.add_argument("--countdown", type=float, default=3.0, metavar="S",
                   help=f"seconds shown before each trial of '{HUMAN}' starts")
    g.add_argument("--stall-time", type=float, default=2.0, metavar="S",
                   help="end an episode once the progress has not grown for S seconds "
                        "(0: never)")
    g = parser.add_argument_group("autonomy arbitration (eq. 7-9; default: Table I)")
    g.add_argument("--wrench-a", type=float, default=None, metavar="N",
                   help="eq. 7 'a': width of the activation (Table I: 10)")
    g.add_argument("--wrench-b", type=float, default=None, metavar="N",
                   help="eq. 7 'b': dead zone (Table I: 3)")
    g.add_argument("--wrench-c", type=float, default=None, metavar="C",
                   help="eq. 7 'c': tolerance shape (Table I: 0.434, i.e. eps = 0.001)")
    g.add_argument("--r-plus", type=float, default=None,
                   help="eq. 9 r+ per 1 kHz step, in (0, 1] (Table I: 0.03)")
    g.add_argument("--r-minus", type=float, default=None,
                   help="eq. 9 r- per 1 kHz step (Table I: 0.002)")
    g.add_argument("--r-q-minus", type=float, default=None,
                   help="eq. 9 r-_q per 1 kHz step (Table I: 0.02)")
    g.add_argument("--rise-on", choices=("wrench", "state"), default=None,
                   help="eq. 9 rise test: alpha_w rose ('wrench', the paper) or alpha_w "
                        "above alpha_h ('state')")
    g = parser.add_argument_group("execution and output")
    g.add_argument("--jobs", type=positive_int, default=None,
                   help="parallel worker processes (default: the cores available; results "
                        "do not depend on it)")
    add_backend_options(g)
    g.add_argument("--out", type=folder_path, default=Path("runs/teach"), metavar="DIR",
                   help="output folder")
    g.add_argument("--no-plots", action="store_true", help="write no figures")
    g.add_argument("--bootstrap-resamples", type=positive_int, default=9999, metavar="N",
                   help="resamples of the rank-biserial bootstrap CI")
    g.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def _validate(args, parser):
    """Every argument and file, checked before anything runs or is written."""
    import lopal
    from lopal.methods import METHODS
    from lopal_envs.experiments.teaching.config import ENV_ID, TeachingConfig

    method_params: dict = {}
    for method, param, value in args.param:
        method_params.setdefault(method, {})[param] = value
    unknown = [m for m in method_params if not lopal.has_method(m)]
    if unknown:
        parser.error(f"--param {unknown[0]}...: unknown method '{unknown[0]}'")
    check_method_params(parser, "--param", method_params)
    if args.preset != "default":  # every learner of the study that is a LOPAL method
        for method in METHODS:
            method_params[method] = {"preset": args.preset, **method_params.get(method, {})}
    arbitration = {key: getattr(args, name) for key, name in ARBITRATION_OPTIONS
                   if getattr(args, name) is not None}
    from lopal_envs.experiments.teaching.config import HUMAN

    if HUMAN in args.participants:
        import os

        if not os.environ.get("DISPLAY"):
            parser.error(f"--participants {HUMAN}: needs a display (DISPLAY is not set)")
        if args.jobs not in (None, 1) or args.backend != "local":
            parser.error(f"--participants {HUMAN}: runs in this process (--jobs 1, "
                         "--backend local)")
        args.jobs = 1
    if not (math.isfinite(args.countdown) and 0 <= args.countdown <= 60):
        parser.error(f"--countdown must lie in [0, 60] s, got {args.countdown}")
    if args.stall_time < 0:
        parser.error(f"--stall-time must be >= 0 (0: never), got {args.stall_time}")
    env_kwargs = {"pipe": args.pipe, **dict(args.env_kwarg)}
    if "user" in env_kwargs:
        parser.error("--env-kwarg user=...: the user is set per participant")
    try:
        config = TeachingConfig(
            env_kwargs=env_kwargs, modes=tuple(dict.fromkeys(args.modes)),
            participants=tuple(dict.fromkeys(args.participants)), trials=args.trials,
            seed=args.seed, gc_method=args.gc_method.lower(), method_params=method_params,
            arbitration=arbitration, max_steps=args.max_steps,
            stall_time=args.stall_time or None)
    except ValueError as exc:
        parser.error(one_line(exc))
    check_env(parser, ENV_ID, env_kwargs, option="--pipe / --env-kwarg")
    check_output_folder(parser, args.out, files=OUTPUT_FILES)
    initial = None
    if args.initial_demo is not None:
        if not args.initial_demo.is_file():
            parser.error(f"--initial-demo {args.initial_demo}: no such file")
        from lopal.alignment import check_demos
        from lopal_envs.demo_checks import check_demos_for_env

        try:
            initial = lopal.Demonstration.load(args.initial_demo)
            check_demos_for_env([initial], ENV_ID, env_kwargs)
            check_demos([initial])
        except lopal.DemonstrationError as exc:
            parser.error(f"--initial-demo: {one_line(exc)}")
    return config, initial


@one_line_faults("lopal-teach", interrupted="rows written so far are kept, a re-run resumes")
def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    config, initial = _validate(args, parser)
    backend = open_backend(parser, args.backend, jobs=args.jobs, address=args.address)
    from lopal_envs.experiments.teaching.analysis import CLAIM_COLUMNS, write_reports
    from lopal_envs.experiments.teaching.run import run_teaching

    args.out.mkdir(parents=True, exist_ok=True)
    label = "generated" if args.initial_demo is None else str(args.initial_demo)
    start = time.perf_counter()
    try:
        with backend_session(backend):
            rows, failures = run_teaching(config, args.out, initial=initial,
                                          initial_label=label, backend=backend,
                                          progress=not args.no_progress,
                                          countdown=args.countdown)
    except leaderboard.LeaderboardError as exc:
        print(f"lopal-teach: error: {one_line(exc)}", file=sys.stderr)
        return 2
    elapsed = time.perf_counter() - start
    reports = write_reports(rows, config.modes, args.out, plots=not args.no_plots,
                            n_resamples=args.bootstrap_resamples)
    table = [s for s in reports["summary"]
             if s["metric"] in ("performance", "user_energy", "user_peak_force",
                                "user_correction_time")]
    print(statistics.format_table(table, ["mode", "trial", "metric", "n", "mean", "std"]))
    if reports["claims"]:
        print(f"\nThe paper's claims (Sec. V-C), measured (with the paper's figures in "
              f"{args.out / 'claims.csv'}):")
        print(statistics.format_table(reports["claims"],
                                      [c for c in CLAIM_COLUMNS if c != "paper"]))
    print(f"\n{len(rows)} rows in {args.out / 'leaderboard.csv'} ({elapsed:.0f} s)")
    return report_failures(failures, args.out)


if __name__ == "__main__":
    sys.exit(main())
