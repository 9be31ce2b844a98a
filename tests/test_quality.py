"""Continuous quality (info["quality"], pose_quality) end to end: envs, demos, fit."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import lopal
from lopal import Demonstration
from lopal.demonstration import DemonstrationError
from lopal.performance import local_performance, performance_penalties
from lopal_envs import default_demos_dir
from lopal_envs.car.env import QUALITY_BAND, CarTrackEnv
from lopal_envs.quality import PENALTY_QUALITY, edge_quality
from lopal_envs.rollout import rollout


def test_edge_quality_formula_by_hand():
    # s = e / w clipped; quality = 1/2 - 3/4 s + 1/4 s^3
    e = np.array([-5.0, -2.0, -1.0, 0.0, 1.0, 2.0, 9.0])
    np.testing.assert_allclose(edge_quality(e, 2.0),
                               [1.0, 1.0, 0.84375, 0.5, 0.15625, 0.0, 0.0], rtol=0, atol=1e-15)
    # the float path (per step) gives the array path's bits
    for value in np.linspace(-3.0, 3.0, 61):
        assert edge_quality(float(value), 2.0) == edge_quality(np.array([value]), 2.0)[0]


def test_edge_quality_side_of_half_is_the_side_of_the_boundary():
    tiny = np.sort(np.concatenate([-np.logspace(-300, 1, 400), [0.0], np.logspace(-300, 1, 400)]))
    quality = edge_quality(tiny, 2.5)
    assert np.all(quality[tiny > 0] <= PENALTY_QUALITY)
    assert np.all(quality[tiny <= 0] >= PENALTY_QUALITY)
    assert np.all(np.diff(quality) <= 0)  # monotone in the excess


def _off_road_lap(env, steps=500):
    # full throttle straight ahead: off the road at the first bend, then back across it
    def controller(obs, info):
        return np.array([0.15 if info["penalty"] else 0.0, 0.6, 0.0], dtype=np.float32)
    return rollout(env, controller, seed=0, max_steps=steps)


def test_car_info_quality_matches_pose_quality_and_the_penalty():
    env = CarTrackEnv()
    _, info = env.reset(seed=0)
    assert isinstance(info["quality"], float) and info["quality"] == 1.0
    demo = _off_road_lap(env)
    assert demo.quality is not None and demo.quality.shape == demo.penalties.shape
    assert np.all((demo.quality >= 0) & (demo.quality <= 1))
    # the rollout leaves the road, goes far off it and crosses the quality band
    assert demo.penalties.any() and not demo.penalties.all()
    assert demo.quality.min() == 0.0 and demo.quality.max() == 1.0
    assert np.any((demo.quality > 0.05) & (demo.quality < 0.95))
    np.testing.assert_allclose(env.pose_quality(demo.poses), demo.quality, rtol=0, atol=1e-12)
    assert np.all(demo.quality[demo.penalties == 1] <= PENALTY_QUALITY)
    assert np.all(demo.quality[demo.penalties == 0] >= PENALTY_QUALITY)
    env.close()


def test_car_quality_is_the_documented_function_of_the_distance():
    env = CarTrackEnv()
    track = env.track
    # points along the first segment's normal, from its middle, at known distances
    middle = 0.5 * (track.centerline[0] + track.centerline[1])
    normal = np.array([-np.sin(track.heading[0]), np.cos(track.heading[0])])
    d = np.array([0.0, 2.5, 4.0, 5.0, 6.0, 7.5, 9.0])
    poses = middle + d[:, None] * normal
    expected = edge_quality(d - 5.0, QUALITY_BAND)
    np.testing.assert_allclose(env.pose_quality(poses), expected, atol=1e-9)
    assert env.pose_quality(poses)[[0, 1, 3, 5, 6]].tolist() == pytest.approx(
        [1.0, 1.0, 0.5, 0.0, 0.0], abs=1e-9)
    with pytest.raises(ValueError, match="shape"):
        env.pose_quality(np.zeros((3, 3)))


def test_shipped_car_demos_quality_consistent_with_their_penalties():
    env = CarTrackEnv()
    demos = lopal.load_demos(default_demos_dir("lopal/CarTrack-v0"))
    for demo in demos:
        quality = env.pose_quality(demo.poses)
        assert np.array_equal(env.pose_penalties(demo.poses), demo.penalties)
        assert np.all(quality[demo.penalties == 1] <= PENALTY_QUALITY), demo.source
        assert np.all(quality[demo.penalties == 0] >= PENALTY_QUALITY), demo.source


def test_shipped_pipe_demos_quality_consistent_with_their_penalties():
    from lopal_envs.pipe.task import PipeGeometry, make_centerline

    demos = lopal.load_demos(default_demos_dir("lopal/PipeTrace-v0"))
    pipes = {}
    for demo in demos:
        seed = demo.meta["env_kwargs"]["pipe"]
        pipe = pipes.setdefault(seed, PipeGeometry(make_centerline(seed)))
        quality = pipe.quality(demo.poses)
        assert np.array_equal(pipe.penalties(demo.poses), demo.penalties)
        assert np.all(quality[demo.penalties == 1] <= PENALTY_QUALITY), demo.source
        assert np.all(quality[demo.penalties == 0] >= PENALTY_QUALITY), demo.source
        assert 0.0 < quality.mean() < 1.0


def test_pipe_gap_quality_by_hand():
    from lopal_envs.pipe.task import PipeGeometry, make_centerline

    pipe = PipeGeometry(make_centerline(0))  # contact tolerance 2 mm
    np.testing.assert_allclose(pipe.gap_quality(np.array([-0.001, 0.0, 0.001, 0.002, 0.003,
                                                          0.004, 0.01])),
                               [1.0, 1.0, 0.84375, 0.5, 0.15625, 0.0, 0.0], atol=1e-12)


def test_pipe_info_quality_matches_pose_quality_and_the_penalty():
    from lopal_envs.pipe.env import PipeTraceEnv

    env = PipeTraceEnv()
    try:
        _, info = env.reset(seed=0)
        assert 0.0 <= info["quality"] <= 1.0
        steps = []

        def controller(obs, info):
            # press onto the pipe (it starts 1 mm above), then lift off at 3 cm/s
            steps.append(None)
            return env.twist_to_action([0, 0, -0.01 if len(steps) <= 30 else 0.03, 0, 0, 0])
        demo = rollout(env, controller, seed=0, max_steps=90)
    finally:
        env.close()
    assert demo.quality is not None
    assert demo.quality.max() == 1.0 and demo.quality.min() == 0.0  # from touching to off
    np.testing.assert_allclose(env.pose_quality(demo.poses), demo.quality, rtol=0,
                               atol=1e-12)
    assert np.all(demo.quality[demo.penalties == 1] <= PENALTY_QUALITY)
    assert np.all(demo.quality[demo.penalties == 0] >= PENALTY_QUALITY)


# ------------------------------------------------------------------ Demonstration
def _demo(quality=None, n=12):
    poses = np.column_stack([np.linspace(0, 1, n), np.zeros(n)])
    return Demonstration(poses=poses, penalties=np.zeros(n), quality=quality)


def test_demonstration_round_trip_with_and_without_quality(tmp_path):
    quality = np.linspace(0.0, 1.0, 12)
    with_q = Demonstration.load(_demo(quality).save(tmp_path / "q.npz"))
    np.testing.assert_array_equal(with_q.quality, quality)
    without = Demonstration.load(_demo().save(tmp_path / "none.npz"))
    assert without.quality is None
    with np.load(tmp_path / "none.npz") as archive:  # an older file: no field at all
        assert "quality" not in archive.files


@pytest.mark.parametrize("bad, match", [(np.full(12, 1.5), r"\[0, 1\]"),
                                        (np.ones(5), "length 5")])
def test_demonstration_rejects_bad_quality(bad, match):
    with pytest.raises(DemonstrationError, match=match):
        _demo(bad)


def test_rollout_without_quality_in_info_records_none():
    import gymnasium as gym

    class NoQuality(gym.Wrapper):
        def step(self, action):
            obs, reward, terminated, truncated, info = self.env.step(action)
            return obs, reward, terminated, truncated, {
                k: v for k, v in info.items() if k != "quality"}

    env = NoQuality(CarTrackEnv())
    demo = rollout(env, lambda obs, info: np.array([0, 0.5, 0], dtype=np.float32),
                   seed=0, max_steps=5)
    assert demo.quality is None and len(demo) == 5


# ------------------------------------------------------------------ performance_source
def test_performance_source_quality_gives_l_by_hand():
    quality = np.array([1.0, 1.0, 0.4, 0.1, 1.0, 1.0, 1.0])
    demo = Demonstration(poses=np.column_stack([np.arange(7.0), np.zeros(7)]),
                         penalties=np.zeros(7), quality=quality)
    p = performance_penalties(demo, "quality")
    np.testing.assert_allclose(p, [0, 0, 0.6, 0.9, 0, 0, 0], atol=1e-15)
    # eq. 1, q = 1: l[n] = 1 - mean(p[n-1 : n+2]) (shrinking at the ends)
    np.testing.assert_allclose(local_performance(p, 1),
                               [1, 0.8, 0.5, 0.5, 0.7, 1, 1], atol=1e-15)
    # the penalties say nothing here: the default source gives l = 1 everywhere
    np.testing.assert_array_equal(local_performance(performance_penalties(demo), 1), 1.0)
    with pytest.raises(ValueError, match="performance_source"):
        performance_penalties(demo, "reward")


def _curved_demos():
    rng = np.random.default_rng(3)
    demos = []
    for k in range(2):
        t = np.linspace(0, 1, 150)
        poses = np.column_stack([10 * t, 2 * np.sin(3 * t) + 0.5 * k])
        quality = np.clip(1 - np.exp(-((t - 0.3 - 0.4 * k) / 0.08) ** 2)
                          + 0.01 * rng.random(150), 0, 1)
        demos.append(Demonstration(poses=poses, penalties=np.zeros(150), quality=quality,
                                   dt=0.02))
    return demos


def test_fit_with_quality_source_is_the_fit_on_one_minus_quality_as_penalties():
    demos = _curved_demos()
    as_penalties = [dataclasses.replace(d, penalties=1 - d.quality) for d in demos]
    for method in ("lp-gmr", "p-gmr"):
        kw = {"n_components": 8, "prune_threshold": 0.5}
        by_quality = lopal.fit(demos, method, performance_source="quality", **kw)
        by_hand = lopal.fit(as_penalties, method, **kw)
        default = lopal.fit(demos, method, **kw)
        np.testing.assert_array_equal(by_quality.gmm.means, by_hand.gmm.means)
        assert not np.allclose(by_quality.gmm.means[:, :2], default.gmm.means[:, :2])


def test_quality_source_needs_quality():
    demos = [dataclasses.replace(d, quality=None, source="x.npz") for d in _curved_demos()]
    with pytest.raises(DemonstrationError, match="x.npz.*quality"):
        lopal.fit(demos, "lp-gmr", performance_source="quality", n_components=4)
    with pytest.raises(ValueError, match="performance_source"):
        lopal.fit(_curved_demos(), "lp-gmr", performance_source="score")
