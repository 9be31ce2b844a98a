"""Gymnasium environments for learning from imperfect demonstrations.

Importing this package registers ``lopal/CarTrack-v0`` and ``lopal/PipeTrace-v0``;
``gym.make("lopal_envs:lopal/CarTrack-v0")`` imports it by itself. Every ``info`` (from
``reset`` and ``step``) carries ``penalty`` (this step's, in [0, 1]), ``pose`` (what the
LfD methods learn) and ``progress`` (fraction of the task done, in [0, 1]).
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym

from lopal import Demonstration, load_demos

__all__ = ["DATA_DIR", "ENV_IDS", "default_demos", "default_demos_dir"]

DATA_DIR = Path(__file__).parent / "data"

# env id -> (entry point, max_episode_steps, shipped demo folder)
_ENVS = {
    "lopal/CarTrack-v0": ("lopal_envs.car.env:CarTrackEnv", 5000, "car_default"),
    "lopal/PipeTrace-v0": ("lopal_envs.pipe.env:PipeTraceEnv", 2000, "pipe_default"),
}
ENV_IDS = tuple(_ENVS)

for _env_id, (_entry_point, _max_steps, _) in _ENVS.items():
    if _env_id not in gym.registry:  # importing twice must not re-register
        gym.register(id=_env_id, entry_point=_entry_point, max_episode_steps=_max_steps)


def default_demos_dir(env_id: str) -> Path:
    """Folder of the shipped demonstration set of ``env_id``."""
    if env_id not in _ENVS:
        raise KeyError(f"unknown env id '{env_id}'; known: {', '.join(ENV_IDS)}")
    return DATA_DIR / _ENVS[env_id][2]


def default_demos(env_id: str) -> list[Demonstration]:
    """The shipped set of imperfect demonstrations of ``env_id`` (sorted by file name)."""
    return load_demos(default_demos_dir(env_id))
