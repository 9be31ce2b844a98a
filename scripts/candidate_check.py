"""The closed-loop checks of a candidate default for LP-GMR+I: by default the two
reference winners of 0.3.0's parameter study together (``performance_bandwidth=0.1``,
``l_th=0.9``), or the parameters given with ``--param``.

    python scripts/candidate_check.py --out runs/candidate_check [--jobs N]
    python scripts/candidate_check.py --out runs/s_min --param s_min=0.2 --checks teaching \
        --participants P1 P2 P3 P4 P5 P6 P7 P8 --ship-to runs/s_min/check.csv

The checks that turned down the last leave-one-family-out pick (docs/imperfection.md),
run for the candidate against the defaults:

- the imperfection benchmark's closed loop (every family, n = 1-3, one lap a unit):
  LP-GMR+I's reference and driven penalised path, laps completed, paired over
  (family, session, n) (Wilcoxon, :func:`lopal_envs.experiments.statistics.paired_test`);
- the pipe's teaching study in ``lopal`` mode (``--participants``, default P1-P4; 2
  trials, with joint friction): the autonomous performance after each trial, mean over
  the participants (Wilcoxon over them from 6 participants up).

Writes ``docs/results/candidate_check.csv`` (or ``--ship-to``; one row per check and
metric), the table of docs/fidelity_benchmark.md (``python scripts/make_tables.py``).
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

from lopal.presets import PARAMETERS, POLICY_PARAMETERS
from lopal_envs._parser import OneLineParser, check_output_folder, folder_path, positive_int
from lopal_envs.cli.arguments import key_value
from lopal_envs.cli.params import check_method_params
from lopal_envs.experiments import leaderboard
from lopal_envs.experiments.imperfection.study import ImperfectionStudy, Variant
from lopal_envs.experiments.provenance import combined_hash, rerun_provenance, shipped_command
from lopal_envs.experiments.runner import run_study, study_rows
from lopal_envs.experiments.statistics import paired_test
from lopal_envs.pipe.user import PARTICIPANTS as SIMULATED

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "docs/results/candidate_check.csv"
#: 0.3.0's candidate (``--param`` gives another)
CANDIDATE = {"performance_bandwidth": 0.1, "l_th": 0.9}
METHOD = "lp-gmr+i"
METRICS = {"ref": "ref_penalty_path_fraction", "closed": "rollout_penalty_path_fraction",
           "laps": "rollout_completed"}
PARTICIPANTS = ("P1", "P2", "P3", "P4")
TEACH = ["--modes", "lopal", "--trials", "2", "--no-plots", "--no-progress"]
#: fewer pairs cannot reach p < 0.05 in a two-sided Wilcoxon test
MIN_PAIRS = 6
COLUMNS = ["check", "metric", "default", "candidate", "pairs", "p_value", "date",
           "toolkit_version", "demo_set", "command", "source"]


def benchmark(candidate: dict) -> ImperfectionStudy:
    """Every family, n = 1-3, closed loop: the defaults and the candidate for LP-GMR+I."""
    fit = {k: v for k, v in candidate.items() if k not in POLICY_PARAMETERS}
    policy = {k: v for k, v in candidate.items() if k in POLICY_PARAMETERS}
    return ImperfectionStudy(n_demos=(1, 2, 3), rollout=True,
                             variants=(Variant(methods=(METHOD,)),
                                       Variant(fit, (METHOD,), policy)))


def benchmark_rows(rows) -> list[dict]:
    """The candidate against the defaults per metric, paired over (family, session, n)."""
    values = defaultdict(dict)
    for row in rows:
        which = ("candidate" if any(json.loads(row["params"]).get(k) for k in ("fit", "policy"))
                 else "default")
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


def teaching_rows(out: Path, candidate: dict, participants) -> list[dict]:
    """``lopal-teach`` with the defaults and with the candidate; the mean autonomous
    performance after each trial (paired over the participants from :data:`MIN_PAIRS`)."""
    performance = defaultdict(dict)  # (which, trial): {participant: %}
    for which, params in (("default", {}), ("candidate", candidate)):
        folder = out / f"teach_{which}"
        extra = [a for k, v in params.items() for a in ("--param", f"{METHOD}.{k}={v}")]
        subprocess.run([sys.executable, "-m", "lopal_envs.cli.teach", *TEACH,
                        "--participants", *participants, *extra, "--out", str(folder)],
                       check=True)
        with open(folder / "leaderboard.csv", newline="") as fh:
            for r in csv.DictReader(fh):
                performance[which, int(r["trial"])][r["participant"]] = float(r["performance"])
    out_rows = []
    for trial in sorted({t for _, t in performance}):
        a, b = performance["default", trial], performance["candidate", trial]
        pairs = sorted(set(a) & set(b))
        x, y = np.array([a[p] for p in pairs]), np.array([b[p] for p in pairs])
        p_value = (paired_test(y, x, n_resamples=999)["p_value"] if len(pairs) >= MIN_PAIRS
                   else "")
        out_rows.append({"check": f"teaching, lopal mode, {participant_range(pairs)} "
                                  "(autonomous %)",
                         "metric": f"after trial {trial}", "default": float(x.mean()),
                         "candidate": float(y.mean()), "pairs": len(pairs),
                         "p_value": p_value})
    return out_rows


def participant_range(names) -> str:
    """``P1-P4`` for consecutive simulated participants, else their names."""
    numbers = sorted(int(n[1:]) for n in names)
    if len(numbers) > 1 and numbers == list(range(numbers[0], numbers[-1] + 1)):
        return f"P{numbers[0]}-P{numbers[-1]}"
    return ", ".join(f"P{n}" for n in numbers)


def candidate_params(parser, pairs) -> dict:
    """``--param`` pairs as the candidate (default :data:`CANDIDATE`); what lopal-teach
    would refuse (an unknown name, a bad value) and the defaults' own values are errors."""
    if not pairs:
        return dict(CANDIDATE)
    candidate = dict(pairs)
    check_method_params(parser, "--param", {METHOD: candidate})
    for name, value in candidate.items():
        if value == PARAMETERS[name][1]:
            parser.error(f"--param {name}={value} is the default: nothing to check")
    return candidate


