"""Demonstrations checked against the env they are used in, before any work starts.

:meth:`lopal.Demonstration.load` checks a file on its own (fields, shapes, finiteness,
``format_version``) and :func:`lopal.alignment.check_demos` a set for learning (length,
path length, one pose size). What only the env can tell is checked here, by
:func:`check_demos_for_env`: the recorded ``env_id`` and ``dt``, the pose size (the
env's ``info["pose"]``, the contract of :mod:`lopal_envs.experiments.contract`), poses
within :data:`POSE_BOUND`, and, for a method that learns from transitions (RLPD), the
observation and action sizes and the actions inside the action space. Every error is a
:class:`~lopal.DemonstrationError` naming the file.

:func:`task_differences` only reports: demonstrations recorded on another task (another
track or pipe, :data:`TASK_KWARGS`) than the env's are still demonstrations of the env,
and scoring a method taught on one track on another is a study of its own; their own
penalties, though, describe their track.
"""

from __future__ import annotations

import json
from typing import Mapping, Sequence

import numpy as np

from lopal.demonstration import Demonstration, DemonstrationError

__all__ = ["POSE_BOUND", "TASK_KWARGS", "check_demos_for_env", "task_differences"]

# Largest |pose component| accepted (metres, radians): every lopal env's workspace lies
# within a few hundred metres of its origin, so a pose beyond 10 km is a unit or
# recording error, not a demonstration (1e6 m off the track would otherwise give rows
# with the penalties the file claims).
POSE_BOUND = 1e4

# The env kwargs that make the task a demonstration's penalties were measured on: the
# car's track and road width, the pipe's centerline. Demonstrations record them in
# ``meta`` (top level, or in ``meta["env_kwargs"]``).
TASK_KWARGS = ("track", "track_width", "pipe")


def _name(demo: Demonstration, index: int) -> str:
    return demo.source or f"demonstration {index}"


def check_demos_for_env(demos: Sequence[Demonstration], env_id: str,
                        env_kwargs: Mapping | None = None, *,
                        transitions: bool = False) -> None:
    """Refuse demonstrations that do not belong to the env ``env_id(**env_kwargs)``.

    Parameters
    ----------
    demos : sequence of Demonstration
    env_id : str
        A registered id (``module:id`` imports the module first).
    env_kwargs : mapping, optional
        The env is made once with them and reset once (seed 0) to read its pose size.
    transitions : bool
        Also require ``observations`` and ``actions`` of the env's sizes, actions
        inside its action space (what RLPD's replay buffer takes).

    Raises
    ------
    DemonstrationError
        Naming the file and what differs from the env.
    """
    import gymnasium as gym

    env = gym.make(env_id, **dict(env_kwargs or {}))
    try:
        _, info = env.reset(seed=0)
        pose_size = int(np.asarray(info["pose"]).size)
        dt = getattr(env.unwrapped, "dt", None)
        spec_id = env.spec.id if env.spec is not None else env_id.split(":", 1)[-1]
        obs_space, action_space = env.observation_space, env.action_space
    finally:
        env.close()
    for i, demo in enumerate(demos):
        where = _name(demo, i)
        if demo.env_id is not None and demo.env_id != spec_id:
            raise DemonstrationError(f"{where}: recorded in {demo.env_id}, not in {spec_id}")
        if demo.poses.shape[1] != pose_size:
            raise DemonstrationError(f"{where}: poses have {demo.poses.shape[1]} dimension(s), "
                                     f"{spec_id} has {pose_size}")
        if demo.dt is not None and dt is not None and not np.isclose(demo.dt, dt, rtol=1e-6):
            raise DemonstrationError(f"{where}: recorded with dt {demo.dt:g} s, {spec_id} "
                                     f"steps {dt:g} s")
        peak = float(np.max(np.abs(demo.poses)))
        if peak > POSE_BOUND:
            raise DemonstrationError(f"{where}: a pose component is {peak:.3g}, beyond "
                                     f"+-{POSE_BOUND:g} (metres / radians): not a pose of "
                                     f"{spec_id}")
        if transitions:
            _check_transitions(demo, where, spec_id, obs_space, action_space)


def _check_transitions(demo: Demonstration, where: str, spec_id: str, obs_space,
                       action_space) -> None:
    for name, space in (("observations", obs_space), ("actions", action_space)):
        value = getattr(demo, name)
        if value is None:
            raise DemonstrationError(f"{where}: has no '{name}' (RLPD learns from "
                                     "transitions: record them with the env)")
        shape = getattr(space, "shape", None)
        if shape is not None and value.shape[1:] != tuple(shape):
            raise DemonstrationError(f"{where}: '{name}' are {value.shape[1]}-wide, "
                                     f"{spec_id}'s are {tuple(shape)}")
    low, high = getattr(action_space, "low", None), getattr(action_space, "high", None)
    if low is not None and (np.any(demo.actions < low - 1e-6)
                            or np.any(demo.actions > high + 1e-6)):
        raise DemonstrationError(f"{where}: actions outside {spec_id}'s action space "
                                 f"[{np.min(low):g}, {np.max(high):g}]")


def task_differences(demos: Sequence[Demonstration], env_id: str,
                     env_kwargs: Mapping | None = None) -> list[str]:
    """The task kwargs the demonstrations were recorded with that the env does not have.

    Parameters
    ----------
    demos : sequence of Demonstration
    env_id : str
        A registered id (already imported, as after :func:`check_demos_for_env`).
    env_kwargs : mapping, optional
        The env's kwargs; a :data:`TASK_KWARGS` name not among them has the value of the
        registration, else the env's default.

    Returns
    -------
    list of str
        One ``"track 7, the env's 3"`` per differing kwarg (recorded values joined by
        ``/``); empty when every demonstration was recorded on the env's task or records
        none of them.
    """
    env = _task_of_env(env_id, dict(env_kwargs or {}))
    recorded: dict[str, set] = {}
    for demo in demos:
        kwargs = {**dict(demo.meta.get("env_kwargs") or {}),
                  **{k: demo.meta[k] for k in TASK_KWARGS if k in demo.meta}}
        for key in TASK_KWARGS:
            if key in kwargs and key in env and _text(kwargs[key]) != _text(env[key]):
                recorded.setdefault(key, set()).add(_text(kwargs[key]))
    return [f"{key} {'/'.join(sorted(values))}, the env's {_text(env[key])}"
            for key, values in recorded.items()]


def _task_of_env(env_id: str, env_kwargs: dict) -> dict:
    """The :data:`TASK_KWARGS` values of ``gym.make(env_id, **env_kwargs)``."""
    import inspect

    import gymnasium as gym
    from gymnasium.envs.registration import load_env_creator

    spec = gym.spec(env_id.split(":", 1)[-1])
    creator = (load_env_creator(spec.entry_point) if isinstance(spec.entry_point, str)
               else spec.entry_point)
    try:
        parameters = inspect.signature(creator).parameters
    except (TypeError, ValueError):  # a builtin or C creator: only what is given
        parameters = {}
    defaults = {name: p.default for name, p in parameters.items()
                if p.default is not inspect.Parameter.empty}
    task = {**defaults, **dict(spec.kwargs), **env_kwargs}
    return {k: task[k] for k in TASK_KWARGS if k in task}


def _text(value) -> str:
    """A kwarg's value as compact JSON (a centerline array as nested lists)."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    return json.dumps(value, separators=(",", ":"))
