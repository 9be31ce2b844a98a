"""Reproduce the paper's teaching study (Sec. V-C) in simulation and set it beside the claims.

Runs ``lopal-teach`` with the default protocol (4 teaching modes x 8 simulated
participants x 3 trials on ``lopal/PipeTrace-v0``, Table I arbitration), then prints the
per-mode means and the paper's claims with the measured medians, rank-biserial r, 95%
bootstrap CI and Wilcoxon p-values. A killed run resumes from its leaderboard.

    python scripts/reproduce_teaching.py --jobs 2 --out runs/teach_paper
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from lopal_envs.experiments import statistics
from lopal_envs.experiments.teaching.analysis import CLAIM_COLUMNS, write_reports
from lopal_envs.experiments.teaching.config import TeachingConfig
from lopal_envs.experiments.teaching.run import run_teaching

#: What Sec. V-C reports (8 real participants).
PAPER = {
    "user_energy (mean of trials): sa-p-gmr < gc":
        "GC and SA + GMR higher than SA + P-GMR and LOPAL: p < 0.023, smallest |r| = 0.89, "
        "CI [0.50, 1.00]",
    "user_peak_force (trial 1): lopal < sa-p-gmr":
        "p = 0.039, |r| = 0.83, CI [0.17, 1.00]",
}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("runs/teach_paper"),
                        help="output folder (leaderboard, demos, statistics, plots)")
    parser.add_argument("--jobs", type=int, default=2, help="parallel worker processes")
    parser.add_argument("--seed", type=int, default=0, help="base seed")
    parser.add_argument("--bootstrap-resamples", type=int, default=9999,
                        help="resamples of the rank-biserial bootstrap CI")
    args = parser.parse_args(argv)

    config = TeachingConfig(seed=args.seed)
    start = time.perf_counter()
    rows, failures = run_teaching(config, args.out, jobs=args.jobs)
    wall = time.perf_counter() - start
    reports = write_reports(rows, config.modes, args.out,
                            n_resamples=args.bootstrap_resamples)

    means = [s for s in reports["summary"] if s["metric"] in (
        "performance", "user_energy", "user_peak_force", "user_correction_time")]
    print(statistics.format_table(means, ["mode", "trial", "metric", "n", "mean", "std"]))
    print("\nClaims of Sec. V-C (r < 0: the first mode is lower; holds = direction and "
          "p < 0.05):")
    print(statistics.format_table(reports["claims"], CLAIM_COLUMNS))
    print("\nThe paper (8 real participants):")
    for claim, text in PAPER.items():
        print(f"  {claim}: {text}")
    print(f"\n{len(rows)} rows, wall time of this invocation {wall:.0f} s; files in {args.out}")
    for failure in failures:
        print(f"failed: {failure}", file=sys.stderr)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
