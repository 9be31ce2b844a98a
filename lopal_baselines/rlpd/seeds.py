"""``lopal-train-rlpd --seeds``: one RLPD run per seed, on the experiments runner's backends.

Each seed is one unit of a :class:`~lopal_envs.experiments.runner.Study`: a whole
:func:`lopal_baselines.rlpd.run.train_run` in ``OUT/seed_<k>`` under that folder's
own run lock, with its checkpoints, logs and exact ``--resume`` exactly as a single
run (``lopal-train-rlpd --seed k --out OUT/seed_<k>`` computes the same folder). The
runner gives the rest: resume by key (a seed whose row is in the leaderboard is done),
each row written once by the driver under the leaderboard's lock, failures with their
traceback in ``OUT/failures.log``, a progress bar over the seeds, workers stopped on
SIGINT / SIGTERM, and the backends: this process, ``--jobs`` processes, or Ray actors
(``--backend ray``) reserving ``--threads`` CPUs each.

Plain Ray (the runner's actors), not Ray Tune: a seed is not a trial of a search (no
search space, no scheduler, no early stopping), and the run folder already checkpoints
and resumes exactly; Tune's own trial folders, result logging and restore would be a
second copy of each, and one more dependency on every worker.

Run folders are files the seeds write and a resume reads: on a cluster of several
machines ``OUT`` and ``--demos`` must be on a filesystem every node mounts at the same
path (the demonstrations' rows and hashes travel with the study object regardless).

The summary over the seeds (``OUT/seeds_summary.csv``, ``OUT/seeds.png``): mean, std,
median and quartiles of the episodes and env steps to the first penalty-free complete
training episode; ``n`` counts the seeds that reached one.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import sys
from dataclasses import dataclass
from pathlib import Path

# torch (train_run) is imported where a seed trains, so that lopal-train-rlpd --seeds
# checks its arguments and seed folders without the seconds torch takes to import.
from lopal_baselines.rlpd.options import (
    SCHEMA,
    CheckpointError,
    check_resume,
    hold_run_lock,
    leaderboard_key,
)
from lopal_envs.experiments.leaderboard import Schema, write_csv
from lopal_envs.experiments.runner import Unit, UnitResult

__all__ = ["SUMMARY_COLUMNS", "SUMMARY_METRICS", "SeedsStudy", "check_seed_folders",
           "seed_folder", "summarize_seeds", "train_seeds"]

SUMMARY_METRICS = ("episodes_to_penalty_free", "steps_to_penalty_free")
SUMMARY_COLUMNS = ["env", "env_kwargs", "seeds", "metric", "n", "mean", "std", "median",
                   "q25", "q75"]


def seed_folder(out, seed: int) -> Path:
    """The run folder of one seed."""
    return Path(out) / f"seed_{seed}"


@dataclass(frozen=True)
class SeedsStudy:
    """The seeds of one ``lopal-train-rlpd --seeds`` command as a runner study (picklable).

    Parameters
    ----------
    args : argparse.Namespace
        The command's parsed and prepared arguments (``seeds``, ``out``, ...).
    demos : tuple of Demonstration
        The loaded demonstrations (observation statistics and the row's hash).
    """

    args: argparse.Namespace
    demos: tuple
    schema: Schema = SCHEMA

    def seed_args(self, seed: int) -> argparse.Namespace:
        """The arguments of the single run of ``seed``."""
        args = copy.copy(self.args)
        args.seed, args.seeds = seed, None
        args.out = str(seed_folder(self.args.out, seed))
        args.leaderboard = str(Path(args.out) / "leaderboard.csv")
        args.backend, args.address, args.jobs = "local", None, None
        return args

    def plan(self) -> list[Unit]:
        return [Unit(f"seed {k}",
                     (self.schema.key(leaderboard_key(self.seed_args(k), self.demos)),), k)
                for k in self.args.seeds]

    def open(self):
        return None

    def close(self, context) -> None:
        pass

    def run(self, seed: int, todo: frozenset, context) -> UnitResult:
        from lopal_baselines.rlpd.run import train_run

        args = self.seed_args(seed)
        out = Path(args.out)
        # a seed that never started has nothing to resume
        args.resume = bool(self.args.resume) and (out / "config.json").exists()
        lock = hold_run_lock(out, "seed folder")
        try:
            out.mkdir(parents=True, exist_ok=True)
            # the run's own messages and progress bar: OUT/seed_<k>/train.log
            with open(out / "train.log", "a", encoding="utf-8") as log, \
                    contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
                row = train_run(args, list(self.demos), out)
        finally:
            lock.release()
        return UnitResult(rows=[row] if self.schema.key(row) in todo else [])


def check_seed_folders(study: SeedsStudy, board: Path) -> None:
    """What a single run checks, per seed, before anything starts.

    Raises
    ------
    CheckpointError
        One line naming the seed folder and what is wrong with it.
    """
    from lopal_envs.experiments.leaderboard import Leaderboard

    args = study.args
    done = Leaderboard.of(board, study.schema).keys() if board.is_file() else set()
    started = False
    for unit in study.plan():
        out = seed_folder(args.out, unit.spec)
        if out.exists() and not out.is_dir():
            raise CheckpointError(f"--out {args.out}: {out} is a file, not a run folder")
        if out.parent.is_dir():  # else no run can hold its lock (and OUT stays uncreated)
            hold_run_lock(out, "seed folder").release()
        started |= (out / "config.json").exists() or unit.keys[0] in done
        if (out / "config.json").exists() or not args.resume:
            check_resume(study.seed_args(unit.spec), out)
    if args.resume and not started:
        raise CheckpointError(f"--resume: {args.out} holds no run of seeds "
                              f"{' '.join(map(str, args.seeds))}")


def summarize_seeds(rows: list[dict]) -> list[dict]:
    """Mean, std, median, quartiles of :data:`SUMMARY_METRICS` over the seeds' rows.

    Returns
    -------
    list of dict
        :data:`SUMMARY_COLUMNS`; ``seeds`` lists every seed of the group, ``n`` counts
        those that reached a penalty-free complete episode.
    """
    from lopal_envs.experiments.statistics import summarize

    summary = summarize(rows, SUMMARY_METRICS, group_columns=("env", "env_kwargs"))
    for s in summary:
        seeds = sorted(int(r["seed"]) for r in rows
                       if (r["env"], r["env_kwargs"]) == (s["env"], s["env_kwargs"]))
        s["seeds"] = " ".join(map(str, seeds))
    return summary


def _write_summary(rows: list[dict], out: Path) -> list[dict]:
    from lopal.atomic import atomic_write
    from lopal_envs.experiments.plots import plot_seeds, plt

    summary = summarize_seeds(rows)
    write_csv(out / "seeds_summary.csv", summary, SUMMARY_COLUMNS)
    fig = plot_seeds(rows, SUMMARY_METRICS, labels={
        "episodes_to_penalty_free": "episodes to the first penalty-free complete one",
        "steps_to_penalty_free": "env steps to the first penalty-free complete episode"},
        title=f"RLPD on {rows[0]['env']}: first penalty-free complete episode per seed")
    with atomic_write(out / "seeds.png", "wb") as fh:
        fig.savefig(fh, format="png", dpi=110)
    plt.close(fig)
    return summary


def train_seeds(study: SeedsStudy, board: Path, backend) -> int:
    """Run ``study`` (checked by :func:`check_seed_folders`) on ``backend``, started
    already; write and print the summary. Returns the exit status.

    Raises
    ------
    LeaderboardError
        If ``board`` cannot be read or written.
    """
    from lopal_envs.experiments.runner import run_study, study_rows
    from lopal_envs.experiments.statistics import format_table

    args = study.args
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print(f"lopal-train-rlpd: seeds {' '.join(map(str, args.seeds))} on --backend "
          f"{args.backend} ({backend.capacity} at once); each seed's log: "
          f"{out}/seed_<k>/train.log", flush=True)
    failures = run_study(study, board, backend=backend, progress=not args.quiet, out_dir=out)
    rows = study_rows(study, board)
    if rows:
        summary = _write_summary(rows, out)
        print(f"first penalty-free complete episode over the seeds (n: seeds that reached "
              f"one; {out / 'seeds_summary.csv'}, {out / 'seeds.png'}):")
        print(format_table(summary, ["seeds", "metric", "n", "mean", "std", "median"]))
    if failures:
        print(f"\n{len(failures)} seed(s) failed (a --resume retries them; tracebacks in "
              f"{out / 'failures.log'}):", file=sys.stderr)
        for f in failures:
            print(f"  {f}", file=sys.stderr)
        return 1
    return 0
