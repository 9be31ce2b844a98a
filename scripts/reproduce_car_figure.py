"""Reproduce the paper's car results (Sec. IV-C, Fig. 4-5) and check its statistical claims.

Runs ``lopal-evaluate`` on ``lopal/CarTrack-v0`` with the shipped 15 demonstrations,
GMR, P-GMR, LP-GMR and LP-GMR+I, 50 sessions (resumable: re-run the same command
after an interruption), then prints the paper's two claims next to the measured ones:

1. P-GMR and LP-GMR yield fewer penalties than GMR (paper: p < 0.001, smallest
   |r| = 0.98, CI95 [0.95, 0.99]);
2. LP-GMR+I reduces penalties further with one or two demonstrations (paper:
   p < 0.006, smallest |r| = 0.73, CI95 [0.38, 0.97]).

Usage::

    python scripts/reproduce_car_figure.py --jobs 2 --out results/paper
    python scripts/reproduce_car_figure.py --sessions 5 -- --track 3   # extra lopal-evaluate args
    python scripts/reproduce_car_figure.py --ship   # also rewrite docs/results/car_protocol.csv
    python scripts/reproduce_car_figure.py --sessions 10 --with-rollouts --out runs/paper_preset \
        --ship-to docs/results/paper_preset.csv -- --preset paper --max-demos 5

``--ship`` copies the run's figure to ``docs/images/car_penalties_vs_demos.png`` and writes its means (penalised path of the reference, every method and
training-set size, and the demos' mean and best) into ``docs/results/car_protocol.csv``,
the file the README's table is generated from (``python scripts/make_tables.py``);
``--ship-to PATH`` writes them to another file instead (the paper preset's table in
docs/fidelity.md). With ``--with-rollouts`` the file also holds every method's
closed-loop penalised path (column ``METHOD closed``) and laps completed (``METHOD laps``,
a fraction of the sessions).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from lopal_envs._parser import positive_int
from lopal_envs.cli import evaluate
from lopal_envs.experiments.leaderboard import parse_float, read_rows, write_csv
from lopal_envs.experiments.provenance import git_revision, rerun_provenance, ship_result
from lopal_envs.experiments.statistics import format_table

SHIPPED = Path(__file__).parents[1] / "docs" / "results" / "car_protocol.csv"
#: the README's figure, the run's own plot of METRIC (shipped with the default CSV)
FIGURE = Path(__file__).parents[1] / "docs" / "images" / "car_penalties_vs_demos.png"
COLUMNS = ("n_demos", "column", "value", "sessions", "date", "code", "toolkit_version",
           "demo_set", "command", "source")

METRIC = "ref_penalty_path_fraction"
CLAIMS = [
    # (description, [(better, baseline)], n_demos allowed (None: all), paper's figures)
    ("P-GMR and LP-GMR vs GMR", [("p-gmr", "gmr"), ("lp-gmr", "gmr")], None,
     "p < 0.001, smallest |r| = 0.98, CI95 [0.95, 0.99]"),
    ("LP-GMR+I vs P-GMR and LP-GMR, 1-2 demos", [("lp-gmr+i", "p-gmr"), ("lp-gmr+i", "lp-gmr")],
     {1, 2}, "p < 0.006, smallest |r| = 0.73, CI95 [0.38, 0.97]"),
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--sessions", type=positive_int, default=50, help="sessions (the paper: 50)")
    parser.add_argument("--jobs", type=positive_int, default=2, help="worker processes")
    parser.add_argument("--out", type=Path, default=Path("results/paper"), help="output folder")
    parser.add_argument("--with-rollouts", action="store_true",
                        help="also run the closed-loop episodes (the paper's Fig. 5 scores "
                             "the generated motions open loop)")
    parser.add_argument("extra", nargs="*", metavar="-- LOPAL_EVALUATE_ARGS",
                        help="further lopal-evaluate options, after '--'")
    parser.add_argument("--ship", action="store_true",
                        help=f"write the means into {SHIPPED.relative_to(SHIPPED.parents[2])}")
    parser.add_argument("--ship-to", type=Path, metavar="PATH",
                        help="write the means into PATH instead (implies --ship)")
    return parser


def ship(out: Path, sessions: int, command: str, path: Path = SHIPPED) -> int:
    """The means of ``out/summary.csv`` as the shipped result file; returns its rows."""
    summary = [r for r in read_rows(out / "summary.csv")]
    demo_set = " ".join(sorted({r["demo_set"] for r in read_rows(out / "leaderboard.csv")}))
    meta = {"sessions": sessions, "code": git_revision(Path(__file__).parent),
            **rerun_provenance(demo_set, command)}
    rows = []
    for r in summary:
        column = {METRIC: r["method"], "demo_penalty_path_fraction_mean": "demos_mean",
                  "demo_penalty_path_fraction_min": "demos_min",
                  "rollout_penalty_path_fraction": f"{r['method']} closed",
                  "rollout_completed": f"{r['method']} laps"}.get(r["metric"])
        if column is None or (column.startswith("demos") and r["method"] != "gmr"):
            continue  # the demos' figures are the same in every method's rows
        if not math.isfinite(parse_float(r["mean"])):
            continue  # a metric of the closed loop, which this run did not drive
        rows.append({"n_demos": int(r["n_demos"]), "column": column, "value": r["mean"],
                     **meta})
    write_csv(path, sorted(rows, key=lambda r: (r["n_demos"], r["column"])), COLUMNS)
    return len(rows)


def claim_rows(stats_rows, pairs, allowed) -> list[dict]:
    """Statistics rows of ``pairs`` (better, baseline), oriented as better - baseline."""
    out = []
    for row in stats_rows:
        if row["metric"] != METRIC or (allowed is not None and int(row["n_demos"]) not in allowed):
            continue
        for better, baseline in pairs:
            sign = {(better, baseline): 1.0, (baseline, better): -1.0}.get(
                (row["method_a"], row["method_b"]))
            if sign is None:
                continue
            r = sign * parse_float(row["r"])
            low, high = sign * parse_float(row["ci_low"]), sign * parse_float(row["ci_high"])
            out.append({"n_demos": int(row["n_demos"]), "pair": f"{better} vs {baseline}",
                        "n_pairs": int(row["n_pairs"]), "p_value": parse_float(row["p_value"]),
                        "r": r, "ci_low": min(low, high), "ci_high": max(low, high)})
    return sorted(out, key=lambda r: (r["pair"], r["n_demos"]))


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    argv_eval = ["--env", "lopal/CarTrack-v0", "--methods", "gmr", "p-gmr", "lp-gmr",
                 "lp-gmr+i", "--sessions", str(args.sessions), "--jobs", str(args.jobs),
                 "--out", str(args.out), "--plot-metric", METRIC, "--stat-metrics", METRIC]
    if not args.with_rollouts:
        argv_eval.append("--no-rollout")
    code = evaluate.main(argv_eval + list(args.extra))
    if code not in (0, 1):
        return code
    stats_rows = read_rows(args.out / "statistics.csv")
    print("\nThe paper's claims (r < 0: the first method has fewer penalties)")
    for description, pairs, allowed, paper in CLAIMS:
        rows = claim_rows(stats_rows, pairs, allowed)
        print(f"\n{description}; paper: {paper}")
        if not rows:
            print("  no comparison available")
            continue
        print(format_table(rows, ["n_demos", "pair", "n_pairs", "p_value", "r", "ci_low",
                                  "ci_high"]))
        finite = [r for r in rows if not math.isnan(r["p_value"])]
        if finite:
            worst = max(finite, key=lambda r: r["p_value"])
            weakest = min(finite, key=lambda r: abs(r["r"]))
            favourable = sum(r["r"] < 0 for r in finite)
            print(f"  the first method has fewer penalties (r < 0) in {favourable} of "
                  f"{len(finite)} comparisons")
            print(f"  measured: p <= {worst['p_value']:.3g} (largest, n_demos "
                  f"{worst['n_demos']}, {worst['pair']}); smallest |r| = {abs(weakest['r']):.2f} "
                  f"(n_demos {weakest['n_demos']}, {weakest['pair']}), CI95 "
                  f"[{weakest['ci_low']:.2f}, {weakest['ci_high']:.2f}]")
    if args.ship or args.ship_to:
        path = args.ship_to or SHIPPED
        ship_result("python scripts/reproduce_car_figure.py",
                    argv if argv is not None else sys.argv[1:], path,
                    lambda to, command: ship(args.out, args.sessions, command, to),
                    figure=(args.out / f"{METRIC}_vs_demos.png", FIGURE)
                    if path == SHIPPED else None)
    return code


if __name__ == "__main__":
    sys.exit(main())
