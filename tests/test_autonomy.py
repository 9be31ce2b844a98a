"""Eq. 7-9 and the impedance gains against values computed by hand (Table I)."""

import math

import numpy as np
import pytest

from lopal.autonomy import (
    TABLE_I,
    AutonomyFilter,
    c_from_tolerance,
    impedance_gains,
    tolerance_from_c,
    wrench_autonomy,
)

A, B, C = TABLE_I["a"], TABLE_I["b"], TABLE_I["c"]


def table_filter(**kw):
    return AutonomyFilter(TABLE_I["r_plus"], TABLE_I["r_minus"], TABLE_I["r_q_minus"], **kw)


# ---------------------------------------------------------------- eq. 7
def test_wrench_autonomy_table_i_values():
    # 3 / (c a) = 3 / 4.34 = 0.691244; 0.5 (1 + tanh x) = 1 / (1 + exp(-2x)).
    # ||w|| = 8 = a/2 + b: x = 0 -> 0.5.
    # ||w|| = 10: x = 1.382488, 1 / (1 + e^-2.764977) = 1 / 1.063003 = 0.940731.
    # ||w|| = 3 = b: x = -3.456221, 1 / (1 + e^6.912442) = 1 / 1006.71 = 0.000993.
    # ||w|| = 0: x = -5.529954, 1 / (1 + e^11.059908) = 1.573e-5.
    got = wrench_autonomy(np.array([8.0, 10.0, 3.0, 0.0]), A, B, C)
    assert got.shape == (4,)
    np.testing.assert_allclose(got, [0.5, 0.940731, 0.000993, 1.573e-5], rtol=2e-3)


def test_wrench_autonomy_is_monotone_and_symmetric_about_midpoint():
    norms = np.linspace(0.0, 30.0, 301)
    alpha = wrench_autonomy(norms, A, B, C)
    assert np.all(np.diff(alpha) > 0)
    # symmetric about a/2 + b: alpha(8 + t) = 1 - alpha(8 - t)
    t = np.linspace(0.0, 8.0, 17)
    np.testing.assert_allclose(wrench_autonomy(8 + t, A, B, C),
                               1 - wrench_autonomy(8 - t, A, B, C), atol=1e-12)


def test_tolerance_of_table_i_c():
    # c = 3 / (2 atanh(1 - 2 eps)); eps = 0.001: atanh(0.998) = 3.453377 -> c = 0.434357
    assert c_from_tolerance(0.001) == pytest.approx(0.434357, abs=1e-6)
    eps = tolerance_from_c(C)
    assert eps == pytest.approx(0.001, rel=0.01)
    # the tolerance is what the paper says it enforces: alpha_w(b) = 1 - alpha_w(a+b) = eps
    c = c_from_tolerance(0.01)
    assert float(wrench_autonomy(B, A, B, c)) == pytest.approx(0.01, rel=1e-9)
    assert float(wrench_autonomy(A + B, A, B, c)) == pytest.approx(0.99, rel=1e-9)
    assert c_from_tolerance(tolerance_from_c(0.7)) == pytest.approx(0.7, rel=1e-12)


@pytest.mark.parametrize("kwargs, word", [
    ({"wrench_norm": -1.0}, "wrench_norm"),
    ({"wrench_norm": float("nan")}, "wrench_norm"),
    ({"a": 0.0}, "'a'"),
    ({"b": -1.0}, "'b'"),
    ({"c": -0.4}, "'c'"),
])
def test_wrench_autonomy_rejects_bad_input(kwargs, word):
    args = {"wrench_norm": 1.0, "a": A, "b": B, "c": C, **kwargs}
    with pytest.raises(ValueError, match=word):
        wrench_autonomy(**args)


def test_c_from_tolerance_rejects_out_of_range():
    for eps in (0.0, 0.5, -0.1, 0.7):
        with pytest.raises(ValueError, match="epsilon"):
            c_from_tolerance(eps)


# ---------------------------------------------------------------- eq. 8-9
def test_filter_by_hand_table_i():
    f = table_filter()
    assert f.alpha_h == 0.0
    # rise from the initial alpha_w = 0: r+ = 0.03 -> 0.03
    assert f.update(1.0) == pytest.approx(0.03, abs=1e-12)
    # alpha_w unchanged: r- + r_q (1 - 1)^2 = 0.002 -> 0.03 + 0.002 * 0.97 = 0.03194
    assert f.update(1.0) == pytest.approx(0.03194, abs=1e-12)
    # falls to 0.5: r = 0.002 + 0.02 * 0.25 = 0.007 -> 0.03194 + 0.007 (0.5 - 0.03194)
    assert f.update(0.5) == pytest.approx(0.03194 + 0.007 * 0.46806, abs=1e-12)
    # falls to 0: r = 0.022 -> alpha_h * 0.978
    prev = f.alpha_h
    assert f.update(0.0) == pytest.approx(prev * 0.978, abs=1e-12)


def test_filter_ramp_by_hand():
    f = table_filter()
    # rising every step: r+ each time
    # 0.03 * 0.2 = 0.006; 0.006 + 0.03 (0.4 - 0.006) = 0.01782;
    # 0.01782 + 0.03 (0.6 - 0.01782) = 0.0352854
    np.testing.assert_allclose(f.run([0.2, 0.4, 0.6]), [0.006, 0.01782, 0.0352854],
                               atol=1e-12)


