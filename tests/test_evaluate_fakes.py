"""A tiny env and fake methods for the evaluator's tests (importable as a plugin module).

``lopal_test/Line-v0``: a point that must travel from x = 0 to x = 1 while staying in
the band |y| <= 0.1; the pose is [x, y], a penalty is 1 outside the band. The fake
methods follow the demos' mean (``fake-mean``), act on observations (``fake-raw``), or
fail on purpose (``fake-broken``). Importing this module registers all of them; the
tests below check that the fake env itself is a valid Gymnasium env.
"""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np
from gymnasium import spaces

import lopal
from lopal import Demonstration, Reference

ENV_ID = "lopal_test/Line-v0"
BAND = 0.1


class LineEnv(gym.Env):
    """Point on a line with a penalty band; ``action_mode`` "raw" or "velocity" (same law)."""

    metadata = {"render_modes": []}
    dt = 0.1
    max_speed = 0.5
    twist_action_kwargs = {"action_mode": "velocity"}
    ds_policy_defaults: dict = {}

    def __init__(self, action_mode: str = "raw", start_spread: float = 0.02, track=0):
        # ``track`` is only recorded: the line has one geometry (it exercises --track).
        if action_mode not in ("raw", "velocity"):
            raise ValueError(f"unknown action_mode '{action_mode}'")
        self.action_mode = action_mode
        self.track_id = track
        self.start_spread = start_spread
        self.observation_space = spaces.Box(-5.0, 5.0, shape=(2,), dtype=np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float64)
        self._pose = np.zeros(2)

    def pose_penalties(self, poses):
        return (np.abs(np.asarray(poses)[:, 1]) > BAND).astype(float)

    def twist_to_action(self, twist, speed_scale=1.0):
        return np.clip(np.asarray(twist) * speed_scale / self.max_speed, -1.0, 1.0)

    def _info(self):
        return {"penalty": float(self.pose_penalties(self._pose[None])[0]),
                "pose": self._pose.copy(), "progress": float(np.clip(self._pose[0], 0, 1))}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        y = self.np_random.uniform(-self.start_spread, self.start_spread)
        self._pose = np.array([0.0, y])
        return self._pose.copy(), self._info()

    def step(self, action):
        action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        self._pose = np.clip(self._pose + action * self.max_speed * self.dt, -5.0, 5.0)
        terminated = bool(self._pose[0] >= 1.0)
        return self._pose.copy(), -float(self._info()["penalty"]), terminated, False, self._info()


class SingleModeLineEnv(LineEnv):
    """The line with one action mode and no ``action_mode`` kwarg (as the pipe env)."""

    twist_action_kwargs: dict = {}

    def __init__(self, start_spread: float = 0.02):
        super().__init__(action_mode="velocity", start_spread=start_spread)


SINGLE_MODE_ENV_ID = "lopal_test/LineSingleMode-v0"
if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point=f"{__name__}:LineEnv", max_episode_steps=60)
    gym.register(id=SINGLE_MODE_ENV_ID, entry_point=f"{__name__}:SingleModeLineEnv",
                 max_episode_steps=60)


def make_demos(n: int = 4, length: int = 40) -> list[Demonstration]:
    """Demos along the line, demo k leaving the band around x = (k + 1) / (n + 1)."""
    demos = []
    x = np.linspace(0.0, 1.0, length)
    for k in range(n):
        centre = (k + 1) / (n + 1)
        y = 0.18 * np.exp(-((x - centre) / 0.06) ** 2) * (1 if k % 2 else -1)
        poses = np.column_stack([x, y])
        demos.append(Demonstration(poses=poses, penalties=(np.abs(y) > BAND).astype(float),
                                   dt=LineEnv.dt, env_id=ENV_ID))
    return demos


class MeanModel:
    """The demos' mean path (resampled in phase), shifted by ``offset`` in y."""

    method = "fake-mean"

    def __init__(self, demos, offset=0.0, gain=2.0):
        self.demos = demos
        self.offset = float(offset)
        self.gain = float(gain)

    def reference(self, M=100):
        phase = np.linspace(0.0, 1.0, M)
        paths = []
        for d in self.demos:
            s = lopal_phase(d.poses)
            paths.append(np.column_stack([np.interp(phase, s, d.poses[:, j])
                                          for j in range(d.poses.shape[1])]))
        poses = np.mean(paths, axis=0) + np.array([0.0, self.offset])
        twist = np.gradient(poses, axis=0)
        return Reference(phase=phase, poses=poses, performance=np.ones(M), twist=twist)

    def policy(self, speed=0.4):
        ref = self.reference(200)
        return _TrackingPolicy(ref.poses, speed, self.gain)


def lopal_phase(poses):
    """Normalized cumulative distance (the fake's own, so as not to depend on lopal.phase)."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(poses, axis=0), axis=1))])
    return s / s[-1]


class _TrackingPolicy:
    action_mode = "twist"
    speed_scale = 1.0

    def __init__(self, path, speed, gain):
        self.path, self.speed, self.gain = path, speed, gain

    def reset(self):
        pass

    def act(self, pose):
        y_ref = np.interp(pose[0], self.path[:, 0], self.path[:, 1])
        return np.array([self.speed, self.gain * (y_ref - pose[1])])


class _RawPolicy:
    action_mode = "raw"
    speed_scale = 1.0

    def reset(self):
        pass

    def act(self, pose, observation):
        return np.array([1.0, -2.0 * observation[1]])


class RawModel:
    method = "fake-raw"

    def policy(self):
        return _RawPolicy()


def fit_broken(demos, fail_at=2):
    if len(demos) == fail_at:
        raise RuntimeError(f"broken on purpose with {fail_at} demos")
    return MeanModel(demos)


def fit_mean(demos, delay=0.0, **params):
    """``fake-mean``; ``delay`` seconds of sleep stand in for a slow fit (kill tests)."""
    time.sleep(delay)
    return MeanModel(demos, **params)


lopal.register_method("fake-mean", fit_mean, overwrite=True)
lopal.register_method("fake-raw", lambda demos: RawModel(), overwrite=True)
lopal.register_method("fake-broken", fit_broken, overwrite=True)


def test_fake_env_passes_check_env():
    import warnings

    from gymnasium.utils.env_checker import check_env

    for mode in ("raw", "velocity"):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            check_env(gym.make(ENV_ID, action_mode=mode).unwrapped)


def test_fake_demos_have_penalties_where_they_leave_the_band():
    demos = make_demos(4)
    for d in demos:
        outside = np.abs(d.poses[:, 1]) > BAND
        assert outside.any() and not outside.all()
        np.testing.assert_array_equal(d.penalties, outside)
