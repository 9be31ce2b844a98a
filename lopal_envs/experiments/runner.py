"""The one resumable runner of every study: units, workers, failures, progress, shutdown.

A *study* (the LfD protocol, the teaching study) is a plan of independent *units*, each
producing leaderboard rows with known keys. :func:`run_study` computes the units whose
rows are not in the leaderboard yet and appends their rows as each finishes:

- **Resume by key.** Units whose every row key is in the file are skipped; a unit whose
  rows are partly there computes only the missing ones (``todo``).
- **Exactly once.** Workers only compute and *return* rows (and artifacts, e.g. a
  teaching trial's demonstration); the driver writes them. The leaderboard re-reads its
  keys under its lock right before each append and drops rows already there, so any
  number of runs (or backends) on one file write each row once. While a unit is being
  computed its driver holds a byte-range lock on ``<leaderboard>.claims`` (released by
  the OS if the driver dies), so concurrent runs split the units instead of computing
  each one twice; a run that finds only claimed units left waits for them.
- **Failures** of one unit (or of one method inside it) are reported with the worker's
  traceback in ``failures.log`` and never stop the others; nothing is written for them,
  so a re-run retries them.
- **Shutdown.** SIGINT and SIGTERM stop the workers before the driver exits; a worker
  whose driver died (even by SIGKILL) exits within a second (it watches its parent).

Backends (:func:`~lopal_envs.experiments.backends.make_backend`): in this process
(``jobs=1``), a pool of spawned processes (``jobs > 1``,
:mod:`~lopal_envs.experiments.local_backend`), or Ray actors on a local instance or a
cluster (:mod:`~lopal_envs.experiments.ray_backend`); results do not depend on the
backend, and every one computes a unit with one BLAS thread. A study object is sent to
each worker once (its demonstrations with it: workers need no shared filesystem),
opened there into a per-worker context (e.g. envs reused across units), and asked to
run units. The units, results and protocols are :mod:`~lopal_envs.experiments.units`.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import signal
import sys
import threading
import time
import traceback
from collections import deque
from concurrent.futures import FIRST_COMPLETED, Future, wait
from concurrent.futures.process import BrokenProcessPool
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

from lopal_envs.experiments.backends import make_backend
from lopal_envs.experiments.leaderboard import Leaderboard
from lopal_envs.experiments.units import Backend, Study, Unit, UnitFailure, UnitResult

__all__ = ["run_study", "sigterm_as_interrupt", "study_rows"]


class _Claims:
    """Byte-range locks on one file, one byte per unit: "this run is computing it".

    POSIX record locks are released by the OS when their process dies, so a killed run
    never leaves a unit claimed. Where ``fcntl`` is missing (Windows) nothing is claimed
    and concurrent runs may compute a unit twice (its rows are still written once).
    """

    def __init__(self, path: Path):
        try:
            import fcntl
        except ImportError:  # pragma: no cover - Windows
            self._fcntl, self._fd = None, None
            return
        self._fcntl = fcntl
        path.parent.mkdir(parents=True, exist_ok=True)
        self._fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)

    @staticmethod
    def _offset(unit: Unit) -> int:
        digest = hashlib.sha1(repr(unit.keys).encode()).digest()
        return int.from_bytes(digest[:5], "little")  # 40 bits: sparse, no collisions

    def acquire(self, unit: Unit) -> bool:
        if self._fd is None:
            return True
        try:
            self._fcntl.lockf(self._fd, self._fcntl.LOCK_EX | self._fcntl.LOCK_NB, 1,
                              self._offset(unit))
        except OSError:
            return False
        return True

    def release(self, unit: Unit) -> None:
        if self._fd is not None:
            self._fcntl.lockf(self._fd, self._fcntl.LOCK_UN, 1, self._offset(unit))

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


@contextlib.contextmanager
def sigterm_as_interrupt():
    """Turn SIGTERM into KeyboardInterrupt inside the block (main thread only): the runner
    stops its workers on the way out, a CLI prints one line (``lopal_envs.cli.faults``)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _log_failures(path: Path, failures: list[UnitFailure]) -> None:
    stamp = datetime.now(timezone.utc).isoformat(timespec="seconds")
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a", encoding="utf-8") as fh:
        for f in failures:
            fh.write(f"== {stamp} {f}\n{f.traceback.rstrip()}\n\n")


