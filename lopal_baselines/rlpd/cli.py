"""``lopal-train-rlpd``: train the RLPD baseline with checkpoints that resume exactly.

The command line of :mod:`lopal_baselines.rlpd.run` (one run in ``--out``; what it
writes is described there) and of :mod:`lopal_baselines.rlpd.seeds` (``--seeds K1 K2
...``: one such run per seed, each in ``OUT/seed_<k>`` with its own lock, checkpoints
and exact resume, on the runner's backends: ``--backend local`` with ``--jobs``
processes, or ``--backend ray [--address ...]``, and the summary over the seeds).

Every argument and demonstration file is checked before anything is written: a bad one
is one line on stderr naming it (exit status 2). Ctrl-C, SIGTERM, a full disk or a
read-only folder later on are one line too (:mod:`lopal_envs.cli.faults`); a
checkpoint being written when that happens is removed, the last complete one is kept.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import lopal_envs  # registers the lopal/ envs, which --env names without a module prefix
from lopal import Demonstration, DemonstrationError
from lopal_baselines.rlpd.options import (
    DEFAULT_NET_ARCH,
    CheckpointError,
    check_resume,
    hold_run_lock,
    make_env,
    replayed_demos,
)
from lopal_envs.cli.arguments import OneLineParser, nonnegative_int, one_line, positive_int
from lopal_envs.cli.backend import add_backend_options
from lopal_envs.cli.faults import one_line_faults

# torch and stable-baselines3 (train_run: 2 s to import) are imported where a run trains:
# --help, a bad argument or run folder answer without them (lopal_baselines.rlpd.options).

__all__ = ["build_parser", "main"]


def _json_object(text: str) -> dict:
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise argparse.ArgumentTypeError(f"not valid JSON ({exc})") from exc
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError("must be a JSON object, e.g. '{\"track\": 7}'")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="lopal-train-rlpd",
        description="Train RLPD (SAC + symmetric demo sampling, LayerNorm critic ensemble, "
                    "high UTD) on a LOPAL env from its demonstrations; checkpoints atomically "
                    "and resumes a killed run exactly (--resume).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--env", default="lopal/CarTrack-v0",
                        help="Gymnasium env id (lopal envs register on import; "
                             "'module:id' imports module first)")
    parser.add_argument("--env-kwargs", default={}, type=_json_object,
                        help="JSON dict of keyword arguments for gym.make, e.g. '{\"track\": 7}'")
    parser.add_argument("--demos", default=None,
                        help="folder of .npz demonstrations; None: the env's shipped set")
    parser.add_argument("--steps", type=positive_int, default=200_000, help="total env steps")
    parser.add_argument("--out", required=True, help="run folder (created)")
    seeds = parser.add_mutually_exclusive_group()
    seeds.add_argument("--seed", type=nonnegative_int, default=0,
                       help="seed of everything random")
    seeds.add_argument("--seeds", type=nonnegative_int, nargs="+", default=None,
                       metavar="SEED",
                       help="one run per seed, each in OUT/seed_<SEED> (own lock, "
                            "checkpoints, --resume); the rows go to the leaderboard, the "
                            "summary over the seeds to OUT/seeds_summary.csv and "
                            "OUT/seeds.png")
    parser.add_argument("--eval-every", type=nonnegative_int, default=10_000,
                        help="env steps between evaluations (0: only at the end)")
    parser.add_argument("--eval-episodes", type=positive_int, default=1,
                        help="deterministic-policy episodes per evaluation")
    parser.add_argument("--checkpoint-every", type=nonnegative_int, default=10_000,
                        help="env steps between checkpoints (0: only at the end)")
    parser.add_argument("--keep-checkpoints", type=positive_int, default=2,
                        help="number of checkpoints kept")
    parser.add_argument("--resume", action="store_true",
                        help="continue the run in --out from its last checkpoint")
    parser.add_argument("--utd", type=positive_int, default=20,
                        help="critic updates per env step")
    parser.add_argument("--n-critics", type=positive_int, default=10,
                        help="critic ensemble size")
    parser.add_argument("--n-target-critics", type=positive_int, default=2,
                        help="random subset of target critics whose minimum is the TD target")
    parser.add_argument("--net-arch", type=positive_int, nargs="+", default=DEFAULT_NET_ARCH,
                        help="hidden layer sizes of actor and critics (official RLPD: 256 256)")
    parser.add_argument("--batch-size", type=positive_int, default=256,
                        help="batch size (half demonstrations, half online)")
    parser.add_argument("--learning-starts", type=nonnegative_int, default=5000,
                        help="uniformly random env steps before the first update")
    parser.add_argument("--buffer-size", type=positive_int, default=1_000_000,
                        help="online replay buffer capacity")
    parser.add_argument("--gamma", type=float, default=0.99, help="discount")
    parser.add_argument("--lp-weight", type=float, default=1.0,
                        help="weight of the local-performance reward term w * (l_t - 1), "
                             "added to demo and online rewards alike (0: the env's reward)")
    parser.add_argument("--lp-window", type=nonnegative_int, default=0,
                        help="half-window q of the trailing local performance l_t")
    parser.add_argument("--replay-demo-rewards", action=argparse.BooleanOptionalAction,
                        default=True,
                        help="recompute the demos' rewards by replaying their actions in the "
                             "training env (its reward function: --env-kwargs), written to "
                             "OUT/demos/; off: the rewards recorded in the files")
    parser.add_argument("--normalize-observations", action=argparse.BooleanOptionalAction,
                        default=True,
                        help="standardise the networks' inputs with the demonstrations' "
                             "observation mean and std (fixed, saved with the policy)")
    parser.add_argument("--success-progress", type=float, default=1.0,
                        help="final info['progress'] at which a terminated episode counts "
                             "as complete (envs that report info['is_success'] use that)")
    parser.add_argument("--stop-at-penalty-free", action="store_true",
                        help="end the run after its first penalty-free complete episode (the "
                             "step that ended it stored and trained on: --resume with a "
                             "larger --steps and without this flag continues exactly); "
                             "--steps stays the budget")
    parser.add_argument("--leaderboard", default=None,
                        help="leaderboard CSV to append the result row to; None: "
                             "OUT/leaderboard.csv")
    parser.add_argument("--session", type=nonnegative_int, default=0,
                        help="session label in the leaderboard")
    parser.add_argument("--threads", type=positive_int, default=1,
                        help="torch CPU threads (at 64x64 a second thread gains little; "
                             "threads thrash when other jobs share the cores)")
    parser.add_argument("--compile", action="store_true",
                        help="each critic update (loss, gradients, Adam, Polyak) as one "
                             "torch.compile-d call (needs a C++ compiler, else eager; ~1.85x "
                             "eager at 64x64)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    g = parser.add_argument_group("several seeds (--seeds)")
    add_backend_options(g, "seeds")
    g.add_argument("--jobs", type=positive_int, default=None,
                   help="seeds trained at once (each uses --threads CPUs); default 1, or "
                        "with --address every CPU of the cluster")
    return parser



def _default_demos_dir(env_id: str) -> Path:
    try:
        return lopal_envs.default_demos_dir(env_id.split(":", 1)[-1])
    except KeyError as exc:
        raise SystemExit(f"lopal-train-rlpd: no shipped demonstrations for {env_id}; "
                         "pass --demos DIR") from exc



def _validate(args, parser) -> None:
    if not 0.0 < args.gamma <= 1.0:
        parser.error("--gamma must lie in (0, 1]")
    if not args.n_target_critics <= args.n_critics:
        parser.error("--n-target-critics must be <= --n-critics")
    if not (math.isfinite(args.lp_weight) and args.lp_weight >= 0):
        parser.error("--lp-weight must be a finite number >= 0")
    if args.batch_size < 2:
        parser.error("--batch-size must be >= 2 (half demonstrations, half online)")
    if not math.isfinite(args.success_progress) or not 0 < args.success_progress <= 1:
        parser.error("--success-progress must lie in (0, 1]")
    if args.seeds is None:
        given = [o for o, v in (("--backend", args.backend != "local"),
                                ("--address", args.address is not None),
                                ("--jobs", args.jobs is not None)) if v]
        if given:
            parser.error(f"{', '.join(given)}: only with --seeds (one run is one process)")
    else:
        if len(set(args.seeds)) != len(args.seeds):
            parser.error(f"--seeds repeats a seed: {' '.join(map(str, args.seeds))}")
        if args.address is not None and args.backend != "ray":
            parser.error(f"--address {args.address}: only with --backend ray")

def _prepare(args, parser) -> list[Demonstration]:
    """Every argument and file checked before anything is written (one line each)."""
    from lopal.alignment import check_demos
    from lopal_envs.demo_checks import check_demos_for_env

    _validate(args, parser)
    try:
        make_env(args, shaped=False).close()
    except Exception as exc:  # unknown id / namespace, the env's own kwarg checks
        parser.error(f"--env {args.env} --env-kwargs {json.dumps(args.env_kwargs)}: "
                     f"{one_line(exc)}")
    # Absolute: the buffer stores these paths, and a resume may start from elsewhere.
    args.demos = str(Path(args.demos or _default_demos_dir(args.env)).resolve())
    demo_paths = sorted(str(p) for p in Path(args.demos).glob("*.npz")) \
        if Path(args.demos).is_dir() else []
    if not demo_paths:
        parser.error(f"--demos {args.demos}: no .npz demonstrations there")
    try:
        demos = [Demonstration.load(p) for p in demo_paths]
        check_demos_for_env(demos, args.env, args.env_kwargs, transitions=True)
        check_demos(demos, q=max(args.lp_window, 1))
    except DemonstrationError as exc:
        parser.error(f"--demos {args.demos}: {one_line(exc)}")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        parser.error(f"--out {out}: is a file, not a folder")
    board = Path(args.leaderboard) if args.leaderboard else out / "leaderboard.csv"
    if board.exists() and not board.is_file():
        parser.error(f"--leaderboard {board}: is not a file")
    args.demo_paths = demo_paths
    if args.replay_demo_rewards:  # also on --resume: a seed may start afresh there
        try:
            demos = replayed_demos(args, demos, demo_paths)
        except ValueError as exc:
            parser.error(f"--demos {args.demos}: {one_line(exc)} (--no-replay-demo-rewards "
                         "uses the recorded rewards)")
    return demos


def _train_seeds(args, parser, demos: list[Demonstration]) -> int:
    from lopal_baselines.rlpd.seeds import SeedsStudy, check_seed_folders, train_seeds
    from lopal_envs.cli.backend import backend_session, open_backend
    from lopal_envs.experiments.leaderboard import LeaderboardError

    board = Path(args.leaderboard) if args.leaderboard else Path(args.out) / "leaderboard.csv"
    study = SeedsStudy(args, tuple(demos))
    try:
        check_seed_folders(study, board)
    except CheckpointError as exc:
        parser.error(one_line(exc))
    backend = open_backend(parser, args.backend, jobs=args.jobs or 1, address=args.address,
                           cpus_per_unit=args.threads)
    try:
        with backend_session(backend):
            return train_seeds(study, board, backend)
    except LeaderboardError as exc:
        print(f"lopal-train-rlpd: error: {one_line(exc)}", file=sys.stderr)
        return 2


@one_line_faults("lopal-train-rlpd", interrupted="the last complete checkpoint is kept, "
                                                  "--resume continues from it")
def main(argv=None) -> int:
    """Entry point of ``lopal-train-rlpd``; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    demos = _prepare(args, parser)
    if args.seeds is not None:
        return _train_seeds(args, parser, demos)
    out = Path(args.out)
    try:
        lock = hold_run_lock(out, "--out")
    except CheckpointError as exc:
        parser.error(one_line(exc))
    try:
        try:
            check_resume(args, out)  # under the lock: no other run can race it
        except CheckpointError as exc:
            parser.error(one_line(exc))
        from lopal_baselines.rlpd.run import train_run

        try:
            train_run(args, demos, out)
        except CheckpointError as exc:  # the checkpoint to resume from is unusable
            print(f"lopal-train-rlpd: error: {one_line(exc)}", file=sys.stderr)
            return 1
        return 0
    finally:
        lock.release()


if __name__ == "__main__":
    sys.exit(main())
