"""Reproduce the paper's teaching study (Sec. V-C) in simulation and set it beside the claims.

Runs ``lopal-teach`` with the default protocol (4 teaching modes x 8 simulated
participants x 3 trials on ``lopal/PipeTrace-v0``, Table I arbitration), then prints
every claim of Sec. V-C (energy, peak force, the physical- and mental-demand proxies,
the LfD performance after each trial) with the measured medians, rank-biserial r, 95%
bootstrap CI and Wilcoxon p, next to the paper's figures. A killed run resumes.

    python scripts/reproduce_teaching.py --jobs 2 --out runs/teach_paper
    python scripts/reproduce_teaching.py -- --env-kwarg joint_friction=false   # extra options
    python scripts/reproduce_teaching.py --jobs 2 --out runs/teach --ship

``--ship`` runs the protocol twice, with the FR3's joint friction (the default) into
``OUT/friction`` and without (``--env-kwarg joint_friction=false``) into
``OUT/no_friction``, and writes both runs' per-mode means into
``docs/results/teaching_protocol.csv`` and their claims into
``docs/results/teaching_claims.csv``, the files docs/teach_results.md's tables are
generated from (``python scripts/make_tables.py``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from lopal_envs._parser import positive_int
from lopal_envs.cli import teach
from lopal_envs.experiments.leaderboard import parse_float, read_rows, write_csv
from lopal_envs.experiments.provenance import (
    RESULT_COLUMNS,
    rerun_provenance,
    shipped_command,
)
from lopal_envs.experiments.statistics import format_table
from lopal_envs.experiments.teaching.analysis import per_participant

RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results"
#: the shipped conditions: name, the lopal-teach options that make it
CONDITIONS = (("friction", ()), ("no_friction", ("--env-kwarg", "joint_friction=false")))
MODES = ("gc", "sa-gmr", "sa-p-gmr", "lopal")
TRIALS = 3
#: the protocol table's columns of each participant's mean over the teaching trials
EFFORT = {"impulse": "user_impulse", "force_sq": "user_force_sq_integral",
          "correction_time": "user_correction_time", "corrections": "user_corrections"}
PROTOCOL_COLUMNS = ("condition", "mode", *(f"performance_t{t}" for t in range(TRIALS + 1)),
                    "energy_mean", "energy_median", *EFFORT, "peak_force_t1", "participants",
                    "wall_s", "date", *RESULT_COLUMNS)
CLAIM_COLUMNS = ("group", "claim", "trial", "condition", "median_low", "median_high", "r", "p",
                 "holds", "date", *RESULT_COLUMNS)


def run(out: Path, jobs: int, seed: int, extra) -> int:
    """One ``lopal-teach`` run into ``out``; prints every claim; returns its exit code."""
    code = teach.main(["--jobs", str(jobs), "--out", str(out), "--seed", str(seed), *extra])
    if code not in (0, 1):
        return code
    claims = read_rows(out / "claims.csv")
    held = sum(c["holds"] == "1" for c in claims)
    print(f"\nEvery claim of Sec. V-C beside the paper's figures ({held} of {len(claims)} "
          "hold: direction and p < 0.05):")
    print(format_table(claims, ["group", "claim", "trial", "median_low", "median_high", "r",
                                "p_value", "holds", "paper"]))
    return code


def participant_means(rows, metric: str, mode: str, trials=None) -> list[float]:
    """Per participant of ``mode``: the mean of ``metric`` over ``trials`` (default: the
    teaching trials)."""
    return [r[metric] for r in per_participant(rows, metric, trials) if r["mode"] == mode]


def protocol_rows(rows, condition: str, meta: dict) -> list[dict]:
    """The protocol table's row of every mode: means over the participants."""
    out = []
    for mode in MODES:
        energy = participant_means(rows, "user_energy", mode)
        row = {"condition": condition, "mode": mode, "participants": len(energy), **meta}
        for t in range(TRIALS + 1):
            row[f"performance_t{t}"] = np.mean(participant_means(rows, "performance", mode, {t}))
        row["energy_mean"], row["energy_median"] = np.mean(energy), np.median(energy)
        for column, metric in EFFORT.items():
            row[column] = np.mean(participant_means(rows, metric, mode))
        row["peak_force_t1"] = np.mean(participant_means(rows, "user_peak_force", mode, {1}))
        out.append(row)
    return out


def claim_rows(claims, condition: str, meta: dict) -> list[dict]:
    """``claims.csv``'s rows as the shipped file's (``holds`` yes / no)."""
    return [{"group": c["group"], "claim": c["claim"], "trial": c["trial"],
             "condition": condition, "median_low": parse_float(c["median_low"]),
             "median_high": parse_float(c["median_high"]), "r": parse_float(c["r"]),
             "p": parse_float(c["p_value"]), "holds": "yes" if c["holds"] == "1" else "no",
             **meta} for c in claims]


def ship(out: Path, jobs: int, seed: int) -> int:
    """Run both :data:`CONDITIONS` into ``out/<condition>`` and write the shipped files."""
    protocol, claims = [], []
    for condition, options in CONDITIONS:
        folder = out / condition
        start = time.perf_counter()
        code = run(folder, jobs, seed, options)
        if code not in (0, 1):
            return code
        wall = round(time.perf_counter() - start)
        rows = read_rows(folder / "leaderboard.csv")
        demo_set = " ".join(sorted({r["demo_set"] for r in rows}))
        command = shipped_command("lopal-teach", ["--jobs", str(jobs), "--out", str(folder),
                                                  "--seed", str(seed), *options])
        meta = rerun_provenance(demo_set, command)
        protocol += [{**r, "wall_s": wall} for r in protocol_rows(rows, condition, meta)]
        claims += claim_rows(read_rows(folder / "claims.csv"), condition, meta)
        print(f"{condition}: {wall} s (a resumed run: the rest's time only)")
    write_csv(RESULTS / "teaching_protocol.csv", protocol, PROTOCOL_COLUMNS)
    write_csv(RESULTS / "teaching_claims.csv", claims, CLAIM_COLUMNS)
    print(f"wrote {len(protocol)} + {len(claims)} rows to {RESULTS}/teaching_*.csv")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("runs/teach_paper"),
                        help="output folder (leaderboard, demos, statistics, plots)")
    parser.add_argument("--jobs", type=positive_int, default=2, help="parallel worker processes")
    parser.add_argument("--seed", type=int, default=0, help="base seed")
    parser.add_argument("--ship", action="store_true",
                        help="run with and without joint friction (OUT/friction, "
                             "OUT/no_friction) and write docs/results/teaching_*.csv")
    parser.add_argument("extra", nargs="*", metavar="-- LOPAL_TEACH_ARGS",
                        help="further lopal-teach options, after '--'")
    args = parser.parse_args(argv)
    if args.ship and args.extra:
        parser.error("--ship runs the default protocol only: no further lopal-teach options")
    if args.ship:
        return ship(args.out, args.jobs, args.seed)
    return run(args.out, args.jobs, args.seed, args.extra)


if __name__ == "__main__":
    sys.exit(main())
