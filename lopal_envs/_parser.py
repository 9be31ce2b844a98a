"""The argument parser of every command line of the package (the CLIs, ``python -m``
tools of the envs), below both so that an env module never imports a CLI."""

from __future__ import annotations

import argparse

__all__ = ["OneLineParser"]


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line on stderr (exit status 2).

    argparse prints the whole usage before the message; with a dozen options that buries
    what was wrong. ``--help`` still shows the usage.
    """

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {' '.join(str(message).split())} "
                     f"(see {self.prog} --help)\n")
