"""The method registry: ``fit(demos, method, **params) -> model``.

A method is a callable ``fit_fn(demos, **params) -> model``. Trajectory methods (the
LOPAL variants, TLFSD) return a model with

- ``model.method`` (str): the registered name,
- ``model.reference(M) -> Reference``: the generated motion, M points in phase,
- ``model.policy(**params)``: an object with ``reset()``, ``act(pose) -> twist`` and
  ``speed_scale`` (eq. 5-6), ``action_mode = "twist"``.

Methods that act on observations (RLPD) have no ``reference`` and return a policy with
``action_mode = "raw"`` whose ``act(pose, observation)`` returns an env action. The
evaluator asks for capabilities, never for names.

Methods outside ``lopal`` register on import; the first time an unknown name is asked
for, the registry imports the modules advertised under the ``lopal.methods`` entry-point
group (``lopal_baselines`` advertises ``tlfsd`` and ``rlpd``).
"""

from __future__ import annotations

from importlib import metadata
from typing import Callable

__all__ = ["available_methods", "fit", "register_method", "UnknownMethodError"]

_METHODS: dict[str, Callable] = {}
_PLUGINS_LOADED = False


class UnknownMethodError(KeyError):
    """No method of that name is registered (the message lists those that are)."""

    def __str__(self) -> str:  # KeyError quotes its message otherwise
        return str(self.args[0])


def register_method(name: str, fit_fn: Callable, *, overwrite: bool = False) -> None:
    """Register ``fit_fn(demos, **params) -> model`` under ``name`` (case-insensitive)."""
    key = name.lower()
    if key in _METHODS and not overwrite and _METHODS[key] is not fit_fn:
        raise ValueError(f"method '{name}' is already registered")
    _METHODS[key] = fit_fn


def _load_plugins() -> None:
    global _PLUGINS_LOADED
    if _PLUGINS_LOADED:
        return
    _PLUGINS_LOADED = True
    for entry in metadata.entry_points(group="lopal.methods"):
        try:
            entry.load()
        except ImportError:
            # An optional extra is missing (e.g. rlpd without torch): the method stays
            # unavailable and `fit` says so by listing what is registered.
            continue


def available_methods() -> list[str]:
    """Names of every registered method, plugins included."""
    _load_plugins()
    return sorted(_METHODS)


def fit(demos, method: str, **params):
    """Fit ``method`` to ``demos``; ``params`` go to the method (see its docstring).

    Raises
    ------
    UnknownMethodError
        If ``method`` is not registered; the message lists the available names.
    """
    key = method.lower()
    if key not in _METHODS:
        _load_plugins()
    if key not in _METHODS:
        raise UnknownMethodError(
            f"unknown method '{method}'; available: {', '.join(available_methods())}"
        )
    return _METHODS[key](demos, **params)
