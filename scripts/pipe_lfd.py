"""The pipe's LfD protocol: the four methods on the shipped pipe demonstrations.

Runs ``lopal-evaluate`` on ``lopal/PipeTrace-v0`` (the 24 shipped demos, 6 participant
sets of 4, fitted on the first 1-4 of each) with the closed loop, resumable, and with
``--ship`` writes the mean percentage of the pipe traced without penalty of every method
and training-set size into ``docs/results/pipe_lfd.csv`` (the table of docs/results.md,
``python scripts/make_tables.py``) and copies the run's figure to
``docs/images/pipe_lfd_traced.png``; ``--ship-to PATH`` writes the means to another file
(no figure), e.g. for other parameters given to ``lopal-evaluate`` after ``--``.

    python scripts/pipe_lfd.py --out runs/pipe_lfd [--jobs N] [--ship]
    python scripts/pipe_lfd.py --out runs/pipe_bw --ship-to docs/results/pipe_lfd_bw.csv \
        -- --param lp-gmr+i.performance_bandwidth=0.1
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from lopal.methods import METHODS
from lopal_envs._parser import OneLineParser, folder_path, positive_int
from lopal_envs.cli import evaluate
from lopal_envs.experiments.leaderboard import read_rows, write_csv
from lopal_envs.experiments.provenance import git_revision, rerun_provenance, ship_result

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "docs/results/pipe_lfd.csv"
FIGURE = ROOT / "docs/images/pipe_lfd_traced.png"
METRIC = "rollout_traced_without_penalty"
COLUMNS = ["n_demos", "method", "traced_without_penalty", "datasets", "date", "code",
           "toolkit_version", "demo_set", "command", "source"]


def ship(out: Path, command: str, path: Path = SHIPPED) -> int:
    """The means of ``out/summary.csv`` for :data:`METRIC` as the shipped file; returns
    its rows."""
    summary = [r for r in read_rows(out / "summary.csv") if r["metric"] == METRIC]
    demo_set = " ".join(sorted({r["demo_set"] for r in read_rows(out / "leaderboard.csv")}))
    meta = {"code": git_revision(ROOT), **rerun_provenance(demo_set, command)}
    rows = [{"n_demos": int(r["n_demos"]), "method": r["method"],
             "traced_without_penalty": r["mean"], "datasets": r["n"], **meta}
            for r in summary]
    order = {m: i for i, m in enumerate(METHODS)}
    rows.sort(key=lambda r: (r["n_demos"], order.get(r["method"], len(order))))
    write_csv(path, rows, COLUMNS)
    return len(rows)


def main(argv=None) -> int:
    parser = OneLineParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=folder_path, default=Path("runs/pipe_lfd"),
                        help="results folder (resumes what is there)")
    parser.add_argument("--jobs", type=positive_int, default=len(os.sched_getaffinity(0)),
                        help="worker processes (default: the cores)")
    parser.add_argument("--ship", action="store_true",
                        help="write docs/results/pipe_lfd.csv and copy the figure")
    parser.add_argument("--ship-to", type=Path, metavar="PATH",
                        help="write the means into PATH instead (implies --ship)")
    parser.add_argument("extra", nargs=argparse.REMAINDER, metavar="-- LOPAL_EVALUATE_ARGS",
                        help="further lopal-evaluate options, after '--'")
    args = parser.parse_args(argv)
    extra = args.extra[1:] if args.extra[:1] == ["--"] else args.extra
    code = evaluate.main(["--env", "lopal/PipeTrace-v0", "--dataset-size", "4",
                          "--jobs", str(args.jobs), "--out", str(args.out),
                          "--plot-metric", METRIC, "--stat-metrics", METRIC,
                          "ref_penalty_path_fraction", *extra])
    if code not in (0, 1):
        return code
    if args.ship or args.ship_to:
        path = args.ship_to or SHIPPED
        ship_result("python scripts/pipe_lfd.py", argv if argv is not None else sys.argv[1:],
                    path, lambda to, command: ship(args.out, command, to),
                    figure=(args.out / f"{METRIC}_vs_demos.png", FIGURE)
                    if path == SHIPPED else None)
    return code


if __name__ == "__main__":
    sys.exit(main())
