"""argparse value types and up-front checks shared by the command-line tools.

Every tool validates all of its arguments before it computes anything or writes a file:
a bad argument or file is one line on stderr naming it (exit status 2), and the output
folder is not even created.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from lopal_envs._parser import (
    OneLineParser,
    check_output_folder,
    folder_path,
    nonnegative_int,
    positive_int,
)

__all__ = [
    "OneLineParser",
    "check_env",
    "check_output_folder",
    "key_value",
    "method_key_value",
    "nonnegative_int",
    "one_line",
    "positive_int",
    "folder_path",
    "report_failures",
    "scalar",
    "unit_interval",
]


def scalar(text: str):
    """A CLI value as a JSON scalar / list / dict when it parses, else the string."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def key_value(text: str) -> tuple[str, object]:
    """``KEY=VALUE`` -> ``(key, scalar(value))``."""
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got '{text}'")
    return key, scalar(value)


def method_key_value(text: str) -> tuple[str, str, object]:
    """``METHOD.PARAM=VALUE`` -> ``(method, param, scalar(value))``; the method is lower-cased."""
    key, value = key_value(text)
    method, dot, param = key.rpartition(".")
    if not dot or not method or not param:
        raise argparse.ArgumentTypeError(f"expected METHOD.PARAM=VALUE, got '{text}'")
    return method.lower(), param, value


def unit_interval(text: str) -> float:
    """A finite number in (0, 1]."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got '{text}'") from None
    if not (math.isfinite(value) and 0.0 < value <= 1.0):
        raise argparse.ArgumentTypeError(f"expected a number in (0, 1], got {value}")
    return value


def one_line(exc: BaseException) -> str:
    """An exception as one line: its type where the message alone is unclear."""
    text = " ".join(str(exc).split())
    if isinstance(exc, KeyError) and len(exc.args) == 1:
        text = str(exc.args[0])
    return text or type(exc).__name__


def check_env(parser: argparse.ArgumentParser, env_id: str, env_kwargs: dict,
              option: str = "--env-kwarg"):
    """Build the env once (and close it): a bad id or kwarg is one line naming it.

    Returns
    -------
    gymnasium.EnvSpec
    """
    import gymnasium as gym

    import lopal_envs  # noqa: F401  (registers the env ids)

    try:
        spec = gym.spec(env_id)
    except gym.error.Error:
        parser.error(f"unknown env id '{env_id}'; registered lopal envs: "
                     f"{', '.join(sorted(e for e in gym.registry if e.startswith('lopal')))}")
    try:
        env = gym.make(env_id, **env_kwargs)
    except Exception as exc:  # the env's own validation: name what it said
        shown = json.dumps(env_kwargs, default=str)
        parser.error(f"{option}: {env_id} with {shown}: {one_line(exc)}")
    env.close()
    return spec


def report_failures(failures, out: Path) -> int:
    """Print a run's failures on stderr; the exit status (1 if any failed, else 0)."""
    import sys

    if not failures:
        return 0
    print(f"\n{len(failures)} failure(s), not written (a re-run retries them; tracebacks "
          f"in {Path(out) / 'failures.log'}):", file=sys.stderr)
    for failure in failures:
        print(f"  {failure}", file=sys.stderr)
    return 1