def test_filter_rise_on_state_variant():
    f = table_filter(rise_on="state")
    f.update(1.0)
    # alpha_w = 1 > alpha_h = 0.03: still r+ -> 0.03 + 0.03 * 0.97 = 0.0591
    assert f.update(1.0) == pytest.approx(0.0591, abs=1e-12)
    # below alpha_h: r- + r_q (1 - 0)^2 = 0.022
    assert f.update(0.0) == pytest.approx(0.0591 * 0.978, abs=1e-12)


def test_fast_takeover_slow_handback():
    """A push that builds up (as a human's does) hands autonomy over within ~0.2 s at
    1 kHz; after release the robot takes it back several times slower."""
    f = table_filter()
    # 100 ms ramp of the wrench norm from 0 to 20 N, then 0.5 s held with 0.1 N jitter
    rng = np.random.default_rng(0)
    ramp = np.linspace(0, 20, 100)
    held = 20 + 0.1 * rng.standard_normal(500)
    alpha_w = wrench_autonomy(np.concatenate([ramp, held]), A, B, C)
    alpha_h = f.run(alpha_w)
    rise_steps = int(np.argmax(alpha_h > 0.9))
    assert 0 < rise_steps < 250
    assert alpha_h[-1] > 0.99
    # released: alpha_w ~ 1.6e-5, r = 0.002 + 0.02 (1 - alpha_w)^2 ~ 0.022 per step
    released = f.run(wrench_autonomy(np.zeros(2000), A, B, C))
    fall_steps = int(np.argmax(released < 0.1))
    assert fall_steps > 0
    # by hand: 0.99 * 0.978^n < 0.1  ->  n = ceil(ln(0.1/0.99)/ln(0.978)) ~ 103
    assert fall_steps == pytest.approx(math.log(0.1 / alpha_h[-1]) / math.log(0.978), abs=2)
    assert np.all(np.diff(released) <= 0)
    assert released[-1] == pytest.approx(float(wrench_autonomy(0.0, A, B, C)), rel=1e-3)
    # a push that eases off slowly (alpha_w stays close to 1) hands back slowly: r ~ r-,
    # 10x slower than the take-over gain r+
    f2 = table_filter()
    f2.alpha_h, f2.alpha_w_prev = 1.0, 1.0
    slow = f2.run(np.linspace(1.0, 0.9, 100))
    assert slow[-1] > 0.95


def test_filter_reset_and_validation():
    f = table_filter()
    f.run([0.5, 0.9])
    f.reset()
    assert f.alpha_h == 0.0 and f.alpha_w_prev == 0.0
    with pytest.raises(ValueError, match="alpha_w"):
        f.update(float("nan"))
    with pytest.raises(ValueError, match="alpha_w"):
        f.update(1.5)
    with pytest.raises(ValueError, match="r_plus"):
        AutonomyFilter(0.0, 0.002, 0.02)
    with pytest.raises(ValueError, match="r_minus"):
        AutonomyFilter(0.03, 0.5, 0.6)
    with pytest.raises(ValueError, match="rise_on"):
        AutonomyFilter(0.03, 0.002, 0.02, rise_on="sometimes")


# ---------------------------------------------------------------- impedance
def test_impedance_gains_by_hand():
    k_imp = np.array([2500.0] * 3 + [15.0] * 3)
    K, D = impedance_gains(0.75, k_imp)
    assert K.shape == D.shape == (6, 6)
    # 0.25 * 2500 = 625 -> D = 2 * 25 = 50; 0.25 * 15 = 3.75 -> D = 2 * 1.936492 = 3.872983
    np.testing.assert_allclose(np.diag(K), [625.0] * 3 + [3.75] * 3)
    np.testing.assert_allclose(np.diag(D), [50.0] * 3 + [3.872983] * 3, rtol=1e-6)
    assert np.count_nonzero(K - np.diag(np.diag(K))) == 0
    Ks, Ds = impedance_gains(np.array([0.0, 1.0]), k_imp)
    assert Ks.shape == (2, 6, 6)
    np.testing.assert_allclose(np.diag(Ks[0]), k_imp)
    np.testing.assert_allclose(Ks[1], 0.0)
    np.testing.assert_allclose(Ds[1], 0.0)
    with pytest.raises(ValueError, match="alpha_h"):
        impedance_gains(1.2, k_imp)
    with pytest.raises(ValueError, match="k_imp"):
        impedance_gains(0.5, [[1.0]])


def test_substeps_equal_repeated_updates_with_alpha_w_held():
    # by hand, 10 steps of r+ = 0.03: 1 - 0.97^10 = 0.262575
    coarse = table_filter(substeps=10)
    assert coarse.update(0.8) == pytest.approx(0.8 * 0.262575, rel=1e-5)
    # the same as 10 fine steps with alpha_w held and the rising branch kept
    fine = table_filter(rise_on="state")
    for _ in range(10):
        fine.update(0.8)
    assert coarse.alpha_h == pytest.approx(fine.alpha_h, rel=1e-12)
    # release: r = 0.002 + 0.02 (1 - 0)^2 = 0.022 -> 1 - 0.978^10 = 0.199450
    before = coarse.alpha_h
    assert coarse.update(0.0) == pytest.approx(before * (1 - 0.199450), rel=1e-5)
    with pytest.raises(ValueError, match="substeps"):
        table_filter(substeps=0)
