"""A tiny 1-D reach env for the RLPD tests (fast, deterministic, with penalties).

Other RLPD test modules import :class:`Reach1DEnv`, :data:`ENV_ID`,
:func:`record_demos` and :func:`built_once` from here; the training CLI makes the env by
``"test_rlpd_envs:rlpd-test/Reach1D-v0"`` with ``tests/`` on ``PYTHONPATH``.
"""

from __future__ import annotations

import shutil
import warnings

import gymnasium as gym
import numpy as np
import pytest
from filelock import FileLock
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env

from lopal_envs.rollout import rollout

ENV_ID = "rlpd-test/Reach1D-v0"
MAX_STEPS = 40


class Reach1DEnv(gym.Env):
    """Move a point on [-1, 1] to the goal 0.6.

    ============ ============================================================
    Action       ``Box(-0.1, 0.1, (1,))``: displacement per step (non-unit
                 bounds, so SB3's action scaling matters).
    Observation  ``Box(-1, 1, (2,))``: position, goal - position.
    Reward       ``-|goal - x|`` per step.
    Penalty      1.0 while ``x < -0.5`` (the start region's far end), else 0.
    Termination  ``|goal - x| < 0.05`` (a true terminal).
    Truncation   40 steps (registration).
    info         ``penalty``, ``pose`` ([x]), ``progress`` (1 at the goal) at reset
                 and step.
    ============ ============================================================
    """

    GOAL = 0.6
    metadata = {"render_modes": []}

    def __init__(self):
        self.action_space = spaces.Box(-0.1, 0.1, (1,), dtype=np.float32)
        self.observation_space = spaces.Box(-2.0, 2.0, (2,), dtype=np.float32)
        self.x = self.x0 = 0.0

    def _obs(self):
        return np.array([self.x, self.GOAL - self.x], dtype=np.float32)

    def _info(self):
        reached = abs(self.GOAL - self.x) < 0.05
        progress = 1.0 if reached else (self.x - self.x0) / (self.GOAL - self.x0)
        return {"penalty": float(self.x < -0.5), "pose": np.array([self.x]),
                "progress": float(np.clip(progress, 0.0, 1.0))}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = self.x0 = float(self.np_random.uniform(-0.7, 0.0))
        return self._obs(), self._info()

    def step(self, action):
        action = np.asarray(action, dtype=np.float64).reshape(1)
        self.x = float(np.clip(self.x + np.clip(action[0], -0.1, 0.1), -1.0, 1.0))
        distance = abs(self.GOAL - self.x)
        return self._obs(), -distance, bool(distance < 0.05), False, self._info()


if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="test_rlpd_envs:Reach1DEnv", max_episode_steps=MAX_STEPS)


def record_demos(n: int, seed: int = 0, noise: float = 0.05, wrong_way: int = 0):
    """``n`` noisy scripted demos; each first steps ``wrong_way`` times away from the goal."""
    env = gym.make(ENV_ID)
    rng = np.random.default_rng(seed)
    demos = []
    count = {"t": 0}

    def controller(obs, info):
        count["t"] += 1
        if count["t"] <= wrong_way:
            return np.array([-0.1], dtype=np.float32)
        a = np.clip(obs[1] + rng.normal(0.0, noise), -0.1, 0.1)
        return np.array([a], dtype=np.float32)

    for i in range(n):
        count["t"] = 0
        demos.append(rollout(env, controller, seed=seed + i))
    env.close()
    return demos


def built_once(tmp_path_factory, worker_id: str, name: str, build):
    """A folder that ``build(folder)`` fills once per test session, for a module fixture.

    Under pytest-xdist a module's tests are spread over the workers, and each worker
    would run the module's fixtures (the RLPD runs they train) again: here the first
    worker that needs the folder builds it in the session's shared temporary folder,
    the others wait for it and use it (if that worker failed, the next one builds it).
    """
    if worker_id == "master":  # no xdist: one process
        folder = tmp_path_factory.mktemp(name)
        build(folder)
        return folder
    root = tmp_path_factory.getbasetemp().parent  # the session's, shared by its workers
    folder, done = root / name, root / f"{name}.done"
    with FileLock(str(root / f"{name}.lock")):
        if not done.exists():
            shutil.rmtree(folder, ignore_errors=True)
            folder.mkdir()
            build(folder)
            done.touch()
    return folder


def test_reach_env_passes_check_env_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(ENV_ID).unwrapped, skip_render_check=True)


def test_reach_env_reward_penalty_and_termination():
    env = gym.make(ENV_ID)
    env.reset(seed=3)
    env.unwrapped.x = -0.45
    _, reward, terminated, _, info = env.step(np.array([-0.1], dtype=np.float32))
    assert env.unwrapped.x == pytest.approx(-0.55)
    assert reward == pytest.approx(-1.15) and info["penalty"] == 1.0 and not terminated
    env.unwrapped.x = 0.52
    _, reward, terminated, _, info = env.step(np.array([0.05], dtype=np.float32))
    assert reward == pytest.approx(-0.03) and terminated and info["penalty"] == 0.0


def test_scripted_demos_reach_the_goal():
    demos = record_demos(3, seed=1)
    assert all(d.terminated for d in demos)
    assert all(d.observations.shape == (len(d) + 1, 2) for d in demos)
