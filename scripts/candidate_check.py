"""The closed-loop checks of a candidate default: the two reference winners of the
parameter study together (``performance_bandwidth=0.1``, ``l_th=0.9``), for LP-GMR+I.

    python scripts/candidate_check.py --out runs/candidate_check [--jobs N]

The checks that turned down the last leave-one-family-out pick (docs/imperfection.md),
run for the candidate against the defaults:

- the imperfection benchmark's closed loop (every family, n = 1-3, one lap a unit):
  LP-GMR+I's reference and driven penalised path, laps completed, paired over
  (family, session, n) (Wilcoxon, :func:`lopal_envs.experiments.statistics.paired_test`);
- the pipe's teaching study in ``lopal`` mode (P1-P4, 2 trials, with joint friction):
  the autonomous performance after each trial, mean over the participants.

Writes ``docs/results/candidate_check.csv`` (one row per check and metric), the table of
docs/fidelity_benchmark.md (``python scripts/make_tables.py``).
The held-out tracks' closed loop is the ablation study's variant ``default+candidate``
(``scripts/ablation_study.py --ship-variant``).
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from lopal_envs._parser import OneLineParser, check_output_folder, folder_path, positive_int
from lopal_envs.experiments import leaderboard
from lopal_envs.experiments.imperfection.study import ImperfectionStudy, Variant
from lopal_envs.experiments.provenance import combined_hash, rerun_provenance
from lopal_envs.experiments.runner import run_study, study_rows
from lopal_envs.experiments.statistics import paired_test

SHIPPED = Path(__file__).resolve().parents[1] / "docs/results/candidate_check.csv"
COMMAND = "python scripts/candidate_check.py --out runs/candidate_check"
CANDIDATE = {"performance_bandwidth": 0.1, "l_th": 0.9}
METHOD = "lp-gmr+i"
METRICS = {"ref": "ref_penalty_path_fraction", "closed": "rollout_penalty_path_fraction",
           "laps": "rollout_completed"}
TEACH = ["--modes", "lopal", "--participants", "P1", "P2", "P3", "P4", "--trials", "2",
         "--no-plots", "--no-progress"]
COLUMNS = ["check", "metric", "default", "candidate", "pairs", "p_value", "date",
           "toolkit_version", "demo_set", "command", "source"]


def benchmark() -> ImperfectionStudy:
    """Every family, n = 1-3, closed loop: the defaults and the candidate for LP-GMR+I."""
    return ImperfectionStudy(n_demos=(1, 2, 3), rollout=True,
                             variants=(Variant(methods=(METHOD,)),
                                       Variant(dict(CANDIDATE), (METHOD,))))


def benchmark_rows(rows) -> list[dict]:
    """The candidate against the defaults per metric, paired over (family, session, n)."""
    values = defaultdict(dict)
    for row in rows:
        which = "candidate" if json.loads(row["params"])["fit"] else "default"
        for name, column in METRICS.items():
            values[name, which][row["demos"], row["session"], row["n_demos"]] = \
                float(row[column])
    out = []
    for name in METRICS:
        a, b = values[name, "default"], values[name, "candidate"]
        pairs = sorted(set(a) & set(b))
        x, y = np.array([a[p] for p in pairs]), np.array([b[p] for p in pairs])
        out.append({"check": "benchmark, closed loop (n = 1-3)", "metric": name,
                    "default": float(x.mean()), "candidate": float(y.mean()),
                    "pairs": len(pairs), "p_value": paired_test(y, x, n_resamples=999)["p_value"]})
    return out


def teaching_rows(out: Path) -> list[dict]:
    """``lopal-teach`` with the defaults and with the candidate; the mean autonomous
    performance after each trial."""
    rows = []
    for which, params in (("default", {}), ("candidate", CANDIDATE)):
        folder = out / f"teach_{which}"
        extra = [a for k, v in params.items() for a in ("--param", f"{METHOD}.{k}={v}")]
        subprocess.run([sys.executable, "-m", "lopal_envs.cli.teach", *TEACH, *extra,
                        "--out", str(folder)], check=True)
        with open(folder / "leaderboard.csv", newline="") as fh:
            for r in csv.DictReader(fh):
                rows.append((which, int(r["trial"]), float(r["performance"])))
    out_rows = []
    for trial in sorted({t for _, t, _ in rows}):
        means = {w: float(np.mean([p for w2, t, p in rows if w2 == w and t == trial]))
                 for w in ("default", "candidate")}
        out_rows.append({"check": "teaching, lopal mode, P1-P4 (autonomous %)",
                         "metric": f"after trial {trial}", **means,
                         "pairs": sum(1 for w, t, _ in rows if w == "default" and t == trial),
                         "p_value": ""})
    return out_rows


def main(argv=None) -> int:
    parser = OneLineParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=folder_path, required=True, help="results folder")
    parser.add_argument("--jobs", type=positive_int, default=len(os.sched_getaffinity(0)),
                        help="worker processes (default: the cores)")
    args = parser.parse_args(argv)
    check_output_folder(parser, args.out)
    args.out.mkdir(parents=True, exist_ok=True)
    board = args.out / "benchmark_leaderboard.csv"
    failures = run_study(benchmark(), board, jobs=args.jobs)
    units = study_rows(benchmark(), board)
    sets = {r["demo_set"] for r in units}
    meta = rerun_provenance(f"{combined_hash(sets)} (the hash of the benchmark's {len(sets)} sets' "
                            "hashes; teaching: its generated initial demonstration)", COMMAND)
    rows = benchmark_rows(units) + teaching_rows(args.out)
    leaderboard.write_csv(SHIPPED, [{**r, **meta} for r in rows], COLUMNS)
    print(f"wrote {SHIPPED}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
