"""Append-only leaderboard CSV that concurrent runs can share and killed runs can resume.

The format is plain CSV with a header row. Every append takes an inter-process lock
(:class:`filelock.FileLock` on ``<file>.lock``), writes whole rows in one ``write``, then
flushes and fsyncs, so two runs appending at once never interleave and a finished row
survives a crash. A run killed *during* a write can leave a torn last line; readers
ignore it and the next append cuts it off, so the unit is simply recomputed.

Nothing here knows about envs or methods: callers pass their own column list and key
columns (``lopal-evaluate`` and ``lopal-teach`` both do).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path
from typing import Iterable, Mapping, Sequence

from filelock import FileLock

from lopal.atomic import atomic_write

__all__ = [
    "LeaderboardError",
    "append_rows",
    "existing_keys",
    "format_value",
    "parse_float",
    "read_rows",
    "row_key",
    "write_csv",
]


class LeaderboardError(ValueError):
    """A leaderboard file is malformed or has other columns than expected."""


def format_value(value) -> str:
    """Canonical text of a cell: floats round-trip exactly, booleans are 0 / 1.

    ``None`` and NaN become ``nan``; dicts and lists become compact, key-sorted JSON;
    newlines are replaced by spaces so that one row is always one line.
    """
    if value is None:
        return "nan"
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, int):
        return str(int(value))
    if isinstance(value, float):
        return "nan" if math.isnan(value) else repr(float(value))  # np.float64 too
    if hasattr(value, "item") and getattr(value, "ndim", 1) == 0:  # numpy scalars
        return format_value(value.item())
    if isinstance(value, (dict, list, tuple)):
        return json.dumps(value, sort_keys=True, separators=(",", ":"))
    return str(value).replace("\r", " ").replace("\n", " ")


def parse_float(text: str) -> float:
    """Float value of a cell (``nan`` for empty or non-numeric cells)."""
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


def row_key(row: Mapping, key_columns: Sequence[str]) -> tuple[str, ...]:
    """The identity of a row: its key columns as canonical text."""
    return tuple(format_value(row[c]) for c in key_columns)


def _lock(path: Path, timeout: float) -> FileLock:
    return FileLock(str(path) + ".lock", timeout=timeout)


def _complete_lines(data: str) -> list[str]:
    """Lines of ``data`` that end with a newline (a torn last line is dropped)."""
    lines = data.split("\n")
    return lines[:-1]  # the piece after the last newline is empty or torn


def _parse(path: Path, data: str) -> tuple[list[str] | None, list[dict[str, str]]]:
    lines = _complete_lines(data)
    if not lines:
        return None, []
    try:
        parsed = list(csv.reader(lines))
    except csv.Error as exc:
        raise LeaderboardError(f"{path}: not a valid CSV file ({exc})") from exc
    header, body = parsed[0], parsed[1:]
    if not header or len(set(header)) != len(header):
        raise LeaderboardError(f"{path}: line 1 is not a header of unique column names")
    rows = []
    for number, fields in enumerate(body, start=2):
        if len(fields) != len(header):
            raise LeaderboardError(
                f"{path}: line {number} has {len(fields)} fields, the header has "
                f"{len(header)} (the file is corrupt; move it away to start afresh)"
            )
        rows.append(dict(zip(header, fields, strict=True)))
    return header, rows


def _cut_torn_tail(fh, chunk: int = 1 << 16) -> None:
    """Truncate an open binary file after its last newline (drops a torn last row)."""
    size = fh.seek(0, os.SEEK_END)
    if size == 0:
        return
    fh.seek(size - 1)
    if fh.read(1) == b"\n":
        return
    end = size
    while end > 0:
        start = max(0, end - chunk)
        fh.seek(start)
        found = fh.read(end - start).rfind(b"\n")
        if found >= 0:
            fh.truncate(start + found + 1)
            return
        end = start
    fh.truncate(0)


def read_rows(path: str | os.PathLike, *, lock_timeout: float = 60.0) -> list[dict[str, str]]:
    """All complete rows of a leaderboard, as dicts of text cells.

    A missing file reads as no rows.

    Raises
    ------
    LeaderboardError
        If a complete line has the wrong number of fields or the header is invalid.
    """
    path = Path(path)
    if not path.exists():
        return []
    with _lock(path, lock_timeout):
        data = path.read_bytes().decode("utf-8", errors="replace")
    return _parse(path, data)[1]


def existing_keys(path: str | os.PathLike, key_columns: Sequence[str]) -> set[tuple[str, ...]]:
    """Keys of the rows already in ``path`` (for resuming a run)."""
    return {row_key(r, key_columns) for r in read_rows(path)}


def append_rows(path: str | os.PathLike, rows: Iterable[Mapping], columns: Sequence[str],
                *, lock_timeout: float = 60.0) -> int:
    """Append ``rows`` to the leaderboard at ``path`` atomically with respect to other writers.

    Parameters
    ----------
    path : path-like
        Created (with its header) if missing.
    rows : iterable of mapping
        Each must hold every name of ``columns`` (extra keys are an error too).
    columns : sequence of str
        The header; an existing file must have exactly these columns.

    Returns
    -------
    int
        The number of rows written.

    Raises
    ------
    LeaderboardError
        If the file has other columns or a row misses or adds a column.
    """
    path = Path(path)
    columns = list(columns)
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    n = 0
    for row in rows:
        missing = [c for c in columns if c not in row]
        extra = [c for c in row if c not in columns]
        if missing or extra:
            raise LeaderboardError(
                f"row for {path} does not match its columns (missing: {missing}, "
                f"unexpected: {extra})"
            )
        writer.writerow([format_value(row[c]) for c in columns])
        n += 1
    if n == 0:
        return 0
    path.parent.mkdir(parents=True, exist_ok=True)
    with _lock(path, lock_timeout):
        with open(path, "a+b") as fh:  # O_APPEND: every write lands at the end
            _cut_torn_tail(fh)
            fh.seek(0)
            first = fh.readline().decode("utf-8", errors="replace")
            header = next(csv.reader([first])) if first.endswith("\n") else None
            if header is None:
                header_buffer = io.StringIO()
                csv.writer(header_buffer, lineterminator="\n").writerow(columns)
                fh.write(header_buffer.getvalue().encode("utf-8"))
            elif header != columns:
                raise LeaderboardError(
                    f"{path}: has columns {header}, expected {columns}; write to another "
                    "file (e.g. another --out folder)"
                )
            fh.write(buffer.getvalue().encode("utf-8"))
            fh.flush()
            os.fsync(fh.fileno())
    return n


def write_csv(path: str | os.PathLike, rows: Iterable[Mapping], columns: Sequence[str]) -> Path:
    """Write a whole CSV (summaries, statistics) atomically: readers never see half a file."""
    path = Path(path)
    with atomic_write(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(columns)
        for row in rows:
            writer.writerow([format_value(row.get(c)) for c in columns])
    return path
