"""The runner's backends on this machine: the driver's own process, or a process pool.

Both compute a unit with one BLAS thread (:func:`~lopal_envs.experiments.units.one_blas_thread`).
Pool workers are spawned (PyBullet clients and BLAS threads must not be inherited
through a fork), ignore SIGINT (the driver stops them) and exit as soon as their driver
is gone, even when it was killed.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import multiprocessing.connection
import os
import signal
import threading
from concurrent.futures import Future, ProcessPoolExecutor

from lopal_envs.experiments.units import Study, Unit, UnitResult, execute_unit, one_blas_thread

__all__ = ["InProcessBackend", "ProcessPoolBackend"]


class InProcessBackend:
    """Units computed one at a time in the driver's own process."""

    capacity = 1

    def start(self, study: Study) -> None:
        self._study = study
        self._blas = one_blas_thread()  # as in the workers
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
    _watch_parent(parent_pid)
    # Ctrl-C reaches the whole process group: the driver stops the workers itself.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    one_blas_thread()  # for the worker's whole life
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
