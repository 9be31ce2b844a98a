"""lopal/CarTrackPixels-v0: the state variant's dynamics, seen as a 96x96 ego view."""

import copy
import math
import pickle

import gymnasium as gym
import numpy as np
import pytest

import lopal_envs  # noqa: F401
from lopal_envs.car.pixels import EGO_AHEAD, EGO_SIZE, PIXELS_PER_METRE
from lopal_envs.car.render import CAR, PENALTY

pytest.importorskip("pygame")
RECTANGLE = np.array([[0.0, 0.0], [200.0, 0.0], [200.0, 60.0], [0.0, 60.0]])


def mask(frame, colour):
    return np.all(frame == np.array(colour, dtype=np.uint8), axis=-1)


def test_registered_with_the_spaces_of_carracing():
    env = gym.make("lopal/CarTrackPixels-v0")
    assert env.spec.max_episode_steps == 5000 and env.spec.reward_threshold == 90.0
    assert env.observation_space == gym.spaces.Box(0, 255, (96, 96, 3), np.uint8)
    assert env.action_space == gym.make("lopal/CarTrack-v0").action_space
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.uint8 and obs in env.observation_space
    state_info = gym.make("lopal/CarTrack-v0").reset(seed=0)[1]
    assert set(info) == set(state_info) >= {"penalty", "pose", "progress", "is_success"}


def test_same_rewards_penalties_and_motion_as_the_state_variant():
    pixels, state = gym.make("lopal/CarTrackPixels-v0"), gym.make("lopal/CarTrack-v0")
    pixels.reset(seed=3)
    state.reset(seed=3)
    rng = np.random.default_rng(0)
    penalties = 0.0
    for _ in range(600):
        action = rng.uniform([0.5, 0.5, 0], [1, 1, 0.2]).astype(np.float32)  # off to the right
        _, r1, t1, u1, i1 = pixels.step(action)
        _, r2, t2, u2, i2 = state.step(action)
        assert (r1, t1, u1) == (r2, t2, u2) and np.array_equal(i1["pose"], i2["pose"])
        penalties += i1["penalty"]
        if t1:
            break
    assert penalties > 0  # random driving left the road: the penalty was compared too


def test_the_view_is_centred_on_the_car_and_turns_with_it():
    """On the rectangle's bottom straight (the road along +x), heading along the road
    or 90 degrees to the left of it, the car sits at the same place in the view, pointing
    up; the road runs up the view in the first case and across it in the second."""
    views = {}
    for name, heading in (("along", 0.0), ("across", math.pi / 2)):
        env = gym.make("lopal/CarTrackPixels-v0", track=RECTANGLE, start_offset_noise=0.0,
                       start_heading_noise=0.0)
        views[name], _ = env.reset(seed=0, options={"pose": (100.0, 0.0, heading)})
    for view in views.values():
        rows, cols = np.nonzero(mask(view, CAR))
        assert abs(rows.mean() - EGO_AHEAD) < 2 and abs(cols.mean() - EGO_SIZE / 2) < 2
        assert np.ptp(rows) > np.ptp(cols)  # longer than wide: it points up (or down)
    half_road = 5.0 * PIXELS_PER_METRE  # 12.5 px either side of the car's centre
    road = (np.abs(views["along"][:, :, 0].astype(int) - 110) < 3)  # grey asphalt
    assert road[5, EGO_SIZE // 2] and not road[5, int(EGO_SIZE / 2 + half_road + 4)]
    road = (np.abs(views["across"][:, :, 0].astype(int) - 110) < 3)
    assert road[EGO_AHEAD, 5] and not road[int(EGO_AHEAD - half_road - 4), EGO_SIZE // 2]


def test_penalised_positions_show_in_the_view():
    env = gym.make("lopal/CarTrackPixels-v0", track=RECTANGLE, start_offset_noise=0.0,
                   start_heading_noise=0.0)
    obs, _ = env.reset(seed=0, options={"pose": (100.0, -12.0, 0.0), "speed": 8.0})
    assert not mask(obs, PENALTY).any()
    for _ in range(30):  # along the grass beside the road
        obs, *_ , info = env.step(np.array([0.0, 0.3, 0.0], dtype=np.float32))
    assert info["penalty"] == 1.0
    rows, _ = np.nonzero(mask(obs, PENALTY))
    assert len(rows) > 0 and rows.min() > EGO_AHEAD  # the trail, behind the car


def test_seeded_copies_and_random_tracks_give_the_same_views():
    env = gym.make("lopal/CarTrackPixels-v0", track="random")
    first, _ = env.reset(seed=5)
    for _ in range(20):
        env.step(np.array([0.2, 1.0, 0.0], dtype=np.float32))
    twin = pickle.loads(pickle.dumps(env.unwrapped))
    copied = copy.deepcopy(env.unwrapped)
    action = np.array([-0.2, 1.0, 0.0], dtype=np.float32)
    expected = env.step(action)[0]
    assert np.array_equal(twin.step(action)[0], expected)
    assert np.array_equal(copied.step(action)[0], expected)
    other, _ = env.reset(seed=6)  # another track
    again, _ = env.reset(seed=5)
    assert np.array_equal(again, first) and not np.array_equal(other, first)
