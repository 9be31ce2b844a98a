"""What the studies need from an env, written down as a :class:`typing.Protocol`.

The LfD protocol, the teaching study and the video recorder drive any env that has
these members on ``env.unwrapped`` (both ``lopal/`` envs do; a test checks them):

- ``dt``: control period of one ``step``, seconds;
- ``twist_action_kwargs``: the ``gym.make`` kwargs that give the env the action space
  of :meth:`twist_to_action` (the car: ``{"action_mode": "velocity"}``; the pipe, whose
  one action space is twist-driven: ``{}``);
- ``ds_policy_defaults``: ``model.policy()`` parameters suited to the env's dynamics
  (eq. 5's Table I gains are a robot arm's), user-given ones override them;
- ``pose_penalties(poses (M, d)) -> (M,)``: the penalty each pose would get, to score a
  generated reference without executing it;
- ``twist_to_action(twist (d,), speed_scale=1.0, **kw) -> action``;
- every ``info`` (reset and step) carries :data:`INFO_KEYS`.
"""

from __future__ import annotations

from typing import Mapping, Protocol, runtime_checkable

import numpy as np

__all__ = ["INFO_KEYS", "LfDEnv", "check_contract", "check_info"]

#: Keys of every ``info`` from ``reset`` and ``step`` (the public contract).
INFO_KEYS = ("penalty", "pose", "progress")


@runtime_checkable
class LfDEnv(Protocol):
    """The members a study uses on ``env.unwrapped``."""

    dt: float
    twist_action_kwargs: Mapping[str, object]
    ds_policy_defaults: Mapping[str, float]

    def pose_penalties(self, poses: np.ndarray) -> np.ndarray: ...

    def twist_to_action(self, twist: np.ndarray, speed_scale: float = 1.0,
                        **kwargs) -> np.ndarray: ...


def check_contract(env) -> LfDEnv:
    """``env.unwrapped`` if it satisfies :class:`LfDEnv`.

    Raises
    ------
    TypeError
        Naming the env and every member it lacks.
    """
    unwrapped = getattr(env, "unwrapped", env)
    if isinstance(unwrapped, LfDEnv):
        return unwrapped
    members = [name for name in ("dt", "twist_action_kwargs", "ds_policy_defaults",
                                 "pose_penalties", "twist_to_action")
               if not hasattr(unwrapped, name)]
    spec = getattr(env, "spec", None)
    name = spec.id if spec is not None else type(unwrapped).__name__
    raise TypeError(f"env {name} lacks what the LOPAL studies need: {', '.join(members)} "
                    "(see lopal_envs.experiments.contract.LfDEnv)")


def check_info(info: Mapping, where: str = "info") -> None:
    """Raise ``KeyError`` naming the contract keys ``info`` lacks."""
    missing = [k for k in INFO_KEYS if k not in info]
    if missing:
        raise KeyError(f"{where} lacks the keys {missing} every LOPAL env reports "
                       f"({', '.join(INFO_KEYS)})")
