"""lopal.gmm: EM wrapper, vectorized GMR against exact conditioning and the gmr package,
and the BIC choice of K against scikit-learn's BIC."""

import gmr
import numpy as np
import pytest
from sklearn.mixture import GaussianMixture

import lopal.methods
from lopal.gmm import GMM, bic, condition, fit_gmm, fit_gmm_by_bic, n_free_parameters
from lopal.methods import BIC_N_COMPONENTS


def random_gmm(rng, k, d):
    a = rng.normal(size=(k, d, d))
    covariances = a @ a.transpose(0, 2, 1) + 0.3 * np.eye(d)
    weights = rng.uniform(0.2, 1.0, k)
    return GMM(weights / weights.sum(), rng.normal(scale=2.0, size=(k, d)), covariances)


def test_gmr_hand_computed_two_dims():
    # mu = (1, 2), S = [[2, 1], [1, 3]]: x2 | x1 = 3 has mean 2 + 1/2 * 2 = 3, var 3 - 1/2.
    gmm = GMM(np.ones(1), np.array([[1.0, 2.0]]), np.array([[[2.0, 1.0], [1.0, 3.0]]]))
    mean, cov = condition(gmm, np.array([[3.0]]), [0], [1])
    assert mean[0, 0] == pytest.approx(3.0)
    assert cov[0, 0, 0] == pytest.approx(2.5)


