"""``lopal-teach``: the teaching study of Sec. V (Algorithm 2) with simulated participants.

Example (the default protocol: 4 modes x 8 participants x 3 trials on 2 processes)::

    lopal-teach --jobs 2 --out runs/teach

and a quick look at one participant::

    lopal-teach --modes lopal sa-gmr --participants P1 --trials 1 --out runs/quick
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from lopal_envs.cli.arguments import method_key_value, positive_int
from lopal_envs.evaluation import leaderboard, statistics

__all__ = ["build_parser", "main"]

SUMMARY_METRICS = ["performance", "user_energy", "user_peak_force", "user_correction_time",
                   "trial_performance", "trial_duration", "trial_mean_compliance",
                   "trial_led_time", "trial_max_gap", "auto_progress"]
ARBITRATION_OPTIONS = (("a", "wrench_a"), ("b", "wrench_b"), ("c", "wrench_c"),
                       ("r_plus", "r_plus"), ("r_minus", "r_minus"),
                       ("r_q_minus", "r_q_minus"), ("rise_on", "rise_on"))


def build_parser() -> argparse.ArgumentParser:
    from lopal_envs.pipe.user import PARTICIPANTS
    from lopal_envs.teaching import TEACHING_MODES

    parser = argparse.ArgumentParser(
        prog="lopal-teach",
        description=(
            "Incremental teaching on lopal/PipeTrace-v0 (Sec. V, Algorithm 2): for every "
            "teaching mode and simulated participant, start from the same low-performance "
            "demonstration, run TRIALS teaching trials (the robot executes the current "
            "model under shared autonomy and the participant corrects it; in gc the "
            "participant demonstrates alone), refit after each, and score the model's "
            "autonomous execution after each. Rows go to OUT/leaderboard.csv as trials "
            "finish (a re-run resumes), then OUT/summary.csv, OUT/statistics.csv, "
            "OUT/claims.csv and the plots."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    g = parser.add_argument_group("protocol")
    g.add_argument("--modes", nargs="+", default=list(TEACHING_MODES),
                   choices=list(TEACHING_MODES), metavar="MODE",
                   help=f"teaching modes ({', '.join(TEACHING_MODES)})")
    g.add_argument("--participants", nargs="+", default=list(PARTICIPANTS),
                   choices=list(PARTICIPANTS), metavar="NAME",
                   help=f"simulated participants ({', '.join(PARTICIPANTS)})")
    g.add_argument("--trials", type=positive_int, default=3,
                   help="teaching trials per participant and mode (the paper: 3)")
    g.add_argument("--seed", type=int, default=0, help="base seed of every episode")
    g.add_argument("--pipe", type=int, default=0, metavar="SEED",
                   help="pipe of lopal/PipeTrace-v0 (its 'pipe' kwarg)")
    g.add_argument("--initial-demo", type=Path, default=None, metavar="NPZ",
                   help="initial low-performance demonstration; default: recorded once "
                        "per run from a careless instructor in gravity compensation")
    g.add_argument("--gc-method", default="lp-gmr+i", metavar="METHOD",
                   help="learner scoring the data collected in gc mode")
    g.add_argument("--param", type=method_key_value, action="append", default=[],
                   metavar="METHOD.PARAM=VALUE",
                   help="fit parameter of a learner (repeatable), e.g. gmr.n_components=20")
    g.add_argument("--max-steps", type=positive_int, default=None, metavar="N",
                   help="cut every episode after N steps (default: the env's limit, 2000)")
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
                   help="eq. 9 r+ per 1 kHz step (Table I: 0.03)")
    g.add_argument("--r-minus", type=float, default=None,
                   help="eq. 9 r- per 1 kHz step (Table I: 0.002)")
    g.add_argument("--r-q-minus", type=float, default=None,
                   help="eq. 9 r-_q per 1 kHz step (Table I: 0.02)")
    g.add_argument("--rise-on", choices=("wrench", "state"), default=None,
                   help="eq. 9 rise test: alpha_w rose ('wrench', the paper) or alpha_w "
                        "above alpha_h ('state')")
    g = parser.add_argument_group("execution and output")
    g.add_argument("--jobs", type=positive_int, default=1,
                   help="parallel worker processes (results do not depend on it)")
    g.add_argument("--out", type=Path, default=Path("runs/teach"), metavar="DIR",
                   help="output folder")
    g.add_argument("--no-plots", action="store_true", help="write no figures")
    g.add_argument("--bootstrap-resamples", type=positive_int, default=9999, metavar="N",
                   help="resamples of the rank-biserial bootstrap CI")
    g.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def config_from_args(args, parser):
    from lopal_envs.teaching import TeachingConfig

    method_params: dict = {}
    for method, param, value in args.param:
        method_params.setdefault(method, {})[param] = value
    arbitration = {key: getattr(args, name) for key, name in ARBITRATION_OPTIONS
                   if getattr(args, name) is not None}
    if args.initial_demo is not None and not args.initial_demo.is_file():
        parser.error(f"--initial-demo {args.initial_demo}: no such file")
    try:
        return TeachingConfig(
            env_kwargs={"pipe": args.pipe}, modes=tuple(dict.fromkeys(args.modes)),
            participants=tuple(dict.fromkeys(args.participants)), trials=args.trials,
            seed=args.seed, gc_method=args.gc_method, method_params=method_params,
            arbitration=arbitration, max_steps=args.max_steps,
            initial_demo=None if args.initial_demo is None else str(args.initial_demo),
            stall_time=args.stall_time or None)
    except ValueError as exc:
        parser.error(str(exc))


def write_reports(rows, config, out: Path, *, plots: bool = True,
                  n_resamples: int = 9999) -> dict:
    """summary.csv, statistics.csv, claims.csv and the plots of a finished run."""
    from lopal_envs.teaching import STAT_COLUMNS, check_claims, plot_teaching, teaching_statistics

    summary = statistics.summarize(rows, SUMMARY_METRICS, group_columns=("mode", "trial"))
    leaderboard.write_csv(out / "summary.csv", summary,
                          ["mode", "trial", "metric", "n", "mean", "std", "median", "q25",
                           "q75"])
    stats = teaching_statistics(rows, config.modes, n_resamples=n_resamples)
    leaderboard.write_csv(out / "statistics.csv", stats, STAT_COLUMNS)
    claims = check_claims(stats)
    claim_columns = ["claim", "median_low", "median_high", "r", "ci_low", "ci_high",
                     "p_value", "n_pairs", "direction", "holds"]
    leaderboard.write_csv(out / "claims.csv", claims, claim_columns)
    figures = plot_teaching(rows, config.modes, out) if plots else []
    return {"summary": summary, "statistics": stats, "claims": claims,
            "claim_columns": claim_columns, "figures": figures}


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    config = config_from_args(args, parser)
    from lopal_envs.teaching import UnitFailure, run_teaching

    start = time.perf_counter()
    try:
        rows = run_teaching(config, args.out, jobs=args.jobs, progress=not args.no_progress)
    except UnitFailure as exc:
        print(f"lopal-teach: {exc}", file=sys.stderr)
        return 1
    except leaderboard.LeaderboardError as exc:
        print(f"lopal-teach: {exc}", file=sys.stderr)
        return 2
    elapsed = time.perf_counter() - start
    reports = write_reports(rows, config, args.out, plots=not args.no_plots,
                            n_resamples=args.bootstrap_resamples)
    table = [s for s in reports["summary"]
             if s["metric"] in ("performance", "user_energy", "user_peak_force",
                                "user_correction_time")]
    print(statistics.format_table(table, ["mode", "trial", "metric", "n", "mean", "std"]))
    if reports["claims"]:
        print("\nThe paper's claims (Sec. V-C), measured:")
        print(statistics.format_table(reports["claims"], reports["claim_columns"]))
    print(f"\n{len(rows)} rows in {args.out / 'leaderboard.csv'} ({elapsed:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
