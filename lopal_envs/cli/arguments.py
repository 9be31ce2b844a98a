"""argparse value types shared by the command-line tools."""

from __future__ import annotations

import argparse
import json

__all__ = ["key_value", "method_key_value", "positive_int", "scalar"]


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


def positive_int(text: str) -> int:
    """An integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got '{text}'") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value
