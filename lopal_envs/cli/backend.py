"""``--backend`` / ``--address`` of the study commands: options, up-front checks, shutdown.

One helper for ``lopal-evaluate``, ``lopal-teach`` and ``lopal-train-rlpd --seeds``:

- :func:`add_backend_options` declares ``--backend {local,ray}`` and ``--address``;
- :func:`open_backend` makes the runner's backend while the command validates its
  arguments: a missing Ray, a bad ``--address`` or an unreachable cluster is one line
  on stderr (exit 2) before the output folder is created. Ray is imported only here,
  only for ``--backend ray``;
- :func:`backend_session` ends a Ray instance the command started (its actors too, on
  a cluster) however the command ends: normally, on an error, on SIGINT or SIGTERM.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import threading

from lopal_envs.cli.arguments import one_line

__all__ = ["add_backend_options", "backend_session", "open_backend"]


def add_backend_options(group, what: str = "units") -> None:
    """``--backend`` and ``--address`` in the argparse ``group``."""
    group.add_argument("--backend", choices=("local", "ray"), default="local",
                       help=f"where the {what} run: 'local' (this machine: --jobs "
                            "processes) or 'ray' (a private local Ray instance of --jobs "
                            "workers, or the cluster at --address; needs "
                            "pip install -e \".[cluster]\"); results do not depend on it")
    group.add_argument("--address", default=None, metavar="ADDRESS",
                       help="with --backend ray: the Ray cluster to join ('auto': the one "
                            "started on this machine with 'ray start', HOST:PORT, or "
                            "ray://HOST:10001); there --jobs 1 means every CPU of the "
                            "cluster. Default: start a local instance")


def open_backend(parser: argparse.ArgumentParser, backend: str, *, jobs: int,
                 address: str | None, cpus_per_unit: int = 1):
    """The runner's backend, Ray started or joined already; a problem is ``parser.error``.

    Returns
    -------
    Backend
        Pass it to :func:`backend_session` right away.
    """
    from lopal_envs.experiments.backends import make_backend

    if address is not None and backend != "ray":
        parser.error(f"--address {address}: only with --backend ray")
    try:
        made = make_backend(backend, jobs=jobs, address=address, cpus_per_unit=cpus_per_unit)
    except (ImportError, ValueError) as exc:
        parser.error(one_line(exc))
    connect = getattr(made, "connect", None)
    if connect is not None:
        from lopal_envs.experiments.ray_backend import ClusterError

        try:
            connect()
        except ClusterError as exc:
            parser.error(one_line(exc))
    return made


@contextlib.contextmanager
def backend_session(backend):
    """Shut ``backend`` down on the way out, SIGTERM included (as a KeyboardInterrupt)."""
    previous = None
    if threading.current_thread() is threading.main_thread():
        def interrupt(signum, frame):
            raise KeyboardInterrupt(f"signal {signum}")

        previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield backend
    finally:
        try:
            shutdown = getattr(backend, "shutdown", None)
            if shutdown is not None:
                shutdown()
        finally:
            if previous is not None:
                signal.signal(signal.SIGTERM, previous)
