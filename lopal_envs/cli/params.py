"""``--param METHOD.NAME=VALUE`` / ``--policy-param``: names, types and values checked
up front.

A misspelt parameter, a word where a number belongs or a value out of range used to
surface only when the units ran (every unit failing the same way).
:func:`check_method_params` refuses them while the arguments are checked: the four
LOPAL methods against :data:`lopal.presets.PARAMETERS` (a parameter whose default and
paper values are both numbers takes only a number) and the checks of
:func:`lopal.methods.check_params` (``s_min`` in [0, 1], ...), other methods against their
``fit`` signature.
"""

from __future__ import annotations

import inspect
from numbers import Real

__all__ = ["check_method_params"]


def _is_number(value) -> bool:
    return isinstance(value, Real) and not isinstance(value, bool)


def _lopal_names(policy: bool) -> dict:
    from lopal.presets import PARAMETERS, POLICY_PARAMETERS

    names = {name: row for name, row in PARAMETERS.items()
             if not policy or name in POLICY_PARAMETERS}
    return names if policy else {**names, "preset": ("fit", None, None, "")}


def _plugin_names(method: str) -> set[str] | None:
    """The keyword parameters of a plugin method's ``fit``; None if it takes ``**``."""
    from lopal import registry

    registry.has_method(method)
    fit = registry._METHODS[method]
    params = inspect.signature(fit).parameters.values()
    if any(p.kind is p.VAR_KEYWORD for p in params):
        return None
    return {p.name for p in params if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)
            and p.name != "demos"}


def check_method_params(parser, option: str, method_params: dict, *,
                        policy: bool = False) -> None:
    """``parser.error`` on a parameter ``method_params[method]`` that the method lacks
    or of the wrong type.

    Parameters
    ----------
    parser : argparse.ArgumentParser
    option : str
        ``--param`` or ``--policy-param``, named in the message.
    method_params : dict
        ``{method: {name: value}}``, methods registered already.
    policy : bool
        Policy parameters (``model.policy(**params)``) rather than ``fit``'s.
    """
    from lopal.methods import METHODS, check_params

    for method, params in method_params.items():
        if method in METHODS:
            known = _lopal_names(policy)
            for name, value in params.items():
                if name not in known:
                    parser.error(f"{option} {method}.{name}: {method} has no parameter "
                                 f"'{name}'; known: {', '.join(sorted(known))}")
                row = known[name]
                if _is_number(row[1]) and _is_number(row[2]) and not _is_number(value):
                    parser.error(f"{option} {method}.{name}={value}: expected a number")
            try:
                check_params(**params)
            except ValueError as exc:
                parser.error(f"{option} {method}: {exc}")
        elif not policy:
            names = _plugin_names(method)
            unknown = sorted(set(params) - names) if names is not None else []
            if unknown:
                parser.error(f"{option} {method}.{unknown[0]}: {method} has no parameter "
                             f"'{unknown[0]}'; known: {', '.join(sorted(names))}")
