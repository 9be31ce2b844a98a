"""The runner's Ray backend: units on a local Ray instance or on a Ray cluster.

Imported only for ``make_backend("ray", ...)`` (``--backend ray``): the local backends
need no Ray. Install it with ``pip install -e ".[cluster]"``.

How a run maps onto Ray:

- **The study goes to the object store once** (``ray.put``): its demonstrations reach
  every node without a shared filesystem, and each worker reads it zero-copy.
- **One actor per worker slot** (``capacity`` of them, ``cpus_per_unit`` CPUs each)
  opens the study's per-worker context once (``study.open()``: e.g. the env cache,
  PyBullet clients) and computes units one at a time, like the process pool's
  initializer and workers. Actors rather than tasks: a task has no place to keep the
  context between units except a process-global cache that Ray may or may not reuse,
  and an actor is one process the backend can kill (``stop(cancel=True)``) and replace.
- **Futures**: each unit is one actor call whose ``ObjectRef.future()`` completes the
  :class:`concurrent.futures.Future` the runner waits on. Exceptions inside a unit are
  already :class:`~lopal_envs.experiments.units.UnitFailure` rows with the worker's
  traceback (:func:`~lopal_envs.experiments.units.execute_unit`); an actor that dies
  (killed, segfault, out of memory) or cannot start fails the unit it was computing
  with Ray's error, and is replaced before the next unit: a failure, never a hang.
- **The driver writes**: actors only return :class:`UnitResult`; rows, artifacts and
  ``failures.log`` are written by :func:`~lopal_envs.experiments.runner.run_study`
  under the leaderboard's lock, exactly as with the local backends.

Without ``address`` a private local instance is started (``ray.init(address="local")``:
never one that another program started on this machine) with ``jobs * cpus_per_unit``
CPUs; :meth:`RayBackend.shutdown` ends it, and so does the death of this process (Ray
ties its processes to the driver's). With ``address`` (``"auto"``, ``"HOST:PORT"``,
``"ray://HOST:10001"``) the backend joins that cluster and leaves it running.
"""

from __future__ import annotations

import logging
import os
import threading
import traceback
from concurrent.futures import Future

try:
    import ray
except ImportError as exc:  # pragma: no cover - exercised with Ray uninstalled
    raise ImportError('--backend ray needs Ray: pip install -e ".[cluster]"',
                      name="ray") from exc

from lopal_envs.experiments.units import (
    Study,
    Unit,
    UnitFailure,
    UnitResult,
    execute_unit,
    one_blas_thread,
)

__all__ = ["ClusterError", "RayBackend"]

# A private local instance needs little shared memory: a study (demos included) is
# put once, results are small. Ray's default is 30 % of the RAM, in /dev/shm.
LOCAL_OBJECT_STORE_BYTES = 256 * 1024**2


class ClusterError(RuntimeError):
    """Ray could not be started or the cluster at ``address`` could not be joined."""


def _probe(address: str, timeout: float = 5.0) -> None:
    """Fail fast unless something accepts TCP connections at ``address``.

    ``ray.init`` retries an unreachable GCS for ever, logging a warning every few
    seconds; a mistyped ``--address`` must be one line instead.
    """
    import socket

    target = address
    if address == "auto":
        try:  # where 'ray start' on this machine left its address (Ray's own lookup)
            from ray._private.services import get_ray_address_from_environment

            target = get_ray_address_from_environment("auto", None)
        except Exception as exc:  # no cluster started here: Ray's message says so
            raise ClusterError(f"--address auto: {' '.join(str(exc).split())}") from exc
    host, sep, port = target.removeprefix("ray://").rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ClusterError(f"--address {address}: expected 'auto', HOST:PORT or "
                           "ray://HOST:PORT")
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as exc:
        raise ClusterError(f"cannot join the Ray cluster at --address {address}: nothing "
                           f"answers at {host}:{port} ({exc.strerror or exc})") from None


@ray.remote(max_restarts=0, max_task_retries=0)
class _UnitWorker:
    """One worker slot: the study's context, opened once, and the units run in it."""

    def __init__(self, study: Study):
        self._blas = one_blas_thread()  # as in the process pool
        self._study = study
        self._context = study.open()

    def run(self, unit: Unit, todo: frozenset) -> UnitResult:
        return execute_unit(self._study, self._context, unit, todo)

    def close(self) -> None:
        self._study.close(self._context)


