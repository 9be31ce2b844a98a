"""Provenance of leaderboard rows: which data, which toolkit, which numerical platform.

A row's key holds the hash of the whole demo set (so rows of a changed set are keyed
apart, never mixed with the old ones) and its metrics the hash of the training subset.
The hash covers every data field of :class:`lopal.Demonstration` (arrays as float64 with
their shapes, the continuous ``quality`` where recorded, ``dt``, the episode flags,
``env_id``), not ``meta``: two files with the
same data and other notes hash the same.

:func:`row_provenance` is every row's ``INFO_COLUMNS``: the toolkit version (a release
that changes a default keys its rows apart), the numerical platform the row was computed
on (:func:`lopal_envs.fingerprint.platform_summary`: on a cluster each row names its own
node's) and the time.

The result files shipped in ``docs/results/`` (the docs' tables are generated from them,
``scripts/make_tables.py``) carry :data:`RESULT_COLUMNS` in every row;
:func:`rerun_provenance` gives them for figures this toolkit has just computed,
:func:`shipped_command` the command line that did it, :func:`git_revision` the commit
of the code, and :func:`ship_result` is a result script's ``--ship`` / ``--ship-to``.
"""

from __future__ import annotations

import hashlib
import os
import shlex
import shutil
import subprocess
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np

import lopal
from lopal_envs.fingerprint import platform_summary

__all__ = ["HASH_LENGTH", "RESULT_COLUMNS", "combined_hash", "demo_hash", "demo_set_hash",
           "git_revision", "rerun_provenance", "row_provenance", "ship_result",
           "shipped_command"]

HASH_LENGTH = 16  # hex digits: 64 bits, ample to tell demo sets apart
#: the provenance columns of every shipped result file's rows: ``source`` is ``rerun`` or
#: ``transcribed from <doc> (...)`` (figures copied from an earlier release's docs)
RESULT_COLUMNS = ("toolkit_version", "demo_set", "command", "source")

# The hash's format, frozen (not lopal.demonstration.SAMPLE_FIELDS): a field added to
# demonstrations later enters the hash only where present, so old sets keep their hash.
_HASHED_ARRAYS = ("poses", "penalties", "actions", "observations", "rewards")


def demo_hash(demo) -> str:
    """Hash of one demonstration's data (hex, :data:`HASH_LENGTH` digits)."""
    h = hashlib.sha256()
    for name in _HASHED_ARRAYS:
        value = getattr(demo, name)
        if value is None:
            h.update(f"{name}:none;".encode())
            continue
        array = np.ascontiguousarray(value, dtype=np.float64)
        h.update(f"{name}:{array.shape};".encode())
        h.update(array.tobytes())
    if getattr(demo, "quality", None) is not None:  # absent: the hash of older files
        h.update(b"quality;" + np.ascontiguousarray(demo.quality, dtype=np.float64).tobytes())
    h.update(repr((demo.dt, bool(demo.terminated), bool(demo.truncated),
                   demo.env_id)).encode())
    return h.hexdigest()[:HASH_LENGTH]


def demo_set_hash(demos: Sequence) -> str:
    """Hash of an ordered sequence of demonstrations (order matters)."""
    h = hashlib.sha256()
    for demo in demos:
        h.update(demo_hash(demo).encode())
    return h.hexdigest()[:HASH_LENGTH]


def combined_hash(hashes: Iterable[str]) -> str:
    """One hash (:data:`HASH_LENGTH` hex digits) for many demo sets: SHA-256 of their
    distinct hashes, sorted and space-separated (a study's units each fit their own set)."""
    return hashlib.sha256(" ".join(sorted(set(hashes))).encode()).hexdigest()[:HASH_LENGTH]


def row_provenance() -> dict:
    """``{"lopal_version", "platform", "timestamp"}`` of a row computed now, here."""
    return {"lopal_version": lopal.__version__, "platform": platform_summary(),
            "timestamp": datetime.now(timezone.utc).isoformat(timespec="seconds")}


def rerun_provenance(demo_set: str, command: str) -> dict:
    """A shipped result row's :data:`RESULT_COLUMNS` and ``date`` for figures computed
    now by this toolkit (``source`` ``rerun``); ``demo_set``: the set's
    :func:`demo_set_hash` (several sets: their hashes, space-separated)."""
    return {"date": datetime.now(timezone.utc).date().isoformat(),
            "toolkit_version": lopal.__version__, "demo_set": demo_set, "command": command,
            "source": "rerun"}


def shipped_command(program: str, argv: Sequence[str], leave_out: Sequence[str] = (),
                    leave_out_with_value: Sequence[str] = ()) -> str:
    """``program`` and ``argv`` as one shell line, without the flags in ``leave_out``
    and the options in ``leave_out_with_value`` with their value (``--opt V`` or
    ``--opt=V``): those that only say where the figures go, e.g. ``--ship``,
    ``--ship-to PATH``."""
    kept, args = [], iter(argv)
    for arg in args:
        if arg in leave_out_with_value:
            next(args, None)  # its value
        elif arg not in leave_out and not any(arg.startswith(f"{o}=")
                                              for o in leave_out_with_value):
            kept.append(arg)
    return " ".join([program, *(shlex.quote(a) for a in kept)])


def git_revision(folder: str | os.PathLike) -> str:
    """The short commit of the git checkout holding ``folder``; "unknown" outside one
    (an installed wheel) or without git."""
    try:
        done = subprocess.run(["git", "log", "-1", "--format=%h"], capture_output=True,
                              text=True, cwd=folder)
    except OSError:
        return "unknown"
    revision = done.stdout.strip()
    return revision if done.returncode == 0 and revision else "unknown"


def ship_result(program: str, argv: Sequence[str], path: str | os.PathLike,
                write: Callable[[Path, str], int],
                figure: tuple[str | os.PathLike, str | os.PathLike] | None = None) -> None:
    """A result script's ``--ship`` / ``--ship-to PATH``: ``write(path, command)`` writes
    the rows and returns how many, ``command`` being ``program`` and ``argv`` without those
    two options (:func:`shipped_command`); ``figure`` ``(made, shipped)`` copies the run's
    plot over the shipped one too. Each step is printed."""
    command = shipped_command(program, argv, leave_out=("--ship",),
                              leave_out_with_value=("--ship-to",))
    print(f"wrote {write(Path(path), command)} rows to {path}")
    if figure is not None:
        shutil.copyfile(*figure)
        print(f"copied the run's figure to {figure[1]}")
