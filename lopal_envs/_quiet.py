"""Silence what native libraries print on the process's stdout / stderr.

PyBullet's C++ code prints ``pybullet build time: ...`` when the module is imported and
``argv[0]=`` when a client connects, into every program that makes a pipe env (CLI
output, CSVs piped from stdout). Python's ``contextlib.redirect_stdout`` cannot catch
writes to the file descriptors themselves, so they are pointed at ``os.devnull``.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys

__all__ = ["quiet_native_output"]


def _flush_c_streams() -> None:
    # C stdio buffers output to a pipe or file: flush it before the descriptors are
    # restored, or it would come out later, where it was meant to be hidden
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError, TypeError):  # no C library handle (some platforms)
        pass


@contextlib.contextmanager
def quiet_native_output():
    """Within the block, file descriptors 1 and 2 write to ``os.devnull``."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    try:
        saved = [os.dup(1), os.dup(2)]
    except OSError:  # no such descriptors (an embedded interpreter): nothing to hide
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        _flush_c_streams()
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)
