"""Track geometry: generation, validation, projection and distance queries."""

import math

import numpy as np
import pytest

from lopal_envs.car.env import DEFAULT_TRACK
from lopal_envs.car.track import (
    LOOKAHEAD,
    MIN_GENERATED_RADIUS,
    Track,
    TrackError,
    generate_centerline,
    make_track,
)

SQUARE = np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 100.0], [0.0, 100.0]])


def brute_force_distance(track, points):
    """Exact distance to every segment of the closed polyline, then the minimum."""
    start = track.centerline[None, :, :]
    vec = np.roll(track.centerline, -1, axis=0)[None] - start
    rel = points[:, None, :] - start
    t = np.clip((rel * vec).sum(-1) / (vec * vec).sum(-1), 0.0, 1.0)
    return np.min(np.linalg.norm(rel - t[..., None] * vec, axis=2), axis=1)


@pytest.mark.parametrize("seed", [DEFAULT_TRACK, 0, 3])
def test_generated_tracks_are_deterministic_smooth_closed_loops(seed):
    a, b = generate_centerline(seed), generate_centerline(seed)
    assert np.array_equal(a, b)
    track = Track(a)
    assert np.max(np.abs(track.curvature)) <= 1.0 / MIN_GENERATED_RADIUS + 1e-12
    # even 1 m spacing, also across the closing segment
    assert np.allclose(track.seg_len, track.length / track.n, rtol=0.05)
    # counter-clockwise: the signed turning adds up to one full left turn
    assert np.sum(track.curvature * track.seg_len) == pytest.approx(2 * np.pi, rel=0.02)
    # curves of varied sharpness: both gentle and sharp bends
    radius = 1.0 / np.maximum(np.abs(track.curvature), 1e-9)
    assert radius.min() < 25.0 and np.median(radius) > 40.0


def test_different_seeds_give_different_tracks():
    assert not np.array_equal(generate_centerline(1)[:50], generate_centerline(2)[:50])


@pytest.mark.parametrize("centerline, message", [
    (np.zeros((3, 2)) + np.arange(3)[:, None], "at least 4"),
    (np.array([[0, 0], [1, 0], [1, 1], [1, 1], [1, 1]]), "at least 4"),
    (np.array([[0, 0], [np.nan, 0], [1, 1], [0, 1]]), "NaN"),
    (np.zeros((5, 3)), "shape"),
    (np.array([[0, 0], [10, 10], [10, 0], [0, 10]]), "self-intersecting"),
    ([["a", "b"]] * 4, "numbers"),
])
def test_centerline_validation_errors(centerline, message):
    with pytest.raises(TrackError, match=message):
        Track(centerline)


def test_figure_eight_is_rejected_and_repeated_closing_point_accepted():
    t = np.linspace(0, 2 * np.pi, 100, endpoint=False)
    eight = np.stack([50 * np.sin(t), 30 * np.sin(2 * t)], axis=1)
    with pytest.raises(TrackError, match="self-intersecting"):
        Track(eight)
    closed = np.vstack([SQUARE, SQUARE[:1]])
    assert Track(closed).n == 4 and Track(closed).length == pytest.approx(400.0)


def test_make_track_rejects_other_types():
    with pytest.raises(TrackError, match="int seed"):
        make_track("seven")
    with pytest.raises(TrackError, match="int seed"):
        make_track(True)
    with pytest.raises(TrackError, match="track_width"):
        make_track(SQUARE, track_width=0.0)


def test_distance_is_exact_against_brute_force():
    track = make_track(DEFAULT_TRACK)
    lo, hi = track.bounds
    points = np.random.default_rng(0).uniform(lo - 20, hi + 20, size=(300, 2))
    assert np.allclose(track.distance(points), brute_force_distance(track, points), atol=1e-3)
    square = Track(SQUARE)
    assert square.distance([[50.0, -3.0], [103.0, 104.0], [50.0, 50.0]]) == pytest.approx(
        [3.0, 5.0, 50.0])


def test_project_walks_continuously_and_reports_signed_offset():
    track = Track(SQUARE)
    j, s, offset = track.project(0, 30.0, 2.0)
    assert (j, s, offset) == (0, pytest.approx(30.0), pytest.approx(2.0))  # left > 0
    j, s, offset = track.project(j, 100.0 - 3.0, 40.0)  # walked onto the right side
    assert j == 1 and s == pytest.approx(140.0) and offset == pytest.approx(3.0)
    # a full lap later the arc length keeps counting
    j, s, _ = track.project(3, 5.0, -1.0)
    assert j == 4 and s == pytest.approx(405.0)
    # behind the start the arc length goes negative instead of wrapping
    j, s, _ = track.project(0, -1.0, 2.0)
    assert j == -1 and s == pytest.approx(-2.0)


def test_lookahead_curvature_table():
    track = make_track(DEFAULT_TRACK)
    i = 123
    for k, d in enumerate(LOOKAHEAD):
        target = (track.s_vertex[i] + d) % track.length
        vertex = np.searchsorted(track.s_vertex, target, side="right") - 1
        assert track.curvature_ahead[i, k] == track.curvature[vertex]


def test_curvature_of_a_circle():
    t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    circle = Track(np.stack([40 * np.cos(t), 40 * np.sin(t)], axis=1))
    assert np.allclose(circle.curvature, 1 / 40, rtol=1e-3)
    assert circle.length == pytest.approx(2 * math.pi * 40, rel=1e-4)
    assert np.allclose(circle.point_at(circle.length / 4), [0.0, 40.0], atol=0.05)
