"""lopal.rotations: continuity across pi, minimal rotation error, angular velocity."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lopal.rotations import (
    angular_velocity,
    e_rot,
    nearest_equivalent_rotvec,
    twist_from_poses,
    unwrap_rotvecs,
)


def wrapped_rotvecs(rotations: Rotation) -> np.ndarray:
    return rotations.as_rotvec()  # scipy's branch: angle in [0, pi]


def test_unwrap_across_pi_is_continuous_and_same_orientation():
    angles = np.linspace(2.5, 4.0, 40)  # crosses pi about z
    raw = wrapped_rotvecs(Rotation.from_rotvec(np.outer(angles, [0, 0, 1.0])))
    assert np.abs(np.diff(raw, axis=0)).max() > 6.0  # scipy jumps from ~pi to ~-pi
    unwrapped = unwrap_rotvecs(raw)
    np.testing.assert_allclose(unwrapped[:, 2], angles, atol=1e-9)
    same = Rotation.from_rotvec(unwrapped) * Rotation.from_rotvec(raw).inv()
    np.testing.assert_allclose(same.magnitude(), 0.0, atol=1e-9)


def test_unwrap_against_a_common_start_puts_demos_on_one_branch():
    # Two demos near angle pi about x, one stored on the -pi side.
    a = unwrap_rotvecs(np.array([[3.1, 0, 0], [3.12, 0, 0]]), start=[3.1, 0, 0])
    b = unwrap_rotvecs(np.array([[-3.1, 0, 0], [-3.05, 0, 0]]), start=[3.1, 0, 0])
    np.testing.assert_allclose(b[:, 0], [2 * np.pi - 3.1, 2 * np.pi - 3.05])
    assert np.abs(a - b).max() < 0.15


def test_nearest_equivalent_of_identity_and_general_axis():
    np.testing.assert_allclose(nearest_equivalent_rotvec(np.zeros(3), [0, 0, 6.0]),
                               [0, 0, 2 * np.pi])
    axis = np.array([1.0, 2.0, 2.0]) / 3.0
    out = nearest_equivalent_rotvec(0.5 * axis, (0.5 + 2 * np.pi) * axis + 0.1)
    np.testing.assert_allclose(out, (0.5 + 2 * np.pi) * axis)


def test_e_rot_is_minimal_rotation_across_pi():
    # From -3.1 to 3.1 about z: the short way is -(2 pi - 6.2) = 6.2 - 2 pi.
    np.testing.assert_allclose(e_rot([0, 0, 3.1], [0, 0, -3.1]), [0, 0, 6.2 - 2 * np.pi],
                               atol=1e-12)


def test_e_rot_composes_to_target_and_ignores_branch():
    rng = np.random.default_rng(0)
    g1, g2 = rng.normal(size=(2, 20, 3))
    err = e_rot(g1, g2)
    assert np.all(np.linalg.norm(err, axis=1) <= np.pi + 1e-12)
    composed = Rotation.from_rotvec(err) * Rotation.from_rotvec(g2)
    np.testing.assert_allclose((composed * Rotation.from_rotvec(g1).inv()).magnitude(), 0,
                               atol=1e-9)
    branch = g2 + 2 * np.pi * g2 / np.linalg.norm(g2, axis=1, keepdims=True)
    np.testing.assert_allclose(e_rot(g1, branch), err, atol=1e-9)


def test_e_rot_single_pair_matches_scipy_batch():
    rng = np.random.default_rng(1)
    for scale in (1e-9, 1e-3, 1.0, 3.0, 10.0):
        g1, g2 = rng.normal(scale=scale, size=(2, 200, 3))
        batch = e_rot(g1, g2)  # scipy Rotation
        single = np.array([e_rot(a, b) for a, b in zip(g1, g2, strict=True)])
        np.testing.assert_allclose(single, batch, atol=1e-12)


def test_angular_velocity_of_composed_rotation_by_hand():
    # R(t) = Rz(a t) Rx(b t): world angular velocity [b cos(a t), b sin(a t), a].
    a, b = 0.8, 1.5
    t = np.linspace(0, 4, 2001)
    rot = Rotation.from_rotvec(np.outer(a * t, [0, 0, 1])) * \
        Rotation.from_rotvec(np.outer(b * t, [1, 0, 0]))
    omega = angular_velocity(rot.as_rotvec(), t)  # scipy-wrapped input
    expected = np.column_stack([b * np.cos(a * t), b * np.sin(a * t), np.full_like(t, a)])
    np.testing.assert_allclose(omega[1:-1], expected[1:-1], atol=1e-5)
    np.testing.assert_allclose(omega[[0, -1]], expected[[0, -1]], atol=3e-3)


def test_twist_from_poses_splits_position_and_rotation():
    t = np.linspace(0, 2, 101)
    poses = np.column_stack([3 * t, -t, t ** 2, np.zeros_like(t), np.zeros_like(t), 0.5 * t])
    twist = twist_from_poses(poses, t)
    np.testing.assert_allclose(twist[:, :2], np.tile([3.0, -1.0], (101, 1)))
    np.testing.assert_allclose(twist[1:-1, 2], 2 * t[1:-1], atol=1e-9)
    np.testing.assert_allclose(twist[:, 3:], np.tile([0, 0, 0.5], (101, 1)), atol=1e-12)


def test_angular_velocity_rejects_bad_times():
    with pytest.raises(ValueError, match="increasing"):
        angular_velocity(np.zeros((3, 3)), np.array([0.0, 1.0, 1.0]))
