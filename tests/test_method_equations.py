"""Equations 1, 2/3, 4, 6 and the phase against values computed by hand."""

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lopal.ds import speed_scale
from lopal.gmm import GMM
from lopal.interpolation import LowPerformanceWarning, interpolate_low_performance, lowpass
from lopal.methods import TrajectoryModel
from lopal.performance import local_performance, phase


def test_eq1_binary_penalties():
    # q = 1: windows [0,1], [0,2], [1,3], [2,4], [3,5], [4,5] (shrinking at the ends).
    perf = local_performance([0, 1, 0, 0, 1, 1], q=1)
    np.testing.assert_allclose(perf, [0.5, 2 / 3, 2 / 3, 2 / 3, 1 / 3, 0.0])


def test_eq1_continuous_penalties():
    perf = local_performance([0.2, 0.4, 0.9], q=1)
    np.testing.assert_allclose(perf, [1 - 0.3, 1 - 0.5, 1 - 0.65])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0, 1), min_size=1, max_size=40), st.integers(1, 8))
def test_eq1_matches_the_sum_as_written(penalties, q):
    # eq. 1 with 1-based n as printed, evaluated term by term.
    n_total = len(penalties)
    expected = []
    for n in range(1, n_total + 1):
        lo, hi = max(1, n - q), min(n_total, n + q)
        expected.append(1 - sum(penalties[i - 1] for i in range(lo, hi + 1)) / (hi - lo + 1))
    np.testing.assert_allclose(local_performance(penalties, q), expected, atol=1e-12)


def test_eq1_window_larger_than_signal_is_the_global_mean():
    perf = local_performance([0.0, 1.0, 0.5, 0.5], q=10)
    np.testing.assert_allclose(perf, np.full(4, 0.5))


@pytest.mark.parametrize("q", [0, -1, 1.5, "3", True])
def test_eq1_rejects_bad_q(q):
    with pytest.raises((ValueError, TypeError)):
        local_performance([0.0, 1.0], q=q)


@pytest.mark.parametrize("penalties", [[], [0.0, np.nan], [0.5, 1.5], [[0.0, 1.0]]])
def test_eq1_rejects_bad_penalties(penalties):
    with pytest.raises(ValueError):
        local_performance(penalties, q=1)


def test_phase_cumulative_distance_with_pause():
    phi = phase(np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 4.0], [6.0, 8.0]]))
    np.testing.assert_allclose(phi, [0.0, 0.5, 0.5, 1.0])


def test_phase_rotation_counts_rotation_length_per_radian():
    # 3 m of travel, then 2 rad about z at 2 m/rad = 4 m: phase [0, 3/7, 1]. The second
    # rotation written on another branch (2 - 2 pi) is the same orientation.
    for rz in (2.0, 2.0 - 2 * np.pi):
        poses = np.array([[0, 0, 0, 0, 0, 0], [3, 0, 0, 0, 0, 0], [3, 0, 0, 0, 0, rz]], float)
        np.testing.assert_allclose(phase(poses, rotation_length=2.0), [0, 3 / 7, 1])


def test_phase_of_a_motionless_demo_is_uniform_in_time():
    np.testing.assert_allclose(phase(np.ones((5, 2))), np.linspace(0, 1, 5))


def test_eq2_eq3_single_component_by_hand():
    # [phase, l, x]: l independent of phase (mean 0.6, var 0.05), cov(x, l) = 0.03.
    # eq. 2: l_ref = 0.6 + 2 sqrt(0.05) = 1.0472; eq. 3: x = 0.03 / 0.05 (l_ref - 0.6).
    cov = np.array([[0.1, 0.0, 0.0], [0.0, 0.05, 0.03], [0.0, 0.03, 0.04]])
    gmm = GMM(np.ones(1), np.array([[0.5, 0.6, 0.0]]), cov[None])
    model = TrajectoryModel(method="lp-gmr", gmm=gmm, pose_dim=1, duration=2.0,
                            eq3="paper")
    ref = model.reference(M=5)
    np.testing.assert_allclose(ref.performance, np.full(5, 0.6 + 2 * np.sqrt(0.05)))
    np.testing.assert_allclose(ref.poses[:, 0], np.full(5, 0.6 * 2 * np.sqrt(0.05)))
    np.testing.assert_allclose(ref.phase, np.linspace(0, 1, 5))
    # A bandwidth of 0.3 widens var(l) to 0.05 + 0.09 in eq. 3 only (eq. 2 unchanged).
    wide = TrajectoryModel(method="lp-gmr", gmm=gmm, pose_dim=1, duration=2.0,
                           eq3="widen", performance_bandwidth=0.3).reference(M=5)
    np.testing.assert_allclose(wide.performance, ref.performance)
    np.testing.assert_allclose(wide.poses[:, 0], 0.03 / 0.14 * 2 * np.sqrt(0.05))


