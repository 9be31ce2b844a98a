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
- every ``info`` (reset and step) carries :data:`INFO_KEYS`;
- optional, on the env class: ``episode_steps_for(env_kwargs) -> int``, the episode
  limit for those kwargs where the registered one would not keep the episode's
  duration (the pipe's ``n_substeps``); :func:`make_study_env` applies it.
"""

from __future__ import annotations

from typing import Callable, Hashable, Mapping, Protocol, runtime_checkable

import numpy as np

__all__ = ["INFO_KEYS", "EnvCache", "LfDEnv", "check_contract", "check_info",
           "make_study_env"]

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


def make_study_env(env_id: str, env_kwargs: Mapping | None = None, **overrides):
    """``gym.make(env_id, **env_kwargs, **overrides)`` with the episode limit of the
    studies: the env class's ``episode_steps_for(kwargs)`` where it has one, else the
    registered limit; a ``max_episode_steps`` given wins.

    Every study makes its envs here, so that ``--env-kwarg n_substeps=1`` (the pipe at
    1 kHz) runs 20 s episodes in the LfD protocol as in the teaching study, not the
    registered 2000 steps (2 s).
    """
    import gymnasium as gym
    from gymnasium.envs.registration import load_env_creator

    kwargs = {**(env_kwargs or {}), **overrides}
    if "max_episode_steps" not in kwargs:
        spec = gym.spec(env_id)
        creator = (load_env_creator(spec.entry_point) if isinstance(spec.entry_point, str)
                   else spec.entry_point)
        limit_for = getattr(creator, "episode_steps_for", None)
        if limit_for is not None:
            kwargs["max_episode_steps"] = int(limit_for({**spec.kwargs, **kwargs}))
    return gym.make(env_id, **kwargs)


class EnvCache:
    """A worker's envs by key: ``make(key)`` on the first ``get(key)``, the same env after.

    Making an env costs 0.1-0.2 s (the pipe's PyBullet world), and a worker runs many
    units; every episode of the studies starts with a seeded ``reset``, so reuse leaks
    no state between units. ``make`` may return an env the cache already holds under
    another key: :meth:`close` closes each env once.
    """

    def __init__(self, make: Callable[[Hashable], object]):
        self._make = make
        self._envs: dict = {}

    def get(self, key: Hashable = None):
        if key not in self._envs:
            self._envs[key] = self._make(key)
        return self._envs[key]

    def close(self) -> None:
        for env in {id(e): e for e in self._envs.values()}.values():
            env.close()
        self._envs.clear()


def check_info(info: Mapping, where: str = "info") -> None:
    """Raise ``KeyError`` naming the contract keys ``info`` lacks."""
    missing = [k for k in INFO_KEYS if k not in info]
    if missing:
        raise KeyError(f"{where} lacks the keys {missing} every LOPAL env reports "
                       f"({', '.join(INFO_KEYS)})")
