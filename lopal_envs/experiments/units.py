"""What the runner and its backends exchange: units, their results, the study and
backend protocols. The bottom of the runner: the backends and the runner build on it.

A *study* (the LfD protocol, the teaching study) is a plan of independent *units*, each
producing leaderboard rows with known keys; a *backend* computes units and hands back a
:class:`UnitResult` per unit (see :mod:`lopal_envs.experiments.runner`).
"""

from __future__ import annotations

import traceback
from concurrent.futures import Future
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

from lopal_envs.experiments.leaderboard import Schema

__all__ = [
    "Backend",
    "FileBytes",
    "Study",
    "Unit",
    "UnitFailure",
    "UnitResult",
    "execute_unit",
    "one_blas_thread",
]


@dataclass(frozen=True)
class Unit:
    """One independent piece of a study.

    Attributes
    ----------
    name : str
        Shown in the progress bar and in failure reports (``"session 3, n_demos 5"``).
    keys : tuple of tuple of str
        Leaderboard keys of every row the unit produces (canonical text).
    spec : object
        What the study's ``run`` needs to compute the unit (picklable).
    artifacts : tuple of str
        Files (relative to the run folder) the unit writes besides its rows, e.g. a
        video: a unit whose rows are all there but an artifact is missing is run again
        (its rows are then dropped as already written).
    """

    name: str
    keys: tuple
    spec: object
    artifacts: tuple = ()


@dataclass
class UnitFailure:
    """Part of a unit (a method, or the whole unit) raised; nothing is written for it."""

    unit: str
    part: str
    error: str
    traceback: str

    def __str__(self) -> str:
        return f"{self.part} failed in {self.unit}: {self.error}"


@dataclass
class UnitResult:
    """What a worker returns: rows, failures, and files for the driver to write.

    ``artifacts`` maps a path relative to the run folder to an object with
    ``save(path)`` (a :class:`lopal.Demonstration`).
    """

    rows: list = field(default_factory=list)
    failures: list = field(default_factory=list)
    artifacts: dict = field(default_factory=dict)


@dataclass(frozen=True)
class FileBytes:
    """An artifact that is a whole file's content (a video made in a worker)."""

    data: bytes

    def save(self, path) -> Path:
        from lopal.atomic import atomic_write

        with atomic_write(path) as fh:
            fh.write(self.data)
        return Path(path)


class Study(Protocol):
    """What the runner needs from a study (picklable: it is sent to workers)."""

    schema: Schema

    def plan(self) -> list[Unit]:
        """Every unit of the study, in the order to run them."""

    def open(self):
        """Per-worker context (called once in each worker before its first unit)."""

    def run(self, spec, todo: frozenset, context) -> UnitResult:
        """Compute the rows of one unit whose keys are in ``todo``."""

    def close(self, context) -> None:
        """Release the context."""


class Backend(Protocol):
    """Where units are computed. ``submit`` returns a :class:`concurrent.futures.Future`
    of a :class:`UnitResult`; ``capacity`` units at a time."""

    capacity: int

    def start(self, study: Study) -> None: ...

    def submit(self, unit: Unit, todo: frozenset) -> Future: ...

    def stop(self, cancel: bool) -> None: ...


def execute_unit(study: Study, context, unit: Unit, todo: frozenset) -> UnitResult:
    """Run one unit; an exception becomes a :class:`UnitFailure` with its traceback."""
    try:
        return study.run(unit.spec, todo, context)
    except Exception as exc:  # one failing unit must not stop the others
        return UnitResult(failures=[UnitFailure(unit.name, "unit",
                                                f"{type(exc).__name__}: {exc}",
                                                traceback.format_exc())])


def one_blas_thread():
    """Limit this process to one BLAS thread; returns the limiter (``restore_original_limits``).

    Every place that computes units calls it: the driver (``jobs=1``), each pool worker
    and each Ray actor. EM's many tiny (D x D) solves gain nothing from threads and,
    with cores shared between workers, run 10-50x slower with them (measured).
    """
    from threadpoolctl import threadpool_limits

    return threadpool_limits(1)
