"""The backend factory of the runner and the study commands (``--backend``, ``--jobs``).

Above the backends (:mod:`~lopal_envs.experiments.local_backend`,
:mod:`~lopal_envs.experiments.ray_backend`), below the runner.
"""

from __future__ import annotations

import os

__all__ = ["BACKENDS", "available_cores", "make_backend"]

BACKENDS = ("local", "ray")


def available_cores() -> int:
    """CPU cores this process may run on (its affinity: a cluster job's share, not the
    machine's count); ``--jobs``' default."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # macOS, Windows: no affinity
        return os.cpu_count() or 1


def make_backend(name: str = "local", *, jobs: int | None = 1, address: str | None = None,
                 cpus_per_unit: int = 1):
    """The backend called ``name``.

    ``"local"``: this process for ``jobs == 1``, else a spawned process pool.
    ``"ray"``: :class:`lopal_envs.experiments.ray_backend.RayBackend` (a private local
    Ray instance, or the cluster at ``address``), imported only here: a missing Ray is
    an ``ImportError`` saying how to install it. ``jobs=None``: as many workers as
    :func:`available_cores` (on a Ray cluster: one per ``cpus_per_unit`` CPUs of the
    whole cluster). ``cpus_per_unit``: CPUs Ray reserves per worker (the local backends
    ignore it).
    """
    if name == "local":
        from lopal_envs.experiments.local_backend import InProcessBackend, ProcessPoolBackend

        if address is not None:
            raise ValueError("--address is for --backend ray")
        jobs = available_cores() if jobs is None else jobs
        return InProcessBackend() if jobs == 1 else ProcessPoolBackend(jobs)
    if name == "ray":
        from lopal_envs.experiments.ray_backend import RayBackend

        if jobs is None:  # a cluster's jobs=1 is all of it
            jobs = available_cores() if address is None else 1
        return RayBackend(jobs, address, cpus_per_unit=cpus_per_unit)
    raise ValueError(f"unknown backend '{name}'; known: {', '.join(BACKENDS)}")
