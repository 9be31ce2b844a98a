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

Backends: in this process (``jobs=1``), a pool of spawned processes (``jobs > 1``), or
Ray actors on a local instance or a cluster (:mod:`lopal_envs.experiments.ray_backend`);
results do not depend on the backend. A study object is sent to each worker once (its
demonstrations with it: workers need no shared filesystem), opened there into a
per-worker context (e.g. envs reused across units), and asked to run units.
"""

from __future__ import annotations

import contextlib
import hashlib
import multiprocessing
import multiprocessing.connection
import os
import signal
import sys
import threading
import time
import traceback
from collections import deque
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable, Protocol

from lopal_envs.experiments.leaderboard import Leaderboard, Schema

__all__ = [
    "BACKENDS",
    "Backend",
    "FileBytes",
    "InProcessBackend",
    "ProcessPoolBackend",
    "Study",
    "Unit",
    "UnitFailure",
    "UnitResult",
    "execute_unit",
    "make_backend",
    "run_study",
    "study_rows",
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
    """What :func:`run_study` needs from a study (picklable: it is sent to workers)."""

    schema: Schema

    def plan(self) -> list[Unit]:
        """Every unit of the study, in the order to run them."""

    def open(self):
        """Per-worker context (called once in each worker before its first unit)."""

    def run(self, spec, todo: frozenset, context) -> UnitResult:
        """Compute the rows of one unit whose keys are in ``todo``."""

    def close(self, context) -> None:
        """Release the context."""


def execute_unit(study: Study, context, unit: Unit, todo: frozenset) -> UnitResult:
    """Run one unit; an exception becomes a :class:`UnitFailure` with its traceback."""
    try:
        return study.run(unit.spec, todo, context)
    except Exception as exc:  # one failing unit must not stop the others
        return UnitResult(failures=[UnitFailure(unit.name, "unit",
                                                f"{type(exc).__name__}: {exc}",
                                                traceback.format_exc())])


# ---------------------------------------------------------------------------- backends
class Backend(Protocol):
    """Where units are computed. ``submit`` returns a :class:`concurrent.futures.Future`
    of a :class:`UnitResult`."""

    capacity: int

    def start(self, study: Study) -> None: ...

    def submit(self, unit: Unit, todo: frozenset) -> Future: ...

    def stop(self, cancel: bool) -> None: ...


class InProcessBackend:
    """Units computed one at a time in the driver's own process."""

    capacity = 1

    def start(self, study: Study) -> None:
        from threadpoolctl import threadpool_limits

        self._study = study
        self._blas = threadpool_limits(1)  # as in the workers (see _worker_init)
        self._context = study.open()

    def submit(self, unit: Unit, todo: frozenset) -> Future:
        future: Future = Future()
        future.set_result(execute_unit(self._study, self._context, unit, todo))
        return future

    def stop(self, cancel: bool) -> None:
        try:
            self._study.close(self._context)
        finally:
            self._blas.restore_original_limits()


_WORKER: dict = {}


def _watch_parent(parent_pid: int) -> None:
    """Exit this worker as soon as its driver is gone (SIGKILL leaves no one to stop it).

    The thread blocks on multiprocessing's parent sentinel (readable once the parent
    has exited) and never wakes before. It polled every 0.2 s before: a thread of the
    process that wakes up slows PyBullet's steps (a pipe rollout by ~4 % at that rate,
    measured in alternation in one process; within the +-3 % noise of a pool worker's
    units), one that stays blocked costs nothing.
    """
    parent = multiprocessing.parent_process()
    if parent is None or parent.pid != parent_pid:  # not a child of the driver's pool
        return

    def watch():
        multiprocessing.connection.wait([parent.sentinel])
        os._exit(1)

    threading.Thread(target=watch, name="lopal-parent-watch", daemon=True).start()


def _worker_init(study: Study, parent_pid: int) -> None:
    from threadpoolctl import threadpool_limits

    _watch_parent(parent_pid)
    # Ctrl-C reaches the whole process group: the driver stops the workers itself.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # One BLAS thread per process: EM's many tiny (D x D) solves gain nothing from
    # threads and, with cores shared, run 10-50x slower with them (measured).
    threadpool_limits(1)
    _WORKER["study"] = study
    _WORKER["context"] = study.open()


def _worker_run(unit: Unit, todo: frozenset) -> UnitResult:
    return execute_unit(_WORKER["study"], _WORKER["context"], unit, todo)