def main(argv=None) -> int:
    parser = OneLineParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=folder_path, required=True, help="results folder")
    parser.add_argument("--jobs", type=positive_int, default=len(os.sched_getaffinity(0)),
                        help="worker processes of the benchmark (default: the cores)")
    parser.add_argument("--param", type=key_value, action="append", default=[],
                        metavar="NAME=VALUE",
                        help="a parameter of the candidate (repeatable; default: "
                             + " ".join(f"{k}={v}" for k, v in CANDIDATE.items()) + ")")
    parser.add_argument("--checks", nargs="+", choices=("benchmark", "teaching"),
                        default=["benchmark", "teaching"], help="which checks to run")
    parser.add_argument("--participants", nargs="+", default=list(PARTICIPANTS),
                        choices=list(SIMULATED), metavar="P",
                        help="simulated participants of the teaching check "
                             f"({', '.join(SIMULATED)})")
    parser.add_argument("--ship-to", type=Path, default=SHIPPED, metavar="PATH",
                        help=f"the results file (default: {SHIPPED.relative_to(ROOT)})")
    args = parser.parse_args(argv)
    candidate = candidate_params(parser, args.param)
    check_output_folder(parser, args.out)
    args.out.mkdir(parents=True, exist_ok=True)
    rows, sets, failures = [], set(), []
    if "benchmark" in args.checks:
        board = args.out / "benchmark_leaderboard.csv"
        failures = run_study(benchmark(candidate), board, jobs=args.jobs)
        units = study_rows(benchmark(candidate), board)
        sets = {r["demo_set"] for r in units}
        rows += benchmark_rows(units)
    if "teaching" in args.checks:
        try:
            rows += teaching_rows(args.out, candidate, args.participants)
        except subprocess.CalledProcessError as exc:
            print(f"candidate_check.py: lopal-teach failed (exit {exc.returncode}); "
                  f"{args.ship_to} not written", file=sys.stderr)
            return 1
    label = (f"{combined_hash(sets)} (the hash of the benchmark's {len(sets)} sets' hashes; "
             "teaching: its generated initial demonstration)" if sets else
             "teaching: its generated initial demonstration")
    command = shipped_command("python scripts/candidate_check.py",
                              sys.argv[1:] if argv is None else argv,
                              leave_out_with_value=("--ship-to",))
    meta = rerun_provenance(label, command)
    leaderboard.write_csv(args.ship_to, [{**r, **meta} for r in rows], COLUMNS)
    print(f"wrote {args.ship_to}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
