"""lopal.ds: eq. 5 by hand, convergence and tracking when integrated, monotonic progress."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lopal import Reference
from lopal.ds import DSPolicy, check_policy_params, speed_scale
from lopal.rotations import twist_from_poses


def make_reference(poses, duration=1.0, performance=None):
    poses = np.asarray(poses, dtype=float)
    m = poses.shape[0]
    phi = np.linspace(0, 1, m)
    return Reference(phase=phi, poses=poses,
                     performance=np.ones(m) if performance is None else performance,
                     twist=twist_from_poses(poses, phi * duration))


def test_eq5_translation_by_hand():
    ref = Reference(phase=[0, 0.5, 1], poses=[[0, 0], [1, 0], [2, 0]],
                    performance=[1, 0.5, 1], twist=[[1, 0], [1, 0], [1, 0]])
    policy = DSPolicy(ref, k_ds_translation=2.0, delta=1, s_min=0.4)
    twist = policy.act([0.9, 0.3])
    # j = 1, s = 0.4 + 0.6 min(0.5, 1) = 0.7, 2 ([1, 0] - [0.9, 0.3]) + 0.7 [1, 0].
    assert policy.index == 1
    assert policy.speed_scale == pytest.approx(0.7)
    np.testing.assert_allclose(twist, [0.9, -0.6])


def test_eq5_rotation_by_hand():
    poses = np.zeros((3, 6))
    poses[:, 0] = [0, 1, 2]
    poses[1, 5] = 0.5
    twist = np.zeros((3, 6))
    twist[:, 0], twist[:, 5] = 1.0, 0.25
    ref = Reference(phase=[0, 0.5, 1], poses=poses, performance=np.ones(3), twist=twist)
    policy = DSPolicy(ref, k_ds_translation=2.0, k_ds_rotation=3.0)
    out = policy.act([1.0, 0.1, 0, 0, 0, 0.2])
    # e_rot = [0, 0, 0.3]; s = 1.
    np.testing.assert_allclose(out, [1.0, -0.2, 0, 0, 0, 3 * 0.3 + 0.25], atol=1e-12)
    # An orientation on another branch of the same rotation gives the same command.
    policy.reset()
    np.testing.assert_allclose(policy.act([1.0, 0.1, 0, 0, 0, 0.2 - 2 * np.pi]), out,
                               atol=1e-12)


def integrate(policy, pose, dt, steps):
    poses, indices, scales = [np.array(pose, float)], [], []
    for _ in range(steps):
        poses.append(poses[-1] + dt * policy.act(poses[-1]))
        indices.append(policy.index)
        scales.append(policy.speed_scale)
        if policy.finished:
            break
    return np.array(poses), np.array(indices), np.array(scales)


def test_ds_converges_to_and_follows_a_curve():
    s = np.linspace(0, 1, 400)
    ref = make_reference(np.column_stack([10 * s, np.sin(2 * np.pi * s)]), duration=4.0)
    policy = DSPolicy(ref, k_ds_translation=20.0)
    poses, indices, _ = integrate(policy, [0.0, 1.0], dt=0.002, steps=2400)
    assert np.all(np.diff(indices) >= 0)
    assert indices[-1] == 399 and len(indices) < 2400
    dist = np.min(np.linalg.norm(poses[:, None] - ref.poses[None], axis=2), axis=1)
    assert dist[0] > 0.5
    assert dist[500:].max() < 0.05  # attracted onto the path, then follows it
    # The lap takes about the reference's duration (4 s) at full speed.
    finish = np.argmax(indices >= 395) * 0.002
    assert 3.5 < finish < 4.5


def test_ds_slows_down_in_low_performance_region():
    s = np.linspace(0, 1, 300)
    perf = np.where((s > 0.4) & (s < 0.6), 0.0, 1.2)
    ref = make_reference(np.column_stack([10 * s, 0 * s]), duration=2.0, performance=perf)
    policy = DSPolicy(ref, k_ds_translation=10.0, delta=20, s_min=0.4)
    poses, indices, scales = integrate(policy, [0.0, 0.0], dt=0.002, steps=2000)
    for j, scale in zip(indices, scales, strict=True):
        assert scale == pytest.approx(speed_scale(perf, j, 20, 0.4))
    speed = np.abs(np.diff(poses[:, 0])) / 0.002
    inside = (poses[1:, 0] > 4.5) & (poses[1:, 0] < 5.5)
    outside = poses[1:, 0] < 3.0
    assert speed[inside].mean() == pytest.approx(0.4 * 5.0, rel=0.1)
    assert speed[outside][100:].mean() == pytest.approx(5.0, rel=0.1)
    slow = DSPolicy(ref, use_speed_scale=False)
    slow.act([5.0, 0.0])
    assert slow.speed_scale == 1.0


def test_closed_loop_starts_at_the_beginning_not_the_end():
    angle = np.linspace(0, 2 * np.pi, 500)
    ref = make_reference(np.column_stack([np.cos(angle), np.sin(angle)]), duration=5.0)
    policy = DSPolicy(ref, k_ds_translation=10.0)
    policy.act([1.0, 0.0])
    assert policy.index < 3
    _, indices, _ = integrate(policy, [1.0, 0.0], dt=0.005, steps=1100)
    assert indices.max() == 499 and np.all(np.diff(indices) >= 0)


def test_figure_eight_crossing_keeps_monotonic_progress_with_a_search_window():
    t = np.linspace(0, 2 * np.pi, 800)
    lemniscate = np.column_stack([np.sin(t), np.sin(t) * np.cos(t)])  # crosses at (0, 0)
    ref = make_reference(lemniscate, duration=8.0)
    policy = DSPolicy(ref, k_ds_translation=10.0, search_window="auto")
    _, indices, _ = integrate(policy, lemniscate[0], dt=0.005, steps=1700)
    assert np.all(np.diff(indices) >= 0)
    assert indices.max() == 799
    assert np.abs(np.diff(indices)).max() < 10


def test_ds_tracks_orientation_across_pi():
    s = np.linspace(0, 1, 300)
    angle = 2.0 + 2.5 * s  # passes pi about z
    poses = np.column_stack([s, 0 * s, 0 * s, 0 * s, 0 * s, angle])
    ref = make_reference(poses, duration=2.0)
    policy = DSPolicy(ref, k_ds_translation=20.0, k_ds_rotation=20.0)
    pose = np.r_[0.0, 0.0, 0.0, Rotation.from_rotvec([0, 0, 1.7]).as_rotvec()]
    for _ in range(1500):
        pose = pose + 0.002 * policy.act(pose)
        # Store the orientation as a wrapped rotation vector, as an env would report it.
        pose[3:] = Rotation.from_rotvec(pose[3:]).as_rotvec()
        if policy.finished:
            break
    assert policy.index == 299
    final = Rotation.from_rotvec(pose[3:]) * Rotation.from_rotvec([0, 0, angle[-1]]).inv()
    assert final.magnitude() < 0.02


def test_policy_rejects_bad_pose_and_params():
    ref = make_reference([[0, 0], [1, 0], [2, 0]])
    policy = DSPolicy(ref)
    with pytest.raises(ValueError, match="shape"):
        policy.act([1.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="NaN"):
        policy.act([np.nan, 0.0])
    with pytest.raises(ValueError, match="s_min"):
        DSPolicy(ref, s_min=2.0)
    with pytest.raises(ValueError, match="search_window"):
        DSPolicy(ref, search_window=0)
    with pytest.raises(TypeError):
        DSPolicy(np.zeros((3, 2)))


@pytest.mark.parametrize("params, message", [
    ({"s_min": -0.1}, "s_min must lie in"), ({"delta": 2.5}, "delta must be"),
    ({"delta": True}, "delta must be"), ({"k_ds_rotation": np.inf}, "k_ds_rotation"),
    ({"k_ds_translation": -1.0}, "k_ds_translation"), ({"search_window": True}, "search_window"),
    ({"search_window": 2.5}, "search_window"), ({"search_window": "wide"}, "search_window"),
    ({"rotation_length": np.nan}, "rotation_length")])
def test_policy_params_are_checked_without_a_reference(params, message):
    """check_policy_params is what DSPolicy refuses, before any reference exists."""
    with pytest.raises(ValueError, match=message):
        check_policy_params(**params)
    with pytest.raises(ValueError, match=message):
        DSPolicy(make_reference([[0, 0], [1, 0], [2, 0]]), **params)


def test_the_defaults_and_edge_values_pass_the_policy_check():
    for params in ({}, {"s_min": 0.0}, {"s_min": 1.0}, {"delta": 0}, {"search_window": None},
                   {"search_window": 7}, {"search_window": np.int64(3)}, {"k_ds_translation": 0.0}):
        check_policy_params(**params)
