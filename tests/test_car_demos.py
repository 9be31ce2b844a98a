"""The human-like demonstrator and the shipped default car demonstrations."""

import math
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest

import lopal_envs
from lopal_envs.car.demonstrator import (
    BRAKE_KEY,
    DEFAULT_DEMOS,
    DRIVERS,
    HumanLikeDriver,
    make_default_demo,
    planned_speeds,
    record_demo,
    with_changes,
)
from lopal_envs.car.env import DEFAULT_TRACK
from lopal_envs.car.track import Track, make_track
from lopal_envs.fingerprint import platform_fingerprint, regeneration_differences

ENV_ID = "lopal/CarTrack-v0"


@pytest.fixture(scope="module")
def shipped():
    return lopal_envs.default_demos(ENV_ID)


@pytest.fixture(scope="module")
def track():
    return make_track(DEFAULT_TRACK)


def penalty_episodes(penalties):
    edges = np.flatnonzero(np.diff(np.concatenate([[0.0], penalties, [0.0]])))
    return list(zip(edges[::2], edges[1::2], strict=True))


def penalised_bins(demo, track, bin_m=10.0):
    """Which 10 m stretches of the lap (by arc length) the demo was penalised in."""
    s = np.array([track.s_vertex[track.nearest_segment(x, y)] for x, y in demo.poses])
    bins = np.zeros(int(np.ceil(track.length / bin_m)), dtype=bool)
    bins[(s[demo.penalties > 0] // bin_m).astype(int)] = True
    return bins


def test_shipped_set_is_fifteen_complete_imperfect_laps(shipped):
    assert len(shipped) == 15
    for i, demo in enumerate(shipped):
        name, seed = DEFAULT_DEMOS[i]
        assert demo.meta["demonstrator"] == name and demo.meta["seed"] == seed
        assert demo.meta["track"] == DEFAULT_TRACK
        assert demo.env_id == ENV_ID and demo.dt == pytest.approx(0.02)
        assert demo.terminated and not demo.truncated
        assert demo.observations[-1, -1] == pytest.approx(1.0)  # progress reached 1
        assert demo.penalties.sum() >= 1  # every demo errs somewhere ...
        assert demo.penalties.mean() < 0.25  # ... but most of the lap is clean
        episodes = penalty_episodes(demo.penalties)
        assert all(b - a <= 300 for a, b in episodes)  # local mistakes, not a lost lap


def test_shipped_penalties_agree_with_the_geometry(shipped):
    env = gym.make(ENV_ID)
    for demo in shipped[:3]:
        assert np.array_equal(env.unwrapped.pose_penalties(demo.poses), demo.penalties)


def test_everyone_errs_at_the_sharpest_corner_but_elsewhere_in_different_places(
        shipped, track):
    # apex of the sharpest corner (curvature averaged over +-5 m)
    bend = np.convolve(np.abs(np.concatenate([track.curvature[-5:], track.curvature,
                                              track.curvature[:5]])),
                       np.ones(11) / 11, mode="valid")
    apex = track.s_vertex[np.argmax(bend)]
    for demo in shipped:  # from its entry to its exit, every driver leaves the road
        s = np.array([track.s_vertex[track.nearest_segment(x, y)]
                      for x, y in demo.poses[demo.penalties > 0]])
        assert np.min(np.abs(s - apex)) <= 35.0
    bins = np.array([penalised_bins(d, track) for d in shipped])
    ever, always = bins.any(axis=0), bins.all(axis=0)
    # most penalised stretches are clean in some other demo (complementary data)
    assert ever.sum() >= 10 and always.sum() <= 0.2 * ever.sum()


def test_regenerating_a_shipped_demo_agrees_with_it(shipped):
    """Bit-exact on the platform the set was recorded on, else within the documented
    tolerance (``lopal_envs.fingerprint``)."""
    fresh = make_default_demo(3)
    assert regeneration_differences(fresh, shipped[3]) == []
    assert fresh.meta["platform"] == platform_fingerprint()


def test_the_legacy_reward_records_the_same_laps(shipped):
    """The reward scheme changes rewards (and, during corner cuts, the progress
    observation), never what the driver does."""
    legacy = make_default_demo(14, gym.make(ENV_ID, reward="legacy"))
    road = shipped[14]
    same_laps = replace(legacy, rewards=road.rewards, observations=np.column_stack(
        [legacy.observations[:, :-1], road.observations[:, -1]]), meta=road.meta | {
            "platform": legacy.meta["platform"]})
    assert regeneration_differences(same_laps, road) == []
    assert legacy.rewards.sum() < -300 < 0 < shipped[14].rewards.sum()
    assert legacy.meta["env_kwargs"] == {"reward": "legacy"}


def test_keyboard_like_actions(shipped):
    actions = np.concatenate([d.actions for d in shipped[:5]])
    assert set(np.unique(actions[:, 0])) <= {-1.0, 0.0, 1.0}
    assert set(np.unique(actions[:, 1])) <= {0.0, 1.0}
    assert set(np.unique(actions[:, 2].astype(np.float32))) <= {0.0, np.float32(BRAKE_KEY)}


def test_driver_is_seeded_and_seeds_change_the_mistakes():
    env = gym.make(ENV_ID, max_episode_steps=800)
    a = record_demo(env, "sloppy", 21)
    b = record_demo(env, "sloppy", 21)
    c = record_demo(env, "sloppy", 22)
    assert np.array_equal(a.actions, b.actions) and np.array_equal(a.poses, b.poses)
    assert not np.array_equal(a.actions, c.actions)


def test_fatigue_lapses_and_noise_make_it_worse():
    """A driver without any human imperfection has fewer penalties than the default."""
    env = gym.make(ENV_ID)
    clean = with_changes("average", line_noise=0.0, tap_rate=0.0, lapse_rate=0.0,
                         fatigue=0.0, reaction_delay=0.1)
    sloppy = with_changes("average", tap_rate=1.0, lapse_rate=0.2, fatigue=2.0)
    p_clean = sum(record_demo(env, clean, s).penalties.sum() for s in range(2))
    p_sloppy = sum(record_demo(env, sloppy, s).penalties.sum() for s in range(2))
    assert p_clean < p_sloppy


def test_driver_validation():
    with pytest.raises(ValueError, match="raw"):
        HumanLikeDriver(gym.make(ENV_ID, action_mode="velocity"))
    with pytest.raises(KeyError, match="unknown driver"):
        HumanLikeDriver(gym.make(ENV_ID), "racer")
    with pytest.raises(IndexError):
        make_default_demo(15)


def test_planned_speed_on_a_circle_matches_the_perceived_curvature_formula():
    """Hand value: v = min(cruise, sqrt(a_lat / (k_sat tanh(kappa / k_sat))))."""
    t = np.linspace(0, 2 * np.pi, 250, endpoint=False)
    circle = Track(np.stack([40 * np.cos(t), 40 * np.sin(t)], axis=1))
    profile = DRIVERS["average"]
    k_sat = profile.curvature_saturation
    expected = math.sqrt(profile.lateral_accel / (k_sat * math.tanh((1 / 40) / k_sat)))
    assert expected < profile.cruise_speed
    assert np.allclose(planned_speeds(circle, profile), expected, rtol=2e-3)


def test_planned_speeds_brake_in_time_for_the_sharpest_corner(track):
    profile = DRIVERS["aggressive"]
    v = planned_speeds(track, profile)
    nxt = np.roll(v, -1)
    assert np.all(v**2 <= nxt**2 + 2 * profile.braking_decel * track.seg_len + 1e-9)
    assert v.max() == pytest.approx(profile.cruise_speed)
    assert np.argmin(v) == pytest.approx(np.argmax(np.abs(track.curvature)), abs=15)