def test_eq2_phase_dependent_performance_by_hand():
    # cov(phase, l) = 0.02, var(phase) = 0.1: at phase 0, l has mean 0.6 + 0.2 (0 - 0.5)
    # = 0.5 and var 0.05 - 0.02^2 / 0.1 = 0.046.
    cov = np.array([[0.1, 0.02, 0.0], [0.02, 0.05, 0.0], [0.0, 0.0, 1.0]])
    gmm = GMM(np.ones(1), np.array([[0.5, 0.6, 0.0]]), cov[None])
    ref = TrajectoryModel(method="lp-gmr", gmm=gmm, pose_dim=1, duration=1.0).reference(M=3)
    assert ref.performance[0] == pytest.approx(0.5 + 2 * np.sqrt(0.046))
    assert ref.performance[2] == pytest.approx(0.7 + 2 * np.sqrt(0.046))


def test_eq4_interpolates_between_nearest_good_samples():
    x = np.array([[0.0], [5.0], [7.0], [3.0], [4.0]])
    phi = np.array([0.0, 0.1, 0.3, 0.6, 1.0])
    l_ref = np.array([1.0, 0.2, 0.5, 1.3, 1.0])  # 1.3: unclipped, still "good"
    out = interpolate_low_performance(x, phi, l_ref, l_th=0.7)
    # m = 1: 0 + (0.1 - 0) / (0.6 - 0) (3 - 0) = 0.5; m = 2: 0.3 / 0.6 * 3 = 1.5.
    np.testing.assert_allclose(out[:, 0], [0.0, 0.5, 1.5, 3.0, 4.0])
    np.testing.assert_array_equal(x[:, 0], [0.0, 5.0, 7.0, 3.0, 4.0])  # input untouched


def test_eq4_holds_nearest_good_sample_at_the_ends():
    x = np.array([[9.0, 1.0], [2.0, 2.0], [3.0, 3.0], [8.0, 8.0]])
    out = interpolate_low_performance(x, np.linspace(0, 1, 4), np.array([0.1, 1, 1, 0.2]), 0.7)
    np.testing.assert_allclose(out, [[2, 2], [2, 2], [3, 3], [3, 3]])


def test_eq4_without_any_good_sample_warns_and_keeps_positions():
    x = np.arange(6.0).reshape(3, 2)
    with pytest.warns(LowPerformanceWarning, match="l_th"):
        out = interpolate_low_performance(x, np.linspace(0, 1, 3), np.full(3, 0.5), 0.7)
    np.testing.assert_array_equal(out, x)


def test_eq4_rejects_bad_input():
    with pytest.raises(ValueError, match="l_th"):
        interpolate_low_performance(np.zeros((3, 1)), np.linspace(0, 1, 3), np.ones(3), 1.5)
    with pytest.raises(ValueError, match="increasing"):
        interpolate_low_performance(np.zeros((3, 1)), np.array([0, 0.5, 0.5]), np.ones(3), 0.5)
    with pytest.raises(ValueError, match="NaN"):
        interpolate_low_performance(np.array([[np.nan], [0], [0]]), np.linspace(0, 1, 3),
                                    np.ones(3), 0.5)


def test_eq6_lookahead_minimum_by_hand():
    l_ref = [1.3, 0.9, 0.2, 1.0, 0.6]
    assert speed_scale(l_ref, 0, delta=2, s_min=0.4) == pytest.approx(0.4 + 0.6 * 0.2)
    assert speed_scale(l_ref, 0, delta=1, s_min=0.4) == pytest.approx(0.4 + 0.6 * 0.9)
    # Window truncated at M - 1.
    assert speed_scale(l_ref, 3, delta=5, s_min=0.4) == pytest.approx(0.4 + 0.6 * 0.6)
    # l_ref above 1 is clipped: s never exceeds 1.
    assert speed_scale(l_ref, 0, delta=0, s_min=0.4) == pytest.approx(1.0)
    assert speed_scale([-0.5, 1.0], 0, delta=0, s_min=0.3) == pytest.approx(0.3)


@pytest.mark.parametrize("kwargs", [dict(j=5), dict(j=-1), dict(delta=-1), dict(s_min=1.5),
                                    dict(delta=1.5)])
def test_eq6_rejects_bad_arguments(kwargs):
    args = dict(j=0, delta=2, s_min=0.4) | kwargs
    with pytest.raises(ValueError):
        speed_scale([1.0, 0.5, 0.2], **args)


def test_lowpass_removes_high_frequency_and_keeps_low():
    fs = 100.0
    t = np.arange(0, 10, 1 / fs)
    slow, fast = np.sin(2 * np.pi * 0.2 * t), 0.5 * np.sin(2 * np.pi * 20 * t)
    out = lowpass(np.column_stack([slow + fast]), fs, cutoff=2.0)[:, 0]
    inner = slice(100, -100)
    assert np.abs(out[inner] - slow[inner]).max() < 0.01
    # The ends of a slow signal are kept (a reference must still reach its goal).
    smooth = np.column_stack([slow + 3.0 * t + 1.0])
    np.testing.assert_allclose(lowpass(smooth, fs, cutoff=2.0)[[0, -1]], smooth[[0, -1]],
                               atol=1e-4)
    # Cutoff above Nyquist: nothing to filter.
    np.testing.assert_array_equal(lowpass(np.c_[slow], 3.0, cutoff=2.0), np.c_[slow])


def test_no_warning_from_eq4_when_good_samples_exist():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        interpolate_low_performance(np.zeros((3, 1)), np.linspace(0, 1, 3),
                                    np.array([1, 0, 1.0]), 0.7)
