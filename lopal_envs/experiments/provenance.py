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
"""

from __future__ import annotations

import hashlib
from datetime import datetime, timezone
from typing import Sequence

import numpy as np

import lopal
from lopal_envs.fingerprint import platform_summary

__all__ = ["HASH_LENGTH", "demo_hash", "demo_set_hash", "row_provenance"]

HASH_LENGTH = 16  # hex digits: 64 bits, ample to tell demo sets apart

_ARRAYS = ("poses", "penalties", "actions", "observations", "rewards")


def demo_hash(demo) -> str:
    """Hash of one demonstration's data (hex, :data:`HASH_LENGTH` digits)."""
    h = hashlib.sha256()
    for name in _ARRAYS:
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


def row_provenance() -> dict:
    """``{"lopal_version", "platform", "timestamp"}`` of a row computed now, here."""
    return {"lopal_version": lopal.__version__, "platform": platform_summary(),
            "timestamp": datetime.now(timezone.utc).isoformat(timespec="seconds")}
