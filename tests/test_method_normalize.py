"""NormalizeData (Algorithm 1) as an explicit choice: fit_gmm's per-dimension
standardize and the ``normalize`` parameter of the fit, checked by hand with K = 1
(one component's EM is the sample mean and covariance plus the floor)."""

import numpy as np
import pytest

import lopal
from lopal.alignment import align_demonstrations
from lopal.gmm import fit_gmm
from lopal.methods import NORMALIZE_MODES, default_normalize, normalize_data
from lopal.presets import PARAMETERS, PRESETS


def _data(n=400, seed=0):
    rng = np.random.default_rng(seed)
    return np.column_stack([np.linspace(0, 1, n), rng.uniform(0, 1, n),
                            rng.normal(50.0, 20.0, n), rng.normal(-3.0, 0.5, n)])


@pytest.mark.parametrize("mask", [True, False, [True, False, True, True],
                                  [False, True, False, True]])
def test_fit_gmm_standardize_per_dimension_floor_by_hand(mask):
    data = _data()
    reg = 1e-3
    gmm = fit_gmm(data, 1, reg_covar=reg, standardize=np.array(mask) if
                  isinstance(mask, list) else mask)
    flags = np.broadcast_to(np.asarray(mask), (4,))
    var = data.var(axis=0)
    # a z-scored dimension's floor is reg times its variance, the others' reg itself
    expected = np.where(flags, var * (1 + reg), var + reg)
    np.testing.assert_allclose(np.diag(gmm.covariances[0]), expected, rtol=1e-9)
    np.testing.assert_allclose(gmm.means[0], data.mean(axis=0), rtol=1e-9, atol=1e-12)


def test_fit_gmm_standardize_all_equals_true_and_rejects_bad_masks():
    data = _data()
    a = fit_gmm(data, 3, standardize=True)
    b = fit_gmm(data, 3, standardize=np.ones(4, bool))
    np.testing.assert_array_equal(a.means, b.means)
    np.testing.assert_array_equal(a.covariances, b.covariances)
    for bad in (np.ones(3, bool), np.ones(4), "all", [True, False, "z", True]):
        with pytest.raises(ValueError, match="standardize"):
            fit_gmm(data, 3, standardize=bad)


def test_normalize_data_options():
    assert normalize_data(4, "all", True) == [True] * 4
    assert normalize_data(4, "all-but-l", True) == [True, False, True, True]
    assert normalize_data(3, "all-but-l", False) == [True] * 3  # no l column
    assert normalize_data(4, "none", True) == [False] * 4
    assert normalize_data(4, "range", True) == [False, False, "range", "range"]
    assert normalize_data(3, "range", False) == [False, "range", "range"]
    with pytest.raises(ValueError, match="normalize"):
        normalize_data(4, "minmax", True)


def test_auto_normalize_is_range_for_planar_poses_and_z_scores_for_6d():
    assert [default_normalize(d) for d in (1, 2, 3, 6)] == ["range", "range", "range", "all"]
    # [phase, l, x, y] of the car; [phase, x, y] of P-GMR; [phase, l, 6-D pose] of the pipe
    assert normalize_data(4, "auto", True) == [False, False, "range", "range"]
    assert normalize_data(3, "auto", False) == [False, "range", "range"]
    assert normalize_data(8, "auto", True) == [True] * 8
    assert normalize_data(7, "auto", False) == [True] * 7


def test_fit_gmm_range_by_hand():
    """K = 1 with "range": the floor is reg times the squared range of the dimension."""
    data = _data()
    reg = 1e-3
    gmm = fit_gmm(data, 1, reg_covar=reg, standardize=[False, False, "range", "range"])
    span = np.ptp(data, axis=0)
    expected = data.var(axis=0) + reg * np.array([1.0, 1.0, span[2] ** 2, span[3] ** 2])
    np.testing.assert_allclose(np.diag(gmm.covariances[0]), expected, rtol=1e-9)
    np.testing.assert_allclose(gmm.means[0], data.mean(axis=0), rtol=1e-9, atol=1e-12)


def _demo(seed):
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, 300)
    poses = np.column_stack([30 * np.cos(t), 20 * np.sin(t)]) + rng.normal(0, 0.1, (300, 2))
    penalties = (np.abs(t - 3) < 0.3 + 0.1 * seed).astype(float)
    return lopal.Demonstration(poses=poses, penalties=penalties, dt=0.02)


@pytest.mark.parametrize("mode", NORMALIZE_MODES)
def test_fit_normalize_keeps_l_scale_by_hand(mode):
    """K = 1: the l variance EM returns is var(l) (1 + reg) when l is z-scored, else
    var(l) + reg (``reg_covar`` in l's own units)."""
    demos = [_demo(0), _demo(1)]
    reg = 1e-3
    model = lopal.fit(demos, "lp-gmr", n_components=1, reg_covar=reg, normalize=mode)
    aligned = align_demonstrations(demos, 200, q=3)
    var_l = aligned.performance.var()
    expected = var_l * (1 + reg) if mode == "all" else var_l + reg
    assert model.gmm.covariances[0, 1, 1] == pytest.approx(expected, rel=1e-6)
    var_x = aligned.poses[..., 0].var()
    ranged = var_x + reg * np.ptp(aligned.poses[..., 0]) ** 2
    expected_x = {"all": var_x * (1 + reg), "all-but-l": var_x * (1 + reg),
                  "none": var_x + reg, "range": ranged,
                  "auto": ranged}[mode]  # planar poses: "auto" is "range"
    assert model.gmm.covariances[0, 2, 2] == pytest.approx(expected_x, rel=1e-6)


def test_normalize_is_a_parameter_of_both_presets():
    assert "normalize" in PARAMETERS and PARAMETERS["normalize"][0] == "fit"
    assert PRESETS["default"]["normalize"] in NORMALIZE_MODES
    assert PRESETS["paper"]["normalize"] in NORMALIZE_MODES
    with pytest.raises(ValueError, match="normalize"):
        lopal.fit([_demo(0)], "gmr", normalize="z")
