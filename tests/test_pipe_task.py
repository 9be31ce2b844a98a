"""Pipe geometry, centerline validation, contact penalty and projection (no simulator)."""

import numpy as np
import pytest

from lopal_envs.pipe.task import (
    PIPE_RADIUS,
    TIP_RADIUS,
    PipeGeometry,
    make_centerline,
    validate_centerline,
)

STRAIGHT = np.array([[0.5, -0.2, 0.25], [0.5, 0.2, 0.35]])  # length sqrt(0.16 + 0.01)


def test_straight_pipe_arc_length_and_frames():
    pipe = PipeGeometry(STRAIGHT)
    assert pipe.length == pytest.approx(np.sqrt(0.17), abs=1e-12)
    t = np.array([0.0, 0.4, 0.1]) / np.sqrt(0.17)
    np.testing.assert_allclose(pipe.tangent(0.1), t, atol=1e-12)
    # top normal: z minus its tangent component, normalised
    n = np.array([0.0, 0.0, 1.0]) - t[2] * t
    np.testing.assert_allclose(pipe.top_normal(0.2), n / np.linalg.norm(n), atol=1e-12)
    np.testing.assert_allclose(pipe.at(pipe.length / 2), [0.5, 0.0, 0.30], atol=1e-12)
    np.testing.assert_allclose(pipe.at(10.0), STRAIGHT[1], atol=1e-12)  # clipped to the end


def test_penalty_semantics_against_hand_computed_gaps():
    pipe = PipeGeometry(STRAIGHT)
    centre = pipe.at(0.2)
    n = pipe.top_normal(0.2)
    contact = PIPE_RADIUS + TIP_RADIUS
    poses = np.zeros((5, 6))
    poses[0, :3] = centre + n * contact  # touching
    poses[1, :3] = centre + n * (contact + 0.0015)  # 1.5 mm gap: within tolerance
    poses[2, :3] = centre + n * (contact + 0.0025)  # 2.5 mm gap: off the pipe
    poses[3, :3] = centre + n * (contact - 0.004)  # pressed 4 mm in: still contact
    poses[4, :3] = STRAIGHT[0] - 0.03 * np.array([0.0, 0.4, 0.1]) / np.sqrt(0.17)  # before start
    np.testing.assert_array_equal(pipe.penalties(poses), [0.0, 0.0, 1.0, 0.0, 1.0])
    np.testing.assert_allclose(pipe.gap(poses[:4, :3]), [0.0, 0.0015, 0.0025, -0.004], atol=1e-12)
    # a rotation does not change the penalty; (M, 3) positions are accepted too
    rotated = poses.copy()
    rotated[:, 3:] = 0.4
    np.testing.assert_array_equal(pipe.penalties(rotated), pipe.penalties(poses[:, :3]))


def test_projection_on_a_bent_pipe_matches_brute_force():
    pipe = PipeGeometry(make_centerline(3))
    rng = np.random.default_rng(0)
    pts = pipe.points[rng.integers(0, len(pipe.points), 50)] + rng.normal(0, 0.02, (50, 3))
    distance, arc = pipe.project(pts)
    dense = pipe.at(np.linspace(0, pipe.length, 20001))  # 0.03 mm apart
    d_all = np.linalg.norm(pts[:, None] - dense[None], axis=2)
    np.testing.assert_allclose(distance, d_all.min(axis=1), atol=1e-4)
    np.testing.assert_allclose(pipe.at(arc), dense[d_all.argmin(axis=1)], atol=2e-3)


def test_single_point_projection_is_bit_identical_to_the_batch():
    # the env and the user use the single-point path (remembered answers); the shipped
    # demos' bits depend on it giving exactly what the batch path gives
    pipe = PipeGeometry(make_centerline(5))
    rng = np.random.default_rng(1)
    pts = pipe.points[rng.integers(0, len(pipe.points), 300)] + rng.normal(0, 0.03, (300, 3))
    pts[::7] = pts[0]  # repeated positions: answered from memory
    distance, arc = pipe.project(pts)
    single = np.array([pipe.project_point(p) for p in pts])
    assert np.array_equal(single[:, 0], distance) and np.array_equal(single[:, 1], arc)
    np.testing.assert_array_equal(pipe.at(arc[:5]), [pipe.at(float(a)) for a in arc[:5]])
    with pytest.raises(ValueError, match="shape"):
        pipe.project_point([0.5, 0.0])


def test_generated_pipes_are_valid_inclined_and_seeded():
    a, b, c = make_centerline(0), make_centerline(0), make_centerline(1)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    for seed in range(20):
        pts = validate_centerline(make_centerline(seed))
        rise = abs(pts[-1, 2] - pts[0, 2])
        assert 0.05 < rise < 0.25  # the paper's inclined pipe
        assert 0.4 < PipeGeometry(pts).length < 0.75
    with pytest.raises(TypeError, match="int"):
        make_centerline(1.5)


@pytest.mark.parametrize("points, message", [
    (np.zeros((4, 2)), r"shape \(K, 3\)"),
    ([[0.5, 0.0, 0.3], [np.nan, 0.1, 0.3]], "NaN"),
    ([[0.5, 0.0, 0.3], [0.5, 0.0, 0.3]], "2 distinct"),
    ([[0.5, 0.0, 0.3], [0.5, 0.05, 0.3]], "length"),
    ([[0.5, 0.0, 0.3], [1.4, 0.0, 0.3]], "reach"),
    ([[0.5, -0.2, 0.02], [0.5, 0.2, 0.3]], "below"),
    ([[0.5, -0.2, 0.3], [0.5, 0.0, 0.3], [0.6, -0.15, 0.3]], "turns"),
    ([[0.1, -0.2, 0.3], [0.1, 0.2, 0.3]], "base"),
    ("abc", "numeric"),
])
def test_centerline_validation_errors(points, message):
    with pytest.raises(ValueError, match=message):
        validate_centerline(points)


def test_supports_sit_beside_the_pipe():
    pipe = PipeGeometry(STRAIGHT, support_fractions=(0.5,), support_sides=(1.0,))
    (s,) = pipe.supports
    centre = pipe.at(0.5 * pipe.length)
    # on the robot's side: closer to the base axis than the pipe, 3 cm off horizontally
    assert np.linalg.norm(s.base[:2]) < np.linalg.norm(centre[:2])
    assert np.linalg.norm(s.base[:2] - centre[:2]) == pytest.approx(0.03)
    assert s.height == pytest.approx(centre[2] + 0.05)
    with pytest.raises(ValueError, match="support_fractions"):
        PipeGeometry(STRAIGHT, support_fractions=(0.99,))
    with pytest.raises(ValueError, match="poses"):
        pipe.penalties(np.zeros((3, 4)))
