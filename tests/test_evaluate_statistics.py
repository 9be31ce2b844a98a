"""Metrics and statistics of lopal-evaluate against hand-computed values and scipy."""

import math

import numpy as np
import pytest
from scipy import stats

from lopal import Demonstration
from lopal_envs.experiments.metrics import (
    demo_metric_for,
    demo_set_metrics,
    path_penalty_fraction,
    penalty_metrics,
    rollout_metrics,
)
from lopal_envs.experiments.statistics import (
    compare_methods,
    format_table,
    paired_test,
    rank_biserial,
    summarize,
)


# ----------------------------------------------------------------------------- metrics
def test_path_fraction_weights_points_by_adjacent_segments():
    # Segments of length 1, 3 (then 0 total on the last point): point weights
    # 0.5, 2.0, 1.5 of a total length 4.
    poses = np.array([[0.0, 0.0], [1.0, 0.0], [4.0, 0.0]])
    assert path_penalty_fraction(poses, [0, 1, 0]) == pytest.approx(2.0 / 4.0)
    assert path_penalty_fraction(poses, [0, 0, 1]) == pytest.approx(1.5 / 4.0)
    assert path_penalty_fraction(poses, [1, 0, 0]) == pytest.approx(0.5 / 4.0)


def test_path_fraction_of_a_motionless_path_is_the_mean():
    poses = np.zeros((4, 2))
    assert path_penalty_fraction(poses, [1, 0, 0, 0]) == 0.25


def test_penalty_metrics_by_hand():
    poses = np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 5.0], [3.0, 6.0]])  # lengths 5, 1, 1
    m = penalty_metrics(poses, [0.0, 1.0, 1.0, 0.0])
    assert m["count"] == 2.0
    assert m["fraction"] == 0.5
    assert m["path_length"] == pytest.approx(7.0)
    # weights 2.5, 3.0, 1.0, 0.5: penalised 3.0 + 1.0 of 7
    assert m["path_fraction"] == pytest.approx(4.0 / 7.0)


@pytest.mark.parametrize("poses, penalties, match", [
    (np.zeros((3, 2)), [0.0, 1.0], "shape"),
    (np.zeros((2, 2)), [0.0, np.nan], "NaN"),
    (np.zeros((0, 2)), [], "non-empty"),
])
def test_penalty_metrics_reject_bad_input(poses, penalties, match):
    with pytest.raises(ValueError, match=match):
        penalty_metrics(poses, penalties)


def test_rollout_metrics_by_step_and_by_driven_distance():
    # A car that slows down where it is penalised (as eq. 6 makes a LOPAL policy do):
    # segments 1, 0.25, 0.25, 1 (total 2.5); the penalised points 2 and 3 carry
    # (0.125 + 0.125) + (0.125 + 0.5) = 0.875 of it, while they are 2 of the 5 steps.
    poses = np.array([[1.0, 0.0], [2.0, 0.0], [2.25, 0.0], [2.5, 0.0], [3.5, 0.0]])
    progress = [0.0, 0.2, 0.4, 0.45, 0.5, 0.7]
    done = rollout_metrics(poses, [0, 0, 1, 1, 0], progress, completed=True, dt=0.02)
    assert done["steps"] == 5 and done["penalty_count"] == 2.0
    assert done["penalty_fraction"] == pytest.approx(0.4)
    assert done["penalty_path_fraction"] == pytest.approx(0.875 / 2.5)
    assert done["path_length"] == pytest.approx(2.5)
    # progress gained on unpenalised steps: 0.2 + 0.2 + 0.2 of the task
    assert done["traced_without_penalty"] == pytest.approx(60.0)
    assert done["progress"] == 0.7 and done["lap_time"] == pytest.approx(0.1)
    stuck = rollout_metrics(poses[:2], [0, 0], [0.0, 0.2, 0.4], completed=False, dt=0.02)
    assert math.isnan(stuck["lap_time"]) and stuck["progress"] == 0.4
    with pytest.raises(ValueError, match="poses must have shape"):
        rollout_metrics(poses[:3], [0, 0], [0.0, 0.1, 0.2], completed=False, dt=0.02)


