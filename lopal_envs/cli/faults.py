"""Faults after the arguments were checked: one line on stderr, never a traceback.

:func:`one_line_faults` wraps every CLI's ``main``:

- Ctrl-C (SIGINT) and SIGTERM: ``PROG: interrupted ...``, exit status 130. SIGTERM is
  turned into ``KeyboardInterrupt`` so that ``finally`` blocks and context managers
  (atomic writes, checkpoint folders, locks, a backend's workers) clean up on the way
  out exactly as for Ctrl-C; Python's default for SIGTERM kills the process without
  running them.
- ``OSError`` (a full disk, a read-only or vanished folder): ``PROG: error: FILE: No
  space left on device``, exit status 1. Every file is written
  atomically (:func:`lopal.atomic.atomic_write`), so what was written before the fault
  stays whole and nothing half-written or temporary is left.
"""

from __future__ import annotations

import functools
import sys

from lopal_envs.experiments.runner import sigterm_as_interrupt

__all__ = ["one_line_faults"]


def one_line_faults(prog: str, interrupted: str = "nothing half-written is left"):
    """Decorate a CLI's ``main(argv)``: an interrupt or an ``OSError`` is one line.

    Parameters
    ----------
    prog : str
        The command's name, the start of the line.
    interrupted : str
        What the line says is kept after an interrupt (a study: its rows, a re-run
        resumes).
    """
    def wrap(main):
        @functools.wraps(main)
        def wrapped(argv=None) -> int:
            try:
                with sigterm_as_interrupt():
                    return main(argv)
            except KeyboardInterrupt:
                print(f"{prog}: interrupted; {interrupted}", file=sys.stderr)
                return 130
            except OSError as exc:
                where = f"{exc.filename}: " if exc.filename else ""
                print(f"{prog}: error: {where}{exc.strerror or ' '.join(str(exc).split())}",
                      file=sys.stderr)
                return 1
        return wrapped
    return wrap
