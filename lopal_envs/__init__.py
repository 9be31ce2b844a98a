"""Gymnasium environments for learning from imperfect demonstrations.

Importing this package registers the env ids below (it is cheap: the simulators and
``lopal`` are imported when an env is made or demonstrations are loaded);
``gym.make("lopal_envs:lopal/CarTrack-v0")`` imports it by itself, which is the id form
to use where the package has not been imported, e.g. in the worker processes of a
spawn-mode ``SubprocVecEnv`` / ``AsyncVectorEnv``. Every ``info`` (from ``reset`` and
``step``) carries ``penalty`` (this step's, in [0, 1]), ``pose`` (what the LfD methods
learn) and ``progress`` (fraction of the task done, in [0, 1]).

==============================  ========================================================
``lopal/CarTrack-v0``           the car track (:class:`lopal_envs.car.env.CarTrackEnv`)
``lopal/CarTrackStrict-v0``     the same, ending the episode at the first penalty
                                (``terminate_on_penalty=True``)
``lopal/CarTrackRandom-v0``     the same, with a new procedural track at every reset
                                (``track="random"``)
``lopal/CarTrackPixels-v0``     the car seen as a 96x96x3 uint8 ego view, as CarRacing
                                (:class:`lopal_envs.car.pixels.CarTrackPixelsEnv`)
``lopal/PipeTrace-v0``          the FR3 pipe tracing task
                                (:class:`lopal_envs.pipe.env.PipeTraceEnv`)
==============================  ========================================================
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import gymnasium as gym

if TYPE_CHECKING:
    from lopal import Demonstration

__all__ = ["DATA_DIR", "ENV_IDS", "default_demos", "default_demos_dir"]

DATA_DIR = Path(__file__).parent / "data"

_CAR = "lopal_envs.car.env:CarTrackEnv"
# env id -> (entry point, max_episode_steps, reward_threshold, kwargs, shipped demo folder).
# Car thresholds (the default reward="timeout", a lap of progress is worth 100): 90 is above every
# shipped demonstration (48-88); the strict variant reaches 100 only with a
# penalty-free lap.
_ENVS = {
    "lopal/CarTrack-v0": (_CAR, 5000, 90.0, {}, "car_default"),
    "lopal/CarTrackStrict-v0": (_CAR, 5000, 99.0, {"terminate_on_penalty": True},
                                "car_default"),
    "lopal/CarTrackRandom-v0": (_CAR, 5000, 90.0, {"track": "random"}, "car_default"),
    # (the shipped laps' poses and actions; their observations are the state variant's)
    "lopal/CarTrackPixels-v0": ("lopal_envs.car.pixels:CarTrackPixelsEnv", 5000, 90.0, {},
                                "car_default"),
    "lopal/PipeTrace-v0": ("lopal_envs.pipe.env:PipeTraceEnv", 2000, None, {},
                           "pipe_default"),
}
ENV_IDS = tuple(_ENVS)

for _env_id, (_entry_point, _max_steps, _threshold, _kwargs, _) in _ENVS.items():
    if _env_id not in gym.registry:  # importing twice must not re-register
        gym.register(id=_env_id, entry_point=_entry_point, max_episode_steps=_max_steps,
                     reward_threshold=_threshold, kwargs=dict(_kwargs))


def default_demos_dir(env_id: str) -> Path:
    """Folder of the shipped demonstration set of ``env_id`` (the car variants share the
    car's: laps of the default track)."""
    if env_id not in _ENVS:
        raise KeyError(f"unknown env id '{env_id}'; known: {', '.join(ENV_IDS)}")
    return DATA_DIR / _ENVS[env_id][4]


def default_demos(env_id: str) -> list[Demonstration]:
    """The shipped set of imperfect demonstrations of ``env_id`` (sorted by file name)."""
    from lopal import load_demos

    return load_demos(default_demos_dir(env_id))
