"""``lopal/CarTrack-v0``: a top-down car on a closed track (pymunk), and a human-like
keyboard driver that produces imperfect demonstrations.

Parts, panda-gym style: :mod:`~lopal_envs.car.sim` (the pymunk wrapper),
:mod:`~lopal_envs.car.car` (the robot: body, tyre model, velocity controller),
:mod:`~lopal_envs.car.track` (the task: road geometry and queries),
:mod:`~lopal_envs.car.env` (the env that assembles them), :mod:`~lopal_envs.car.render`
(pygame drawing) and :mod:`~lopal_envs.car.demonstrator`.
"""

from lopal_envs.car.demonstrator import (
    DEFAULT_DEMOS,
    DRIVERS,
    DriverProfile,
    HumanLikeDriver,
    make_default_demo,
    record_demo,
)
from lopal_envs.car.env import DEFAULT_TRACK, CarTrackEnv
from lopal_envs.car.track import Track, TrackError, generate_centerline, make_track

__all__ = [
    "DEFAULT_DEMOS",
    "DEFAULT_TRACK",
    "DRIVERS",
    "CarTrackEnv",
    "DriverProfile",
    "HumanLikeDriver",
    "Track",
    "TrackError",
    "generate_centerline",
    "make_default_demo",
    "make_track",
    "record_demo",
]
