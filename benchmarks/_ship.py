"""``--ship``: a benchmark's figures into the result files shipped in ``docs/results/``.

Every ``benchmarks/bench_<name>.py`` takes the options of :func:`add_options` and, after
its run, hands :func:`ship` what it measured: its row of ``benchmarks.csv`` (the
summary table of README.md and docs/benchmarks.md: ``headline``, ``measured`` and
``baseline``, composed by the script from the figures it printed) replaces the script's
old row, the other rows kept; the CSVs of the script's own tables (``bench_pixels.csv``,
``bench_render.csv``, ``bench_rlpd.csv``) are rewritten. Every row carries the date, the
toolkit version, the hashes of the demo sets used (``-``: none), the command line without
the ``--ship`` options and ``source`` ``rerun``
(:func:`lopal_envs.experiments.provenance.rerun_provenance`); the rows of a table's CSV
also the machine. ``python scripts/make_tables.py`` then regenerates the docs' tables.
"""

from __future__ import annotations

import argparse
import csv
import os
import platform
import sys
from pathlib import Path
from typing import Sequence

from lopal_envs.experiments.provenance import RESULT_COLUMNS, rerun_provenance, shipped_command

RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results"
#: the summary file: one row per benchmark script
SUMMARY = "benchmarks.csv"
SUMMARY_COLUMNS = ("benchmark", "headline", "measured", "baseline", "date", *RESULT_COLUMNS)


def add_options(parser: argparse.ArgumentParser) -> None:
    """``--ship`` and ``--ship-to DIR`` on a benchmark's ``parser``."""
    parser.add_argument("--ship", action="store_true",
                        help="write this run's figures into docs/results/ (the script's row "
                             f"of {SUMMARY}, and its table's CSV where it has one)")
    parser.add_argument("--ship-to", type=Path, metavar="DIR",
                        help="write them into DIR instead (implies --ship; the other rows of "
                             f"DIR/{SUMMARY} are kept)")


def destination(args: argparse.Namespace) -> Path | None:
    """The folder the parsed ``args`` ship into, or None where they do not ask to."""
    return args.ship_to or (RESULTS if args.ship else None)


def command_line(script: str, argv: Sequence[str]) -> str:
    """``python benchmarks/<script>`` with ``argv``, without ``--ship`` and
    ``--ship-to DIR`` (they say where the figures go, not how they were made)."""
    return shipped_command(f"python benchmarks/{script}", argv, leave_out=("--ship",),
                           leave_out_with_value=("--ship-to",))


def machine() -> str:
    """The machine a table's figures were measured on: cores, architecture and the load
    average when they were written (a busy machine lowers the absolute rates)."""
    return f"{os.cpu_count()}-core {platform.machine()}, 1-min load {os.getloadavg()[0]:.1f}"


def write_rows(path: Path, rows: list[dict]) -> None:
    """``rows`` as the CSV ``path``, their columns in the first row's order."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def replaced_row(path: Path, row: dict) -> list[dict]:
    """The rows of ``path`` (none where it is new) with the row of ``row["benchmark"]``
    replaced by ``row`` (in its place; appended where the file has none)."""
    rows = []
    if path.exists():
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
    names = [r["benchmark"] for r in rows]
    if row["benchmark"] in names:
        rows[names.index(row["benchmark"])] = row
    else:
        rows.append(row)
    return rows


def ship(folder: Path, script_file: str, argv: Sequence[str] | None, figures: dict,
         demo_set: str = "-", tables: dict[str, list[dict]] | None = None) -> None:
    """Write a run's figures into ``folder``: ``figures`` (``headline``, ``measured``,
    ``baseline``) as the row of the script ``script_file`` (its ``__file__``) in
    :data:`SUMMARY`, and each of ``tables`` (file name: rows) as that CSV, every row with
    its provenance. ``argv``: the script's arguments (None: ``sys.argv[1:]``);
    ``demo_set``: the demo sets' hashes, space-separated (``-``: none used)."""
    script = Path(script_file).name
    given = sys.argv[1:] if argv is None else list(argv)
    provenance = rerun_provenance(demo_set, command_line(script, given))
    values = {"benchmark": script, **figures, **provenance}
    if set(values) != set(SUMMARY_COLUMNS):
        raise ValueError(f"a {SUMMARY} row has the columns {', '.join(SUMMARY_COLUMNS)}; "
                         f"got {', '.join(values)}")
    row = {column: values[column] for column in SUMMARY_COLUMNS}
    write_rows(folder / SUMMARY, replaced_row(folder / SUMMARY, row))
    written = [SUMMARY]
    where = {"date": provenance["date"], "machine": machine()}
    for name, rows in (tables or {}).items():
        write_rows(folder / name, [{**r, **where, **provenance} for r in rows])
        written.append(name)
    print(f"shipped into {folder}: {', '.join(written)}")
