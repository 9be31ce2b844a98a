"""Reproduce the paper's teaching study (Sec. V-C) in simulation and set it beside the claims.

Runs ``lopal-teach`` with the default protocol (4 teaching modes x 8 simulated
participants x 3 trials on ``lopal/PipeTrace-v0``, Table I arbitration), then prints
every claim of Sec. V-C (energy, peak force, the physical- and mental-demand proxies,
the LfD performance after each trial) with the measured medians, rank-biserial r, 95%
bootstrap CI and Wilcoxon p, next to the paper's figures. A killed run resumes.

    python scripts/reproduce_teaching.py --jobs 2 --out runs/teach_paper
    python scripts/reproduce_teaching.py -- --env-kwarg joint_friction=false   # extra options
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from lopal_envs.cli import teach
from lopal_envs.experiments.leaderboard import read_rows
from lopal_envs.experiments.statistics import format_table


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("runs/teach_paper"),
                        help="output folder (leaderboard, demos, statistics, plots)")
    parser.add_argument("--jobs", type=int, default=2, help="parallel worker processes")
    parser.add_argument("--seed", type=int, default=0, help="base seed")
    parser.add_argument("extra", nargs="*", metavar="-- LOPAL_TEACH_ARGS",
                        help="further lopal-teach options, after '--'")
    args = parser.parse_args(argv)
    code = teach.main(["--jobs", str(args.jobs), "--out", str(args.out), "--seed",
                       str(args.seed), *args.extra])
    if code not in (0, 1):
        return code
    claims = read_rows(args.out / "claims.csv")
    held = sum(c["holds"] == "1" for c in claims)
    print(f"\nEvery claim of Sec. V-C beside the paper's figures ({held} of {len(claims)} "
          "hold: direction and p < 0.05):")
    print(format_table(claims, ["group", "claim", "trial", "median_low", "median_high", "r",
                                "p_value", "holds", "paper"]))
    return code


if __name__ == "__main__":
    sys.exit(main())
