"""The leaderboard: one CSV schema for every study, appended exactly once per row key.

The format is plain CSV with a header row. Every append takes an inter-process lock
(:class:`filelock.FileLock` on ``<file>.lock``), re-reads the keys that other writers
appended since it last looked, drops the rows whose key is already there, writes the
rest in one ``write``, then flushes and fsyncs. So any number of runs appending to one
file produce each row exactly once (the check and the write happen under one lock), two
appends never interleave, and a finished row survives a crash. A run killed *during* a
write can leave a torn last line; readers ignore it and the next append cuts it off, so
that unit is simply computed again.

A lock wait that times out is retried, never given up: the rows of a unit that was
computed are not lost because another process held the file for long.

Columns come from a :class:`Schema`: generic key columns (the env id and its kwargs,
never an env-specific column), the study's own key columns, the metrics declared for the
study in :mod:`lopal_envs.experiments.metrics`, then provenance.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Mapping, Sequence

from filelock import FileLock, Timeout

from lopal.atomic import atomic_write

__all__ = [
    "INFO_COLUMNS",
    "Leaderboard",
    "LeaderboardError",
    "Schema",
    "format_value",
    "parse_float",
    "read_rows",
    "row_key",
    "write_csv",
]

#: Provenance of every row: the toolkit version, the numerical platform and when the row
#: was computed (:func:`lopal_envs.experiments.provenance.row_provenance`).
INFO_COLUMNS = ("lopal_version", "platform", "timestamp")


class LeaderboardError(ValueError):
    """A leaderboard file is malformed, is not a file, or has other columns than expected."""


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


@dataclass(frozen=True)
class Schema:
    """The columns of one study's leaderboard.

    Attributes
    ----------
    study : str
        Name of the study in the metric registry (``"lfd"``, ``"teaching"``, ``"rlpd"``).
    key_columns : tuple of str
        What identifies a row: a re-run skips rows whose key is in the file.
    metric_columns : tuple of str
        Declared in :mod:`lopal_envs.experiments.metrics` for this study, in order.
    """

    study: str
    key_columns: tuple
    metric_columns: tuple

    @classmethod
    def for_study(cls, study: str, key_columns: Sequence[str]) -> "Schema":
        from lopal_envs.experiments.metrics import study_metrics

        return cls(study, tuple(key_columns), tuple(m.name for m in study_metrics(study)))

    @property
    def columns(self) -> list[str]:
        return [*self.key_columns, *self.metric_columns, *INFO_COLUMNS]

    def key(self, row: Mapping) -> tuple[str, ...]:
        return row_key(row, self.key_columns)


def _complete_lines(data: bytes) -> tuple[list[str], int]:
    """Decoded lines of ``data`` that end with a newline, and the bytes they span."""
    end = data.rfind(b"\n") + 1  # the piece after the last newline is empty or torn
    text = data[:end].decode("utf-8", errors="replace")
    return text.split("\n")[:-1], end


def _parse_lines(path: Path, lines: list[str], first_line: int) -> list[list[str]]:
    try:
        return list(csv.reader(lines))
    except csv.Error as exc:
        raise LeaderboardError(f"{path}: not a valid CSV file near line {first_line} "
                               f"({exc})") from exc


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


def _check_is_file(path: Path) -> None:
    if path.exists() and not path.is_file():
        raise LeaderboardError(f"{path}: is not a file (a leaderboard is a CSV file)")


class Leaderboard:
    """One leaderboard CSV, its lock and an index of the row keys it holds.

    The index is kept up to date incrementally: each look reads only what was appended
    since the last one (by this or any other process), so checking for done units stays
    cheap on a file of thousands of rows.

    Parameters
    ----------
    path : path-like
        Created (with its header) on the first append.
    columns : sequence of str
        The header; an existing file must have exactly these columns.
    key_columns : sequence of str
        The columns that identify a row.
    lock_timeout : float
        Seconds of one lock wait; a wait that times out calls ``on_wait`` and waits again.
    on_wait : callable, optional
        ``on_wait(message)`` each time a lock wait timed out (default: print to stderr).
    """

    def __init__(self, path, columns: Sequence[str], key_columns: Sequence[str], *,
                 lock_timeout: float = 60.0, on_wait: Callable[[str], None] | None = None):
        self.path = Path(path)
        _check_is_file(self.path)
        self.columns = list(columns)
        self.key_columns = list(key_columns)
        missing = [c for c in self.key_columns if c not in self.columns]
        if missing:
            raise ValueError(f"key columns {missing} are not among the columns")
        self._key_index = [self.columns.index(c) for c in self.key_columns]
        self.lock_timeout = float(lock_timeout)
        self.on_wait = on_wait
        self._lock = FileLock(str(self.path) + ".lock")
        self._offset = 0
        self._keys: set[tuple[str, ...]] = set()

    @classmethod
    def of(cls, path, schema: Schema, **kwargs) -> "Leaderboard":
        return cls(path, schema.columns, schema.key_columns, **kwargs)

    # ------------------------------------------------------------------ locking
    def _acquire(self):
        while True:
            try:
                return self._lock.acquire(timeout=self.lock_timeout)
            except Timeout:
                message = (f"waiting for the lock {self._lock.lock_file}, held by another "
                           f"process for over {self.lock_timeout:g} s (rows are kept and "
                           "written once it is free)")
                if self.on_wait is not None:
                    self.on_wait(message)
                else:
                    import sys

                    print(f"warning: {message}", file=sys.stderr)

    # ------------------------------------------------------------------ reading
    def _refresh(self) -> None:
        """Index the complete rows appended since the last look (call under the lock)."""
        try:
            size = self.path.stat().st_size
        except FileNotFoundError:
            self._offset, self._keys = 0, set()
            return
        if size < self._offset:  # replaced or truncated by someone: start over
            self._offset, self._keys = 0, set()
        if size == self._offset:
            return
        with open(self.path, "rb") as fh:
            fh.seek(self._offset)
            lines, used = _complete_lines(fh.read(size - self._offset))
        if not lines:
            return
        first_line = 1
        if self._offset == 0:
            header = _parse_lines(self.path, lines[:1], 1)[0]
            if header != self.columns:
                raise LeaderboardError(
                    f"{self.path}: has columns {header}, expected {self.columns}; write to "
                    "another file (e.g. another --out folder)")
            lines = lines[1:]
            first_line = 2
        width = len(self.columns)
        for fields in _parse_lines(self.path, lines, first_line):
            if len(fields) != width:
                raise LeaderboardError(
                    f"{self.path}: a line has {len(fields)} fields, the header has {width} "
                    "(the file is corrupt; move it away to start afresh)")
            self._keys.add(tuple(fields[i] for i in self._key_index))
        self._offset += used

    def keys(self) -> set[tuple[str, ...]]:
        """Keys of every complete row in the file now."""
        _check_is_file(self.path)
        if not self.path.exists():
            return set()
        self._acquire()
        try:
            self._refresh()
        finally:
            self._lock.release()
        return set(self._keys)

    def rows(self) -> list[dict[str, str]]:
        """Every complete row, as dicts of text cells."""
        return read_rows(self.path)

    # ------------------------------------------------------------------ writing
    def append(self, rows: Iterable[Mapping]) -> int:
        """Append the rows whose key is not in the file yet; returns how many were written.

        Raises
        ------
        LeaderboardError
            If the file has other columns, or a row misses or adds a column.
        """
        rows = list(rows)
        for row in rows:
            missing = [c for c in self.columns if c not in row]
            extra = [c for c in row if c not in self.columns]
            if missing or extra:
                raise LeaderboardError(
                    f"row for {self.path} does not match its columns (missing: {missing}, "
                    f"unexpected: {extra})")
        if not rows:
            return 0
        _check_is_file(self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._acquire()
        try:
            with open(self.path, "a+b") as fh:  # O_APPEND: every write lands at the end
                _cut_torn_tail(fh)
                fh.flush()
                self._refresh()
                buffer = io.StringIO()
                writer = csv.writer(buffer, lineterminator="\n")
                if self._offset == 0:
                    writer.writerow(self.columns)
                fresh = {}
                for row in rows:  # a key given twice in one call is written once too
                    key = row_key(row, self.key_columns)
                    if key not in self._keys and key not in fresh:
                        fresh[key] = row
                for row in fresh.values():
                    writer.writerow([format_value(row[c]) for c in self.columns])
                data = buffer.getvalue().encode("utf-8")
                if fresh or self._offset == 0:
                    fh.write(data)
                    fh.flush()
                    os.fsync(fh.fileno())
                    self._offset += len(data)
                    self._keys.update(fresh)
        finally:
            self._lock.release()
        return len(fresh)


def read_rows(path: str | os.PathLike, *, lock_timeout: float = 60.0) -> list[dict[str, str]]:
    """All complete rows of a leaderboard (or any CSV written here), as dicts of text cells.

    A missing file reads as no rows.

    Raises
    ------
    LeaderboardError
        If the path is not a file, a complete line has the wrong number of fields or
        the header is invalid.
    """
    path = Path(path)
    _check_is_file(path)
    if not path.exists():
        return []
    with FileLock(str(path) + ".lock", timeout=lock_timeout):
        data = path.read_bytes()
    lines, _ = _complete_lines(data)
    if not lines:
        return []
    parsed = _parse_lines(path, lines, 1)
    header, body = parsed[0], parsed[1:]
    if not header or len(set(header)) != len(header):
        raise LeaderboardError(f"{path}: line 1 is not a header of unique column names")
    out = []
    for number, fields in enumerate(body, start=2):
        if len(fields) != len(header):
            raise LeaderboardError(
                f"{path}: line {number} has {len(fields)} fields, the header has "
                f"{len(header)} (the file is corrupt; move it away to start afresh)")
        out.append(dict(zip(header, fields, strict=True)))
    return out


def write_csv(path: str | os.PathLike, rows: Iterable[Mapping], columns: Sequence[str]) -> Path:
    """Write a whole CSV (summaries, statistics) atomically: readers never see half a file."""
    path = Path(path)
    with atomic_write(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(columns)
        for row in rows:
            writer.writerow([format_value(row.get(c)) for c in columns])
    return path
