"""The four methods end to end on synthetic demos, and their degenerate inputs."""

import subprocess
import sys
import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import lopal
from lopal import Demonstration, DemonstrationError, UnknownMethodError
from lopal.interpolation import LowPerformanceWarning
from lopal.methods import METHODS, DegenerateDataWarning


def straight_demo(offset, bump_region=None, bump=0.0, n=300, penalize=True, dt=None):
    """y = offset along x in [0, 10]; a sine bump (penalized) inside ``bump_region``."""
    x = np.linspace(0, 10, n)
    y = np.full(n, offset)
    penalties = np.zeros(n)
    if bump_region is not None:
        lo, hi = bump_region
        inside = (x > lo) & (x < hi)
        y[inside] += bump * np.sin(np.pi * (x[inside] - lo) / (hi - lo))
        penalties[inside] = 1.0 if penalize else 0.0
    return Demonstration(poses=np.column_stack([x, y]), penalties=penalties, dt=dt)


def y_between(reference, lo, hi):
    x, y = reference.poses.T
    return y[(x > lo) & (x < hi)]


@pytest.fixture(scope="module")
def two_demos():
    # A (y = +0.1) takes a penalized detour in [2, 4]; B (y = -0.1) in [6, 8].
    return [straight_demo(0.1, (2, 4), 1.0), straight_demo(-0.1, (6, 8), -1.0, n=250)]


@pytest.fixture(scope="module")
def references(two_demos):
    return {m: lopal.fit(two_demos, m).reference(M=500) for m in METHODS}


def test_registry_lists_the_four_methods():
    assert set(METHODS) <= set(lopal.available_methods())
    with pytest.raises(UnknownMethodError, match="available"):
        lopal.fit([straight_demo(0.0)], "no-such-method")


def test_gmr_averages_into_the_penalized_detours(references):
    ref = references["gmr"]
    assert y_between(ref, 2.8, 3.2).mean() > 0.3
    assert y_between(ref, 6.8, 7.2).mean() < -0.3
    np.testing.assert_array_equal(ref.performance, 1.0)


@pytest.mark.parametrize("method", ["p-gmr", "lp-gmr", "lp-gmr+i"])
def test_performance_aware_methods_follow_the_locally_good_demo(references, method):
    ref = references[method]
    # In [2, 4] B is the good one (y = -0.1), in [6, 8] A is (y = +0.1).
    np.testing.assert_allclose(y_between(ref, 2.3, 3.7), -0.1, atol=0.03)
    np.testing.assert_allclose(y_between(ref, 6.3, 7.7), 0.1, atol=0.03)


def test_lp_gmr_performance_is_high_where_some_demo_is_good(references):
    ref = references["lp-gmr"]
    assert ref.performance.min() > 0.7  # every region has a good demo
    assert ref.performance.max() > 1.0  # eq. 2 is not clipped


def test_lp_gmr_i_bridges_a_region_penalized_in_every_demo():
    demos = [straight_demo(0.1, (4, 6), 1.0), straight_demo(-0.1, (4, 6), 0.8, n=250)]
    lp = lopal.fit(demos, "lp-gmr").reference(M=500)
    lpi = lopal.fit(demos, "lp-gmr+i").reference(M=500)
    assert y_between(lp, 4.8, 5.2).mean() > 0.6  # nothing good to follow there
    assert np.clip(lp.performance[(lp.poses[:, 0] > 4.8) & (lp.poses[:, 0] < 5.2)], 0, 1).max() \
        < 0.7
    # Interpolated between the good samples on either side: near y = 0.
    assert np.abs(y_between(lpi, 4.5, 5.5)).max() < 0.25
    # Outside the bridged region the reference is unchanged (up to the low-pass).
    np.testing.assert_allclose(y_between(lpi, 1, 3), y_between(lp, 1, 3), atol=0.02)


def test_reference_timing_and_twist():
    # 300 samples at 1/50 s: 6 s for 10 m, so 10/6 m/s along x.
    ref = lopal.fit([straight_demo(0.0)], "gmr").reference(M=200)
    np.testing.assert_allclose(ref.phase, np.linspace(0, 1, 200))
    np.testing.assert_allclose(ref.twist[10:-10, 0], 10 / 6, rtol=0.05)
    np.testing.assert_allclose(ref.twist[10:-10, 1], 0.0, atol=0.02)
    # dt from the demos: 300 samples at 0.1 s is 30 s.
    ref = lopal.fit([straight_demo(0.0, dt=0.1)], "gmr").reference(M=200)
    np.testing.assert_allclose(ref.twist[10:-10, 0], 10 / 30, rtol=0.05)


def test_lp_gmr_i_policy_drives_the_reference_in_simulation(two_demos):
    policy = lopal.fit(two_demos, "lp-gmr+i").policy(M=500, k_ds_translation=10.0)
    pose = np.array([0.0, 0.5])
    policy.reset()
    for _ in range(5000):
        pose = pose + 0.01 * policy.act(pose)
        if policy.finished:
            break
    assert policy.finished
    assert pose[0] == pytest.approx(10.0, abs=0.3)
    assert policy.speed_scale > 0.4


def test_single_demo_and_unequal_lengths_give_valid_references():
    single = [straight_demo(0.0, (4, 6), 1.0, n=120)]
    unequal = [straight_demo(0.0, n=80), straight_demo(0.2, n=1500)]
    for demos in (single, unequal):
        for method in METHODS:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", LowPerformanceWarning)
                ref = lopal.fit(demos, method).reference(M=100)
            assert np.isfinite(ref.poses).all() and np.isfinite(ref.twist).all()
            assert ref.poses[0, 0] == pytest.approx(0.0, abs=0.2)
            assert ref.poses[-1, 0] == pytest.approx(10.0, abs=0.2)
    # Unequal lengths weigh the same after alignment: the mean of y = 0 and y = 0.2.
    ref = lopal.fit(unequal, "gmr").reference(M=100)
    np.testing.assert_allclose(ref.poses[10:-10, 1], 0.1, atol=0.02)


