"""Validation of env constructor arguments and reset options: one-line ``ValueError``s
that name the argument, shared by both envs."""

from __future__ import annotations

import math
from numbers import Integral, Real

import numpy as np

__all__ = ["check_bool", "check_choice", "check_int", "check_number", "reject_unknown"]


def _interval(low, high, low_open: bool, high_open: bool) -> str:
    left = "(" if low_open or low is None else "["  # an infinite end is always open
    right = ")" if high_open or high is None else "]"
    lo = "-inf" if low is None else f"{low:g}"
    hi = "inf" if high is None else f"{high:g}"
    return f"{left}{lo}, {hi}{right}"


def check_number(name: str, value, *, low: float | None = None, high: float | None = None,
                 low_open: bool = False, high_open: bool = False) -> float:
    """``value`` as a float, finite and inside the interval; else ``ValueError`` naming it."""
    interval = _interval(low, high, low_open, high_open)
    if isinstance(value, bool) or not isinstance(value, Real):
        raise ValueError(f"{name} must be a number in {interval}, got {value!r}")
    value = float(value)
    if (not math.isfinite(value)
            or (low is not None and (value <= low if low_open else value < low))
            or (high is not None and (value >= high if high_open else value > high))):
        raise ValueError(f"{name} must be a finite number in {interval}, got {value!r}")
    return value


def check_int(name: str, value, *, low: int | None = None, high: int | None = None) -> int:
    """``value`` as an int (a bool or a float such as 2.5 is refused) in [low, high]."""
    if isinstance(value, bool) or not isinstance(value, Integral) or (
            (low is not None and value < low) or (high is not None and value > high)):
        raise ValueError(
            f"{name} must be an int in {_interval(low, high, False, False)}, got {value!r}")
    return int(value)


def check_bool(name: str, value) -> bool:
    """``value`` as a bool (Python or numpy bool only: 'no' or 0.5 are refused)."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def check_choice(name: str, value, choices) -> object:
    if not isinstance(value, (str, type(None))) or value not in choices:
        shown = ", ".join(repr(c) for c in choices)
        raise ValueError(f"{name} must be one of {shown}, got {value!r}")
    return value


def reject_unknown(options: dict | None, known) -> dict:
    """The reset ``options`` dict (``{}`` for None); unknown keys raise ``ValueError``."""
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise ValueError(f"reset options must be a dict or None, got {type(options).__name__}")
    unknown = sorted(set(options) - set(known), key=str)
    if unknown:
        raise ValueError(f"unknown reset options {unknown}; known: {', '.join(sorted(known))}")
    return options
