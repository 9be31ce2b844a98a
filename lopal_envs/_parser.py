"""The argument parser of every command line of the package (the CLIs, ``python -m``
tools of the envs and of the experiments), its value types for counts and folders and
the up-front check of an output folder, below all of them so that no env or experiments
module imports a CLI."""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["OneLineParser", "check_output_folder", "folder_path", "nonnegative_int",
           "positive_int"]


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line on stderr (exit status 2).

    argparse prints the whole usage before the message; with a dozen options that buries
    what was wrong. ``--help`` still shows the usage.
    """

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {' '.join(str(message).split())} "
                     f"(see {self.prog} --help)\n")


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got '{text}'") from None


def positive_int(text: str) -> int:
    """An integer >= 1."""
    value = _int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def nonnegative_int(text: str) -> int:
    """An integer >= 0 (seeds: numpy's SeedSequence takes no negative words)."""
    value = _int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {value}")
    return value


def folder_path(text: str) -> Path:
    """A folder path; an empty one is refused (``Path("")`` would be the working folder)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a folder, got an empty path")
    return Path(text)


def _writable(folder: Path) -> bool:
    """Whether a file can be created in ``folder`` (tried for real: ``os.access`` says
    yes to root everywhere, even on read-only or virtual file systems)."""
    import tempfile

    try:
        with tempfile.TemporaryFile(dir=folder):
            return True
    except OSError:
        return False


def check_output_folder(parser: argparse.ArgumentParser, folder: Path,
                        option: str = "--out", files=()) -> None:
    """Fail (exit 2) unless ``folder`` is, or can be created as, a writable folder whose
    ``files`` (names inside it) are files or absent. Leaves nothing behind."""
    folder = Path(folder)
    if folder.exists():
        if not folder.is_dir():
            parser.error(f"{option} {folder}: is a file, not a folder")
        if not _writable(folder):
            parser.error(f"{option} {folder}: folder is not writable")
        for name in files:
            if (folder / name).exists() and not (folder / name).is_file():
                parser.error(f"{option} {folder}: {folder / name} is not a file")
        return
    parent = folder.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        parser.error(f"{option} {folder}: {parent} is a file, not a folder")
    if not _writable(parent):
        parser.error(f"{option} {folder}: cannot create it ({parent} is not writable)")