def test_pauses_do_not_stall_the_reference():
    demo = straight_demo(0.0, n=200)
    paused = np.r_[demo.poses[:80], np.repeat(demo.poses[80:81], 100, axis=0), demo.poses[80:]]
    demo = Demonstration(poses=paused, penalties=np.zeros(len(paused)))
    for method in METHODS:
        ref = lopal.fit([demo], method).reference(M=100)
        step = np.linalg.norm(np.diff(ref.poses, axis=0), axis=1)
        np.testing.assert_allclose(step[2:-2], 10 / 99, rtol=0.1)


def test_no_penalty_anywhere_reduces_lp_gmr_to_gmr():
    demos = [straight_demo(0.1), straight_demo(-0.1, n=200)]
    gmr_ref = lopal.fit(demos, "gmr").reference(M=100)
    for method in ("lp-gmr", "lp-gmr+i"):
        ref = lopal.fit(demos, method).reference(M=100)
        # l is constant (1): EM keeps its variance positive through reg_covar.
        assert ref.performance.min() > 1.0
        np.testing.assert_allclose(ref.poses, gmr_ref.poses, atol=0.02)


def test_every_sample_penalized():
    demos = [straight_demo(0.1, (-1, 11), 0.5), straight_demo(-0.1, (-1, 11), 0.5)]
    with pytest.warns(DegenerateDataWarning, match="every sample"):
        p_ref = lopal.fit(demos, "p-gmr").reference(M=100)
    np.testing.assert_allclose(p_ref.poses, lopal.fit(demos, "gmr").reference(M=100).poses)
    lp_ref = lopal.fit(demos, "lp-gmr").reference(M=100)
    assert np.clip(lp_ref.performance, 0, 1).max() < 0.7
    with pytest.warns(LowPerformanceWarning):
        lpi_ref = lopal.fit(demos, "lp-gmr+i").reference(M=100)
    assert np.isfinite(lpi_ref.poses).all()


def test_orientation_demos_across_pi_give_a_continuous_reference():
    n = 300
    s = np.linspace(0, 1, n)
    angle = 2.5 + 1.5 * s  # about z, past pi
    demos = []
    for offset in (-0.01, 0.01):
        rotvec = Rotation.from_rotvec(np.outer(angle + offset, [0, 0, 1])).as_rotvec()
        poses = np.column_stack([s, 0 * s + offset, 0 * s, rotvec])
        demos.append(Demonstration(poses=poses, penalties=np.zeros(n)))
    ref = lopal.fit(demos, "lp-gmr+i").reference(M=200)
    assert np.abs(np.diff(ref.poses[:, 3:], axis=0)).max() < 0.1
    expected = Rotation.from_rotvec(np.outer(2.5 + 1.5 * ref.phase, [0, 0, 1]))
    error = (Rotation.from_rotvec(ref.poses[:, 3:]) * expected.inv()).magnitude()
    assert error[5:-5].max() < 0.02
    # Angular velocity: 1.5 rad over the reference's duration (300 samples at 1/50 s).
    np.testing.assert_allclose(ref.twist[20:-20, 5], 1.5 / 6.0, rtol=0.05)


def test_bad_demo_sets_raise_clear_errors():
    good = straight_demo(0.0)
    with pytest.raises(DemonstrationError, match="empty"):
        lopal.fit([], "gmr")
    with pytest.raises(DemonstrationError, match="not a Demonstration"):
        lopal.fit([np.zeros((10, 2))], "gmr")
    three_d = Demonstration(poses=np.zeros((10, 3)), penalties=np.zeros(10))
    with pytest.raises(DemonstrationError, match="pose sizes differ"):
        lopal.fit([good, three_d], "lp-gmr")
    broken = straight_demo(0.0)
    broken.poses[5, 1] = np.nan  # mutated after construction
    with pytest.raises(DemonstrationError, match="NaN"):
        lopal.fit([broken], "gmr")
    with pytest.raises(DemonstrationError, match="at least 2"):
        lopal.fit([Demonstration(poses=np.zeros((1, 2)), penalties=np.zeros(1))], "gmr")
    with pytest.raises(ValueError, match="q must be"):
        lopal.fit([good], "lp-gmr", q=0)
    with pytest.raises(ValueError, match="l_th"):
        lopal.fit([good], "lp-gmr+i", l_th=1.5)
    with pytest.raises(ValueError, match="M must be"):
        lopal.fit([good], "gmr").reference(M=1)


def test_align_demonstrations_checks_its_demos_unless_told_they_are_checked():
    from lopal.alignment import align_demonstrations, check_demos

    broken = straight_demo(0.0)
    broken.poses[5, 1] = np.nan
    with pytest.raises(DemonstrationError, match="NaN"):
        align_demonstrations([broken], 50)
    demos = check_demos([straight_demo(0.0), straight_demo(0.3)], q=3)
    once, twice = (align_demonstrations(demos, 50, checked=c) for c in (True, False))
    np.testing.assert_array_equal(once.poses, twice.poses)
    np.testing.assert_array_equal(once.performance, twice.performance)


def test_lopal_does_not_import_gymnasium():
    code = "import sys, lopal; lopal.fit; sys.exit('gymnasium' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