class RayBackend:
    """Units computed by Ray actors (see the module docstring).

    Parameters
    ----------
    jobs : int
        Local instance: its CPUs (``jobs * cpus_per_unit``) and the number of actors.
        On a cluster: 1 (the default) means one actor per ``cpus_per_unit`` CPUs of the
        whole cluster when it is joined; ``jobs > 1`` caps the actors at ``jobs``.
    address : str, optional
        None: start a private local instance. Else the cluster to join (``ray.init``'s
        ``address``: ``"auto"``, ``"HOST:PORT"``, ``"ray://HOST:PORT"``).
    cpus_per_unit : int
        CPUs Ray reserves for each actor (an RLPD seed with ``--threads 2``: 2).
    """

    def __init__(self, jobs: int = 1, address: str | None = None, cpus_per_unit: int = 1):
        if jobs < 1:
            raise ValueError(f"jobs must be >= 1, got {jobs}")
        if cpus_per_unit < 1:
            raise ValueError(f"cpus_per_unit must be >= 1, got {cpus_per_unit}")
        self.jobs, self.address, self.cpus_per_unit = int(jobs), address, int(cpus_per_unit)
        self.capacity = self.jobs
        self._owns_ray = False
        self._lock = threading.Lock()
        self._idle: list = []
        self._dead: list = []
        self._actors: list = []
        self._study_ref = None

    # ----------------------------------------------------------------- Ray itself
    def connect(self) -> None:
        """Start the local instance or join the cluster (idempotent).

        The CLIs call it while they validate their arguments, so that an unreachable
        ``--address`` is one line on stderr before anything is written.
        """
        if ray.is_initialized():
            self._set_capacity()
            return
        # No usage-stats prompt or upload from a library; the user's setting wins.
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        options = {"log_to_driver": False, "logging_level": logging.ERROR,
                   "include_dashboard": False}
        if self.address is None:
            # Ray runs its workers 15 niceness steps below its daemons by default; the
            # private instance runs them at the driver's, as the local process pool.
            options.update(address="local", num_cpus=self.jobs * self.cpus_per_unit,
                           object_store_memory=LOCAL_OBJECT_STORE_BYTES,
                           _system_config={"worker_niceness": 0})
        else:
            options["address"] = self.address
            _probe(self.address)
        try:
            ray.init(**options)
        except Exception as exc:  # ConnectionError, ValueError (address), RuntimeError
            where = "start a local Ray instance" if self.address is None else \
                f"join the Ray cluster at --address {self.address}"
            raise ClusterError(f"cannot {where}: {type(exc).__name__}: "
                               f"{' '.join(str(exc).split())}") from exc
        self._owns_ray = self.address is None
        self._set_capacity()

    def _set_capacity(self) -> None:
        if self.address is None:
            self.capacity = self.jobs
            return
        cpus = int(ray.cluster_resources().get("CPU", 0))
        slots = max(1, cpus // self.cpus_per_unit)
        self.capacity = slots if self.jobs == 1 else min(self.jobs, slots)

    def shutdown(self) -> None:
        """Stop the actors and, if this backend started it, the local Ray instance."""
        self.stop(cancel=True)
        if self._owns_ray and ray.is_initialized():
            ray.shutdown()
        self._owns_ray = False

    def __enter__(self) -> RayBackend:
        self.connect()
        return self

    def __exit__(self, *exc_info) -> None:
        self.shutdown()

    # ---------------------------------------------------------------- the protocol
    def _new_actor(self):
        actor = _UnitWorker.options(num_cpus=self.cpus_per_unit).remote(self._study_ref)
        self._actors.append(actor)
        return actor

    def start(self, study: Study) -> None:
        self.connect()
        self._study_ref = ray.put(study)
        with self._lock:
            self._idle = [self._new_actor() for _ in range(self.capacity)]
            self._dead = []

    def submit(self, unit: Unit, todo: frozenset) -> Future:
        with self._lock:
            for dead in self._dead:  # replaced here, on the driver's thread, not in a callback
                self._kill(dead)
                self._idle.append(self._new_actor())
            self._dead.clear()
            if not self._idle:
                raise RuntimeError("more units submitted than the backend's capacity")
            actor = self._idle.pop()
        future: Future = Future()

        def finished(ray_future) -> None:
            try:
                result, alive = ray_future.result(), True
            except Exception as exc:  # the actor died or failed to start (study.open)
                text = " ".join(str(exc).split())
                result = UnitResult(failures=[UnitFailure(
                    unit.name, "unit",
                    f"Ray worker failed ({type(exc).__name__}: {text[:300]})",
                    "".join(traceback.format_exception(exc)))])
                alive = False
            # the actor is free (or marked for replacement) before the runner learns
            # that the unit is done and submits the next one
            with self._lock:
                (self._idle if alive else self._dead).append(actor)
            future.set_result(result)

        actor.run.remote(unit, todo).future().add_done_callback(finished)
        return future

    def _kill(self, actor) -> None:
        try:
            ray.kill(actor, no_restart=True)
        except Exception:  # already gone
            pass
        if actor in self._actors:
            self._actors.remove(actor)

    def stop(self, cancel: bool) -> None:
        with self._lock:
            actors, self._actors = list(self._actors), []
            self._idle, self._dead = [], []
        if not actors or not ray.is_initialized():
            return
        if not cancel:  # every unit is done: let each worker release its context
            try:
                ray.get([a.close.remote() for a in actors], timeout=30)
            except Exception:  # a dead actor has nothing to release
                pass
        for actor in actors:
            self._kill(actor)
        self._study_ref = None
