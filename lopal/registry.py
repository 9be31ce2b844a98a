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

__all__ = ["available_methods", "fit", "has_method", "register_method", "UnknownMethodError"]

_METHODS: dict[str, Callable] = {}
_PLUGINS_LOADED = False
_ENTRIES_LOADED: set[str] = set()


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


def _load_entry(entry) -> None:
    if entry.name in _ENTRIES_LOADED:
        return
    _ENTRIES_LOADED.add(entry.name)
    try:
        entry.load()
    except ImportError:
        # An optional extra is missing (e.g. rlpd without torch): the method stays
        # unavailable and `fit` says so by listing what is registered.
        pass


def _load_plugins() -> None:
    global _PLUGINS_LOADED
    if _PLUGINS_LOADED:
        return
    _PLUGINS_LOADED = True
    for entry in metadata.entry_points(group="lopal.methods"):
        _load_entry(entry)


def _ensure_registered(key: str) -> bool:
    """Import the plugin advertised under ``key`` first (the others only if that fails),
    so that asking for one method never imports another's heavy extras (torch)."""
    if key not in _METHODS and not _PLUGINS_LOADED:
        for entry in metadata.entry_points(group="lopal.methods"):
            if entry.name.lower() == key:
                _load_entry(entry)
    if key not in _METHODS:
        _load_plugins()
    return key in _METHODS


def has_method(method: str) -> bool:
    """Whether ``method`` is registered, importing only its own plugin if needed."""
    return _ensure_registered(method.lower())


def available_methods() -> list[str]:
    """Names of every registered method, plugins included (imports every plugin)."""
    _load_plugins()
    return sorted(_METHODS)


def fit(demos, method: str, **params):
    """Fit ``method`` to ``demos``; ``params`` go to the method (see its docstring).

    The four LOPAL methods also take ``preset`` (``None``/``"default"``: the project's
    defaults; ``"paper"``: the paper's method as written, Table I included), which
    explicit ``params`` override; see :mod:`lopal.presets`.

    Raises
    ------
    UnknownMethodError
        If ``method`` is not registered; the message lists the available names.
    """
    key = method.lower()
    if not _ensure_registered(key):
        raise UnknownMethodError(
            f"unknown method '{method}'; available: {', '.join(available_methods())}"
        )
    return _METHODS[key](demos, **params)