def run_study(study: Study, leaderboard_path, *, backend=None, jobs: int = 1,
              progress: bool = True, out_dir=None, lock_timeout: float = 60.0,
              on_unit: Callable[[Unit, UnitResult], None] | None = None
              ) -> list[UnitFailure]:
    """Compute every unit of ``study`` not yet in the leaderboard, appending rows as they come.

    Parameters
    ----------
    study : Study
    leaderboard_path : path-like
        The study's leaderboard CSV (shared by any number of concurrent runs).
    backend : Backend, optional
        Default: :func:`~lopal_envs.experiments.backends.make_backend`
        ``("local", jobs=jobs)``.
    jobs : int
        Worker processes of the default backend.
    progress : bool
        A tqdm bar over the units (on stderr), saying how many workers compute them.
    out_dir : path-like, optional
        Where artifacts and ``failures.log`` go; default: the leaderboard's folder.
    lock_timeout : float
        Seconds of one wait for the leaderboard's lock before warning (then it waits on).
    on_unit : callable, optional
        ``on_unit(unit, result)`` after a unit's rows are written.

    Returns
    -------
    list of UnitFailure
        What raised (also in ``failures.log``); its rows are not written, so a re-run
        retries it.
    """
    from tqdm.auto import tqdm

    path = Path(leaderboard_path)
    plan = study.plan()
    bar = tqdm(total=len(plan), desc=f"{study.schema.study} units", unit="unit",
               disable=not progress, dynamic_ncols=True, file=sys.stderr)
    board = Leaderboard.of(path, study.schema, lock_timeout=lock_timeout,
                           on_wait=lambda m: bar.write(f"warning: {m}"))
    run = _Run(study, board, bar, Path(out_dir) if out_dir is not None else path.parent,
               on_unit)
    done = board.keys()
    pending = deque(u for u in plan if run.todo_of(u, done))
    bar.update(len(plan) - len(pending))
    if pending:
        backend = backend if backend is not None else make_backend("local", jobs=jobs)
        workers = backend.capacity
        bar.set_description(f"{study.schema.study}: {len(pending)} units on {workers} "
                            f"worker{'s' if workers != 1 else ''}")
        run.compute(pending, backend, _Claims(Path(str(path) + ".claims")))
    bar.close()
    return run.failures


class _Run:
    """One :func:`run_study` call's driver: hands units to the backend as it has room,
    writes what comes back, restarts a broken pool."""

    def __init__(self, study: Study, board: Leaderboard, bar, out_dir: Path, on_unit):
        self.study, self.board, self.bar, self.out_dir = study, board, bar, out_dir
        self.on_unit = on_unit
        self.failures: list[UnitFailure] = []

    def todo_of(self, unit: Unit, done: set) -> frozenset:
        """The keys of ``unit`` to compute, all of them where an artifact is missing."""
        missing = frozenset(k for k in unit.keys if k not in done)
        if not missing and any(not (self.out_dir / a).exists() for a in unit.artifacts):
            return frozenset(unit.keys)  # rows there, a file not: run it for the file
        return missing

    def compute(self, pending: deque, backend: Backend, claims: _Claims) -> None:
        """Run ``pending`` units on ``backend`` until all are written (or it raises)."""
        self.backend, self.claims = backend, claims
        self.pending, self.deferred = pending, []
        self.in_flight: dict[Future, Unit] = {}
        with sigterm_as_interrupt():
            backend.start(self.study)
            stopped = False
            try:
                poll = 0.2
                while self.pending or self.in_flight or self.deferred:
                    self._submit()
                    if self.in_flight:
                        self._collect()
                    elif self.deferred:  # only units claimed by other runs are left: wait
                        time.sleep(poll)
                        poll = min(2 * poll, 5.0)
                        self.pending.extend(self.deferred)
                        self.deferred.clear()
            except BaseException:
                stopped = True
                backend.stop(cancel=True)
                raise
            finally:
                if not stopped:
                    backend.stop(cancel=False)
                claims.close()

    def _submit(self) -> None:
        """Hand the backend pending units while it has room, each under its claim."""
        while self.pending and len(self.in_flight) < self.backend.capacity:
            unit = self.pending.popleft()
            if not self.claims.acquire(unit):
                self.deferred.append(unit)  # another run is computing it
                continue
            # under the claim: what other runs wrote meanwhile (incremental read)
            todo = self.todo_of(unit, self.board.keys())
            if not todo:
                self.claims.release(unit)
                self.bar.update(1)
            else:
                self.in_flight[self.backend.submit(unit, todo)] = unit

    def _collect(self) -> None:
        """Wait for a unit to finish, write what finished; a dead worker's pool is replaced."""
        finished, _ = wait(self.in_flight, return_when=FIRST_COMPLETED)
        broken = False
        for future in finished:
            unit = self.in_flight.pop(future)
            try:
                result = future.result()
            except BrokenProcessPool as exc:  # a worker died (killed, segfault)
                broken = True
                result = UnitResult(failures=[UnitFailure(
                    unit.name, "unit", f"worker process died ({exc})",
                    traceback.format_exc())])
            try:
                self._write(unit, result)
            finally:
                self.claims.release(unit)
        if broken:  # the pool is unusable: start a fresh one for the rest
            for unit in list(self.in_flight.values()):
                self.pending.appendleft(unit)
                self.claims.release(unit)
            self.in_flight.clear()
            self.backend.stop(cancel=True)
            self.backend.start(self.study)

    def _write(self, unit: Unit, result: UnitResult) -> None:
        """A unit's artifacts, rows and failures, in that order (rows imply the files)."""
        for relative, artifact in result.artifacts.items():
            artifact.save(self.out_dir / relative)
        self.board.append(result.rows)
        if result.failures:
            self.failures.extend(result.failures)
            log = self.out_dir / "failures.log"
            _log_failures(log, result.failures)
            for f in result.failures:
                self.bar.write(f"warning: {f} (traceback in {log})")
        self.bar.set_postfix_str(unit.name)
        self.bar.update(1)
        if self.on_unit is not None:
            self.on_unit(unit, result)


def study_rows(study: Study, leaderboard_path) -> list[dict]:
    """The rows of the leaderboard file that belong to ``study``'s plan (text cells).

    A leaderboard may hold rows of other configurations (other demo sets, seeds,
    parameters): summaries and statistics are computed over these only.
    """
    from lopal_envs.experiments.leaderboard import read_rows

    wanted = {k for unit in study.plan() for k in unit.keys}
    return [r for r in read_rows(leaderboard_path) if study.schema.key(r) in wanted]
