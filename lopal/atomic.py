"""Atomic file writes: a killed process never leaves a torn file behind."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

__all__ = ["atomic_write"]


def _umask() -> int:
    mask = os.umask(0)  # the only portable way to read it
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "wb", **open_kwargs):
    """Write to a temporary file beside ``path``, fsync it and rename it over ``path``.

    The rename happens only when the ``with`` block ends without an exception; on an
    exception the temporary file is removed and ``path`` is left as it was.

    Parameters
    ----------
    path : path-like
        The final file; its folder is created if needed.
    mode : str
        ``open`` mode of the temporary file (``"wb"`` or ``"w"``).
    **open_kwargs
        Passed to ``open`` (``newline``, ``encoding``...).

    Yields
    ------
    file object
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        # mkstemp makes the file 0600; give it the mode a plain open() would (the old
        # file's mode when replacing one), so results stay readable by the group/others.
        try:
            mode_bits = path.stat().st_mode & 0o777
        except FileNotFoundError:
            mode_bits = 0o666 & ~_umask()
        os.chmod(fd, mode_bits)
        with os.fdopen(fd, mode, **open_kwargs) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