def test_demo_set_metrics_mean_and_min():
    line = np.column_stack([np.arange(4.0), np.zeros(4)])
    a = Demonstration(poses=line, penalties=np.array([0.0, 0.0, 0.0, 0.0]))
    b = Demonstration(poses=line, penalties=np.array([1.0, 1.0, 0.0, 0.0]))
    m = demo_set_metrics([a, b])
    assert m["count_mean"] == 1.0 and m["count_min"] == 0.0
    assert m["fraction_mean"] == 0.25 and m["fraction_min"] == 0.0
    # b: weights 0.5, 1, 1, 0.5 of 3 -> penalised 1.5 / 3
    assert m["path_fraction_mean"] == pytest.approx(0.25)
    with pytest.raises(ValueError, match="at least one"):
        demo_set_metrics([])


def test_demo_metric_pairs_method_and_demo_columns():
    assert demo_metric_for("ref_penalty_path_fraction") == "demo_penalty_path_fraction"
    assert demo_metric_for("rollout_penalty_count") == "demo_penalty_count"
    assert demo_metric_for("rollout_lap_time") is None


# -------------------------------------------------------------------------- statistics
def test_rank_biserial_by_hand():
    # d = 1, -2, 3, 0, 4: the zero is dropped; ranks of |d| 1, 2, 3, 4;
    # R+ = 1 + 3 + 4 = 8, R- = 2 -> r = 6 / 10.
    assert rank_biserial([1, -2, 3, 0, 4], [0, 0, 0, 0, 0]) == pytest.approx(0.6)
    # ties: |d| = 1, 1, 2 -> ranks 1.5, 1.5, 3; R+ = 4.5, R- = 1.5 -> r = 0.5
    assert rank_biserial([1, -1, 2], [0, 0, 0]) == pytest.approx(0.5)
    # sign convention: x larger everywhere -> +1; swapped -> -1; no difference -> 0
    assert rank_biserial([2, 3, 4], [1, 1, 1]) == 1.0
    assert rank_biserial([1, 1, 1], [2, 3, 4]) == -1.0
    assert rank_biserial([1, 2], [1, 2]) == 0.0


def test_rank_biserial_vectorized_matches_rows():
    rng = np.random.default_rng(3)
    x = rng.integers(0, 4, size=(50, 7)).astype(float)  # many ties and zeros
    y = rng.integers(0, 4, size=(50, 7)).astype(float)
    batch = rank_biserial(x, y, axis=-1)
    for i in range(50):
        d = x[i] - y[i]
        d = d[d != 0]
        if d.size == 0:
            assert batch[i] == 0.0
            continue
        ranks = stats.rankdata(np.abs(d))
        r_plus, r_minus = ranks[d > 0].sum(), ranks[d < 0].sum()
        assert batch[i] == pytest.approx((r_plus - r_minus) / (r_plus + r_minus))
    np.testing.assert_allclose(rank_biserial(x.T, y.T, axis=0), batch)


def test_rank_biserial_equals_scipy_statistic_relation():
    # r = (R+ - R-) / (R+ + R-) with R+ + R- = n (n + 1) / 2 and W = min(R+, R-).
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=15), rng.normal(0.4, 1.0, size=15)
    w = stats.wilcoxon(x, y).statistic
    total = 15 * 16 / 2
    r = rank_biserial(x, y)
    assert min((1 + r) * total / 2, (1 - r) * total / 2) == pytest.approx(w)


def test_paired_test_matches_scipy_and_ci_brackets_r():
    rng = np.random.default_rng(1)
    x = rng.normal(size=20)
    y = x + rng.normal(0.6, 0.8, size=20)
    out = paired_test(x, y, n_resamples=2000, seed=4)
    ref = stats.wilcoxon(x, y, zero_method="wilcox")
    assert out["p_value"] == pytest.approx(ref.pvalue)
    assert out["statistic"] == pytest.approx(ref.statistic)
    assert out["n_pairs"] == 20 and out["n_nonzero"] == 20
    assert out["r"] < 0  # y is larger: negative r
    assert out["ci_low"] <= out["r"] <= out["ci_high"] and out["ci_high"] <= 1.0
    boot = stats.bootstrap((x, y), rank_biserial, paired=True, vectorized=True,
                           n_resamples=2000, method="percentile",
                           rng=np.random.default_rng(4))
    assert out["ci_low"] == pytest.approx(boot.confidence_interval.low)
    assert out["ci_high"] == pytest.approx(boot.confidence_interval.high)
    assert paired_test(x, y, n_resamples=2000, seed=4) == out  # seeded