class ProcessPoolBackend:
    """Units computed in ``jobs`` spawned processes (spawn: PyBullet clients and BLAS
    threads must not be inherited through a fork)."""

    def __init__(self, jobs: int):
        if jobs < 1:
            raise ValueError(f"jobs must be >= 1, got {jobs}")
        self.capacity = int(jobs)
        self._pool: ProcessPoolExecutor | None = None

    def start(self, study: Study) -> None:
        self._pool = ProcessPoolExecutor(
            max_workers=self.capacity, mp_context=multiprocessing.get_context("spawn"),
            initializer=_worker_init, initargs=(study, os.getpid()))

    def submit(self, unit: Unit, todo: frozenset) -> Future:
        return self._pool.submit(_worker_run, unit, todo)

    def stop(self, cancel: bool) -> None:
        pool, self._pool = self._pool, None
        if pool is None:
            return
        if not cancel:
            pool.shutdown(wait=True)
            return
        # The executor has no public way to stop work in progress: terminate its
        # processes (its private ``_processes`` map, stable since Python 3.8).
        processes = list(getattr(pool, "_processes", {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            with contextlib.suppress(Exception):
                process.terminate()
        for process in processes:
            with contextlib.suppress(Exception):
                process.join(timeout=5)


BACKENDS = ("local", "ray")


def make_backend(name: str = "local", *, jobs: int = 1, address: str | None = None,
                 cpus_per_unit: int = 1):
    """The backend called ``name``.

    ``"local"``: this process for ``jobs == 1``, else a spawned process pool.
    ``"ray"``: :class:`lopal_envs.experiments.ray_backend.RayBackend` (a private local
    Ray instance, or the cluster at ``address``), imported only here: a missing Ray is
    an ``ImportError`` saying how to install it. ``cpus_per_unit``: CPUs Ray reserves
    per worker (the local backends ignore it).
    """
    if name == "local":
        if address is not None:
            raise ValueError("--address is for --backend ray")
        return InProcessBackend() if jobs == 1 else ProcessPoolBackend(jobs)
    if name == "ray":
        from lopal_envs.experiments.ray_backend import RayBackend

        return RayBackend(jobs, address, cpus_per_unit=cpus_per_unit)
    raise ValueError(f"unknown backend '{name}'; known: {', '.join(BACKENDS)}")


# ------------------------------------------------------------------------------ claims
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
def _sigterm_as_interrupt():
    """Turn SIGTERM into KeyboardInterrupt so that the workers are stopped on the way out."""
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
        Default: :func:`make_backend` ``("local", jobs=jobs)``.
    jobs : int
        Worker processes of the default backend.
    progress : bool
        A tqdm bar over the units (on stderr).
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
    out_dir = Path(out_dir) if out_dir is not None else path.parent
    plan = study.plan()
    bar = tqdm(total=len(plan), desc=f"{study.schema.study} units", unit="unit",
               disable=not progress, dynamic_ncols=True, file=sys.stderr)
    board = Leaderboard.of(path, study.schema, lock_timeout=lock_timeout,
                           on_wait=lambda m: bar.write(f"warning: {m}"))
    def todo_of(unit: Unit, done: set) -> frozenset:
        missing = frozenset(k for k in unit.keys if k not in done)
        if not missing and any(not (out_dir / a).exists() for a in unit.artifacts):
            return frozenset(unit.keys)  # rows there, a file not: run it for the file
        return missing

    done = board.keys()
    pending = deque(u for u in plan if todo_of(u, done))
    bar.update(len(plan) - len(pending))
    failures: list[UnitFailure] = []
    if not pending:
        bar.close()
        return failures
    backend = backend if backend is not None else make_backend("local", jobs=jobs)
    claims = _Claims(Path(str(path) + ".claims"))
    in_flight: dict[Future, Unit] = {}
    deferred: list[Unit] = []

    def finish(unit: Unit, result: UnitResult) -> None:
        for relative, artifact in result.artifacts.items():  # files first: rows imply them
            artifact.save(out_dir / relative)
        board.append(result.rows)
        if result.failures:
            failures.extend(result.failures)
            _log_failures(out_dir / "failures.log", result.failures)
            for f in result.failures:
                bar.write(f"warning: {f} (traceback in {out_dir / 'failures.log'})")
        bar.set_postfix_str(unit.name)
        bar.update(1)
        if on_unit is not None:
            on_unit(unit, result)

    with _sigterm_as_interrupt():
        backend.start(study)
        stopped = False
        try:
            poll = 0.2
            while pending or in_flight or deferred:
                while pending and len(in_flight) < backend.capacity:
                    unit = pending.popleft()
                    if not claims.acquire(unit):
                        deferred.append(unit)  # another run is computing it
                        continue
                    # under the claim: what other runs wrote meanwhile (incremental read)
                    todo = todo_of(unit, board.keys())
                    if not todo:
                        claims.release(unit)
                        bar.update(1)
                    else:
                        in_flight[backend.submit(unit, todo)] = unit
                if not in_flight:
                    if deferred:  # only units claimed by other runs are left: wait
                        time.sleep(poll)
                        poll = min(2 * poll, 5.0)
                        pending.extend(deferred)
                        deferred.clear()
                    continue
                finished, _ = wait(in_flight, return_when=FIRST_COMPLETED)
                broken = False
                for future in finished:
                    unit = in_flight.pop(future)
                    try:
                        result = future.result()
                    except BrokenProcessPool as exc:  # a worker died (killed, segfault)
                        broken = True
                        result = UnitResult(failures=[UnitFailure(
                            unit.name, "unit", f"worker process died ({exc})",
                            traceback.format_exc())])
                    try:
                        finish(unit, result)
                    finally:
                        claims.release(unit)
                if broken:  # the pool is unusable: start a fresh one for the rest
                    for unit in list(in_flight.values()):
                        pending.appendleft(unit)
                        claims.release(unit)
                    in_flight.clear()
                    backend.stop(cancel=True)
                    backend.start(study)
        except BaseException:
            stopped = True
            backend.stop(cancel=True)
            raise
        finally:
            if not stopped:
                backend.stop(cancel=False)
            claims.close()
            bar.close()
    return failures


def study_rows(study: Study, leaderboard_path) -> list[dict]:
    """The rows of the leaderboard file that belong to ``study``'s plan (text cells).

    A leaderboard may hold rows of other configurations (other demo sets, seeds,
    parameters): summaries and statistics are computed over these only.
    """
    from lopal_envs.experiments.leaderboard import read_rows

    wanted = {k for unit in study.plan() for k in unit.keys}
    return [r for r in read_rows(leaderboard_path) if study.schema.key(r) in wanted]
