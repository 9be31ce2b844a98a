"""The closed-loop check behind ``normalize="auto"``: ``"all"`` against ``"range"`` for
every method on the imperfection benchmark's car families.

    python scripts/normalize_check.py --out runs/normalize_check [--jobs N]

Runs the benchmark's car families (n = 1-3, references and one closed-loop lap a unit)
with each method fitted twice, ``normalize="all"`` and ``normalize="range"`` (everything
else at the defaults), on the one runner (it resumes by key), and writes
``docs/results/normalize_check.csv`` (docs/normalization.md's table,
``python scripts/make_tables.py``): per method and metric the two means,
in how many (family, session, n) triples ``range`` is lower and higher, and the paired
Wilcoxon p over them (:func:`lopal_envs.experiments.statistics.paired_test`).
"""

from __future__ import annotations

import json
import os
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from lopal_envs._parser import OneLineParser, check_output_folder, folder_path, positive_int
from lopal_envs.experiments import leaderboard
from lopal_envs.experiments.imperfection.families import FAMILIES
from lopal_envs.experiments.imperfection.study import ImperfectionStudy, Variant
from lopal_envs.experiments.provenance import combined_hash, rerun_provenance
from lopal_envs.experiments.runner import run_study, study_rows
from lopal_envs.experiments.statistics import paired_test

SHIPPED = Path(__file__).resolve().parents[1] / "docs/results/normalize_check.csv"
COMMAND = "python scripts/normalize_check.py --out runs/normalize_check"
MODES = ("all", "range")
METRICS = {"ref": "ref_penalty_path_fraction", "closed": "rollout_penalty_path_fraction",
           "laps": "rollout_completed"}
COLUMNS = ["method", "metric", "all", "range", "range_lower", "range_higher", "triples",
           "p_value", "date", "toolkit_version", "demo_set", "command", "source"]


def study() -> ImperfectionStudy:
    """The car families, n = 1-3, every method under each normalisation."""
    cars = tuple(f for f in FAMILIES if f.startswith("car-"))
    return ImperfectionStudy(families=cars, n_demos=(1, 2, 3), rollout=True,
                             variants=tuple(Variant({"normalize": m}) for m in MODES))


def comparison(rows) -> list[dict]:
    """``range`` against ``all`` per method and metric, paired over (family, session, n)."""
    values = defaultdict(dict)
    for row in rows:
        mode = json.loads(row["params"])["fit"]["normalize"]
        triple = (row["demos"], row["session"], row["n_demos"])
        for name, column in METRICS.items():
            values[row["method"], name, mode][triple] = float(row[column])
    out = []
    for method in sorted({m for m, _, _ in values}):
        for name in METRICS:
            a, b = values[method, name, "all"], values[method, name, "range"]
            triples = sorted(set(a) & set(b))
            x = np.array([a[t] for t in triples])
            y = np.array([b[t] for t in triples])
            out.append({"method": method, "metric": name, "all": float(x.mean()),
                        "range": float(y.mean()), "range_lower": int(np.sum(y < x)),
                        "range_higher": int(np.sum(y > x)), "triples": len(triples),
                        "p_value": paired_test(y, x, n_resamples=999)["p_value"]})
    return out


def main(argv=None) -> int:
    parser = OneLineParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=folder_path, required=True, help="results folder")
    parser.add_argument("--jobs", type=positive_int, default=len(os.sched_getaffinity(0)),
                        help="worker processes (default: the cores)")
    parser.add_argument("--ship-to", type=Path, default=SHIPPED, metavar="PATH",
                        help="where the comparison is written (default: the shipped file)")
    args = parser.parse_args(argv)
    check_output_folder(parser, args.out)
    args.out.mkdir(parents=True, exist_ok=True)
    board = args.out / "leaderboard.csv"
    failures = run_study(study(), board, jobs=args.jobs)
    rows = study_rows(study(), board)
    sets = {r["demo_set"] for r in rows}
    meta = rerun_provenance(f"{combined_hash(sets)} (the hash of the {len(sets)} car sets' "
                            "hashes)", COMMAND)
    rows = comparison(rows)
    leaderboard.write_csv(args.ship_to, [{**r, **meta} for r in rows], COLUMNS)
    print(f"wrote {args.ship_to}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