@pytest.mark.parametrize("n", [5, 9, 13, 14])
def test_paired_test_with_ties_and_zeros_is_scipys_wilcoxon(n):
    """Ties and zeros under 14 pairs take a vectorised exact permutation test: the
    p-value and statistic of scipy's own ``wilcoxon`` (its method "auto")."""
    rng = np.random.default_rng(n)
    x = rng.integers(0, 4, size=n).astype(float)  # few values: ties and zeros
    y = rng.integers(0, 4, size=n).astype(float)
    d = np.abs(x - y)
    assert np.count_nonzero(d) < n and np.unique(d[d > 0]).size < np.count_nonzero(d)
    out = paired_test(x, y, n_resamples=10)
    ref = stats.wilcoxon(x, y, zero_method="wilcox", alternative="two-sided")
    assert out["p_value"] == pytest.approx(ref.pvalue, rel=1e-12, abs=1e-15)
    assert out["statistic"] == ref.statistic


def test_paired_test_degenerate_cases():
    same = paired_test([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])
    assert same["p_value"] == 1.0 and same["r"] == 0.0 and same["n_nonzero"] == 0
    always = paired_test([2.0, 3.0, 4.0, 5.0], [1.0, 1.0, 1.0, 1.0], n_resamples=500)
    assert always["r"] == 1.0 and always["ci_low"] == 1.0 and always["ci_high"] == 1.0
    # exact two-sided p of 4 positive differences: 2 / 2**4
    assert always["p_value"] == pytest.approx(2 / 16)
    one = paired_test([1.0], [0.0])
    assert one["r"] == 1.0 and math.isnan(one["ci_low"])
    with pytest.raises(ValueError, match="equal length"):
        paired_test([1.0, 2.0], [1.0])
    with pytest.raises(ValueError, match="NaN"):
        paired_test([1.0, np.nan], [1.0, 2.0])


def _rows():
    rows = []
    for session in range(6):
        for n in (1, 2):
            for method, shift in (("a", 0.0), ("b", 1.0 + session), ("c", 0.0)):
                value = session + shift if not (method == "c" and n == 2) else "nan"
                rows.append({"env": "E", "track": "t", "n_demos": str(n), "method": method,
                             "session": str(session), "seed": "0", "m": str(value)})
    return rows


def test_compare_methods_pairs_by_session_within_n_demos():
    out = compare_methods(_rows(), "m", n_resamples=200)
    keyed = {(r["n_demos"], r["method_a"], r["method_b"]): r for r in out}
    ab = keyed[("1", "a", "b")]
    assert ab["n_pairs"] == 6 and ab["r"] == -1.0  # b is larger in every session
    assert ab["p_value"] == pytest.approx(stats.wilcoxon(np.arange(6.0),
                                                         2 * np.arange(6.0) + 1).pvalue)
    assert ab["mean_diff"] == pytest.approx(-np.mean(np.arange(6.0) + 1))
    assert keyed[("1", "a", "c")]["n_nonzero"] == 0
    # c has only NaN at n_demos = 2: no comparison with it there
    assert ("2", "a", "c") not in keyed and ("2", "a", "b") in keyed
    ordered = compare_methods(_rows(), "m", methods=["b", "a"], n_resamples=200)
    assert {(r["method_a"], r["method_b"]) for r in ordered} == {("b", "a")}
    assert ordered[0]["r"] == 1.0


def test_summarize_against_numpy():
    rows = _rows()
    out = summarize(rows, ["m"], group_columns=("method", "n_demos"))
    b1 = next(r for r in out if r["method"] == "b" and r["n_demos"] == "1")
    values = 2 * np.arange(6.0) + 1
    assert b1["n"] == 6
    assert b1["mean"] == pytest.approx(values.mean())
    assert b1["std"] == pytest.approx(values.std(ddof=1))
    assert b1["median"] == pytest.approx(np.median(values))
    assert b1["q25"] == pytest.approx(np.percentile(values, 25))
    c2 = next(r for r in out if r["method"] == "c" and r["n_demos"] == "2")
    assert c2["n"] == 0 and math.isnan(c2["mean"])


def test_format_table_aligns_columns():
    text = format_table([{"a": 1.23456, "b": "x"}, {"a": float("nan"), "b": "long"}], ["a", "b"])
    lines = text.splitlines()
    assert lines[0].split() == ["a", "b"]
    assert "1.235" in lines[2] and "nan" in lines[3]
    assert len({len(line) for line in lines}) == 1
