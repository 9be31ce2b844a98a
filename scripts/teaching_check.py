"""The teaching check of the normalisation and eq. 3 options: LOPAL in the pipe's study.

The leave-one-family-out pick of the imperfection benchmark (docs/imperfection.md) is
checked where no default was chosen: ``lopal-teach`` in ``lopal`` mode, participants
P1-P4, 2 trials, for each (``normalize``, ``eq3``, ``n_components``) of LP-GMR+I in
:data:`SETTINGS`
(everything else the defaults), with the FR3's joint friction; ``--frictionless`` runs
:data:`FRICTIONLESS_SETTINGS` with ``joint_friction=false``. Writes the mean and spread
over the participants of the autonomous performance after each trial into
``docs/results/imperfection/teaching_check.csv`` (``teaching_frictionless.csv``), the
tables of docs/imperfection.md and docs/normalization.md
(``python scripts/make_tables.py``).

    python scripts/teaching_check.py --out runs/teaching_check [--jobs N] [--frictionless]
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from lopal_envs._parser import OneLineParser, check_output_folder, folder_path, positive_int
from lopal_envs.experiments.leaderboard import read_rows, write_csv
from lopal_envs.experiments.provenance import rerun_provenance

RESULTS = Path(__file__).resolve().parents[1] / "docs/results/imperfection"
#: (normalize, eq3, n_components) of LP-GMR+I: the defaults, 0.3.0's pick (clip, range)
#: and its parts, 0.4.0's pick (K 30, range)
SETTINGS = (("all", "widen", "auto"), ("all", "clip", "auto"), ("all-but-l", "clip", "auto"),
            ("range", "clip", "auto"), ("range", "widen", 30))
FRICTIONLESS_SETTINGS = (("all", "widen", "auto"), ("range", "clip", "auto"))
TEACH = ["--modes", "lopal", "--participants", "P1", "P2", "P3", "P4", "--trials", "2"]
COLUMNS = ["normalize", "eq3", "n_components", "trial", "participants", "performance_mean",
           "performance_std", "date", "toolkit_version", "demo_set", "command", "source"]


def teach_arguments(normalize: str, eq3: str, n_components, frictionless: bool) -> list[str]:
    """The ``lopal-teach`` options of one setting (without ``--out``, ``--jobs``)."""
    extra = [] if n_components == "auto" else ["--param",
                                               f"lp-gmr+i.n_components={n_components}"]
    if frictionless:
        extra += ["--env-kwarg", "joint_friction=false"]
    return [*TEACH, "--param", f"lp-gmr+i.normalize={normalize}",
            "--param", f"lp-gmr+i.eq3={eq3}", *extra]


def setting_rows(folder: Path, setting: tuple, command: str) -> list[dict]:
    """One row per trial: the mean and std over the participants of ``performance``."""
    rows = read_rows(folder / "leaderboard.csv")
    by_trial: dict = {}
    for r in rows:
        by_trial.setdefault(int(r["trial"]), []).append(float(r["performance"]))
    meta = rerun_provenance(" ".join(sorted({r["demo_set"] for r in rows})), command)
    normalize, eq3, n_components = setting
    return [{"normalize": normalize, "eq3": eq3, "n_components": n_components, "trial": trial,
             "participants": len(values), "performance_mean": round(float(np.mean(values)), 3),
             "performance_std": round(float(np.std(values)), 3), **meta}
            for trial, values in sorted(by_trial.items())]


def main(argv=None) -> int:
    parser = OneLineParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=folder_path, default=Path("runs/teaching_check"),
                        help="results folder, one subfolder a setting (resumes)")
    parser.add_argument("--jobs", type=positive_int, default=len(os.sched_getaffinity(0)),
                        help="worker processes of lopal-teach (default: the cores)")
    parser.add_argument("--frictionless", action="store_true",
                        help="without the joint friction: teaching_frictionless.csv")
    args = parser.parse_args(argv)
    check_output_folder(parser, args.out)
    settings = FRICTIONLESS_SETTINGS if args.frictionless else SETTINGS
    rows = []
    for setting in settings:
        folder = args.out / ("_".join(map(str, setting))
                             + ("_frictionless" if args.frictionless else ""))
        teach = teach_arguments(*setting, args.frictionless)
        done = subprocess.run([sys.executable, "-m", "lopal_envs.cli.teach", *teach,
                               "--no-plots", "--no-progress", "--jobs", str(args.jobs),
                               "--out", str(folder)])
        if done.returncode != 0:  # lopal-teach said why; the shipped file is left as it was
            print(f"teaching_check.py: lopal-teach failed for {setting} (exit "
                  f"{done.returncode}); nothing written", file=sys.stderr)
            return done.returncode
        rows += setting_rows(folder, setting, " ".join(["lopal-teach", *teach]))
    path = RESULTS / ("teaching_frictionless.csv" if args.frictionless else
                      "teaching_check.csv")
    write_csv(path, rows, COLUMNS)
    print(f"wrote {len(rows)} rows to {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
