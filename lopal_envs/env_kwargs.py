"""The ``gym.make`` kwargs of an env as recorded in a demonstration's ``meta``.

Below the envs' demonstrators and the dataset export, which both record them.
"""

from __future__ import annotations

import json

__all__ = ["json_env_kwargs"]


def json_env_kwargs(env) -> dict | None:
    """The ``gym.make`` kwargs of ``env`` (``{}`` for an env made without a spec) if they
    survive a JSON round trip unchanged, else None (a custom centerline array, say)."""
    spec = getattr(env, "spec", None)
    kwargs = dict(spec.kwargs) if spec is not None else {}
    try:
        return kwargs if json.loads(json.dumps(kwargs)) == kwargs else None
    except (TypeError, ValueError):
        return None