def test_gmr_single_component_is_exact_gaussian_conditioning():
    rng = np.random.default_rng(1)
    gmm = random_gmm(rng, 1, 5)
    a_dims, b_dims = [3, 0], [1, 4, 2]
    inputs = rng.normal(size=(7, 2))
    mean, cov = condition(gmm, inputs, a_dims, b_dims)
    mu, s = gmm.means[0], gmm.covariances[0]
    s_aa = s[np.ix_(a_dims, a_dims)]
    s_ba = s[np.ix_(b_dims, a_dims)]
    expected_mean = mu[b_dims] + np.linalg.solve(s_aa, (inputs - mu[a_dims]).T).T @ s_ba.T
    expected_cov = s[np.ix_(b_dims, b_dims)] - s_ba @ np.linalg.solve(s_aa, s_ba.T)
    np.testing.assert_allclose(mean, expected_mean, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(cov, np.broadcast_to(expected_cov, cov.shape), rtol=1e-10,
                               atol=1e-12)


@pytest.mark.parametrize("in_dims,out_dims", [([0], [1, 2, 3]), ([2, 0], [3, 1]), ([1], [0])])
def test_gmr_matches_gmr_package(in_dims, out_dims):
    rng = np.random.default_rng(2)
    gmm = random_gmm(rng, 6, 4)
    inputs = rng.normal(scale=2.0, size=(25, len(in_dims)))
    mean, cov = condition(gmm, inputs, in_dims, out_dims)
    oracle = gmr.GMM(n_components=6, priors=gmm.weights, means=gmm.means,
                     covariances=gmm.covariances)
    # gmr returns every remaining dimension, in increasing order.
    remaining = [d for d in range(4) if d not in in_dims]
    pick = [remaining.index(d) for d in out_dims]
    for m, query in enumerate(inputs):
        mvn = oracle.condition(in_dims, query).to_mvn()
        np.testing.assert_allclose(mean[m], mvn.mean[pick], rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(cov[m], mvn.covariance[np.ix_(pick, pick)], rtol=1e-8,
                                   atol=1e-10)
    # the mean alone (eq. 3's callers) is the same mean, bit for bit
    mean_only, none = condition(gmm, inputs, in_dims, out_dims, covariance=False)
    assert none is None
    np.testing.assert_array_equal(mean_only, mean)


def test_gmr_log_domain_far_query_picks_nearest_component():
    # At 1000 std the densities underflow to 0 in linear space (0/0); in the log domain
    # the component at 10 dominates the one at 0.
    cov = np.array([[1.0, 0.5], [0.5, 1.0]])
    gmm = GMM(np.array([0.5, 0.5]), np.array([[0.0, 0.0], [10.0, 5.0]]),
              np.stack([cov, cov]))
    mean, var = condition(gmm, np.array([[1000.0]]), [0], [1])
    assert np.isfinite(mean).all() and np.isfinite(var).all()
    assert mean[0, 0] == pytest.approx(5.0 + 0.5 * (1000.0 - 10.0))
    assert var[0, 0, 0] == pytest.approx(0.75)


def test_fit_gmm_maps_back_to_data_units():
    rng = np.random.default_rng(3)
    # Wildly different scales: EM only copes because it runs on standardized data.
    data = np.column_stack([1e4 + rng.normal(size=2000), 1e-3 * rng.normal(size=2000)])
    data[:, 1] += 2e-4 * (data[:, 0] - 1e4)
    gmm = fit_gmm(data, 1, reg_covar=1e-6)
    np.testing.assert_allclose(gmm.means[0], data.mean(axis=0), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(gmm.covariances[0], np.cov(data.T, bias=True), rtol=1e-4)


def test_fit_gmm_separates_clusters_and_is_seeded():
    rng = np.random.default_rng(4)
    data = np.r_[rng.normal(size=(300, 2)), rng.normal(size=(300, 2)) + [8.0, -8.0]]
    a = fit_gmm(data, 2, random_state=5)
    b = fit_gmm(data, 2, random_state=5)
    np.testing.assert_array_equal(a.means, b.means)
    order = np.argsort(a.means[:, 0])
    np.testing.assert_allclose(a.means[order], [[0, 0], [8, -8]], atol=0.2)
    np.testing.assert_allclose(a.weights, [0.5, 0.5], atol=1e-6)


def test_fit_gmm_constant_dimension_is_regularized():
    rng = np.random.default_rng(6)
    data = np.column_stack([rng.normal(size=100), np.full(100, 1.0)])
    gmm = fit_gmm(data, 2)
    assert np.all(gmm.covariances[:, 1, 1] > 0)
    np.testing.assert_allclose(gmm.means[:, 1], 1.0)


@pytest.mark.parametrize("data,k,match", [
    (np.zeros((0, 2)), 1, "empty"),
    (np.array([[0.0, np.nan], [1.0, 1.0]]), 1, "NaN"),
    (np.zeros(5), 1, "shape"),
    (np.random.default_rng(0).normal(size=(3, 2)), 4, "exceeds"),
    (np.random.default_rng(0).normal(size=(3, 2)), 0, "positive"),
])
def test_fit_gmm_rejects_bad_input(data, k, match):
    with pytest.raises(ValueError, match=match):
        fit_gmm(data, k)


def test_condition_rejects_bad_input():
    gmm = random_gmm(np.random.default_rng(7), 2, 3)
    with pytest.raises(ValueError, match="overlap"):
        condition(gmm, np.zeros((2, 1)), [0], [0, 1])
    with pytest.raises(ValueError, match="shape"):
        condition(gmm, np.zeros((2, 2)), [0], [1])
    with pytest.raises(ValueError, match="out of range"):
        condition(gmm, np.zeros((2, 1)), [3], [1])
    with pytest.raises(ValueError, match="NaN"):
        condition(gmm, np.array([[np.nan]]), [0], [1])
    with pytest.raises(ValueError, match="sum to 1"):
        GMM(np.array([0.3, 0.3]), gmm.means, gmm.covariances)


def three_gaussians(rng, n_each=200):
    """Samples of a known 3-component 2-D mixture, well apart."""
    centres = np.array([[0.0, 0.0], [6.0, 0.0], [0.0, 6.0]])
    return np.concatenate([rng.normal(c, 1.0, size=(n_each, 2)) for c in centres])


def test_free_parameters_of_a_full_covariance_gmm():
    # K = 2, d = 3: 1 weight, 6 means, 2 * 6 covariance entries
    assert n_free_parameters(2, 3) == 19
    assert n_free_parameters(1, 1) == 2


def test_bic_equals_scikit_learns_for_the_same_parameters():
    rng = np.random.default_rng(8)
    data = np.column_stack([three_gaussians(rng), rng.normal(size=(600, 3)) * [1e-2, 3.0, 1.0]])
    gmm = fit_gmm(data, 7, random_state=2)
    mixture = GaussianMixture(n_components=7, covariance_type="full")
    mixture.weights_, mixture.means_, mixture.covariances_ = (gmm.weights, gmm.means,
                                                              gmm.covariances)
    mixture.precisions_cholesky_ = np.linalg.inv(
        np.linalg.cholesky(gmm.covariances)).transpose(0, 2, 1)
    mixture.n_features_in_ = data.shape[1]
    assert bic(gmm, data) == pytest.approx(mixture.bic(data), rel=1e-8)


def test_bic_picks_the_three_components_of_a_three_component_mixture():
    data = three_gaussians(np.random.default_rng(9))
    assert 3 in BIC_N_COMPONENTS
    gmm, bics = fit_gmm_by_bic(data, BIC_N_COMPONENTS)
    assert gmm.n_components == 3 == min(bics, key=bics.get)
    again, _ = fit_gmm_by_bic(data, BIC_N_COMPONENTS)  # seeded: the same fit
    np.testing.assert_array_equal(gmm.means, again.means)
    with pytest.raises(ValueError, match="no candidate"):
        fit_gmm_by_bic(data[:2], (3, 5))


def test_fit_with_n_components_bic_keeps_the_lowest_bic_of_the_grid(monkeypatch):
    """On one short demo (40 samples): the candidates above 40 are skipped."""
    chosen = []

    def spy(*args, **kwargs):
        chosen.append(fit_gmm_by_bic(*args, **kwargs))
        return chosen[-1]

    monkeypatch.setattr(lopal.methods, "fit_gmm_by_bic", spy)
    rng = np.random.default_rng(10)
    t = np.linspace(0.0, 2.0 * np.pi, 40)
    demo = lopal.Demonstration(poses=np.column_stack([np.cos(t), np.sin(t)])
                               + rng.normal(scale=0.01, size=(40, 2)),
                               penalties=(np.abs(t - 3.0) < 0.5).astype(float), dt=0.02)
    model = lopal.fit([demo], "lp-gmr", n_components="bic", n_samples=40)
    (gmm, bics), = chosen
    assert sorted(bics) == [k for k in BIC_N_COMPONENTS if k <= 40]
    assert model.gmm is gmm and gmm.n_components == min(bics, key=bics.get)
    with pytest.raises(ValueError, match="'auto', 'bic' or a positive integer"):
        lopal.fit([demo], "lp-gmr", n_components="aic")
