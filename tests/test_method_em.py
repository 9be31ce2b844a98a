"""The batched EM (lopal.em) against scikit-learn's GaussianMixture, its reference."""

import warnings

import numpy as np
import pytest
from sklearn.cluster import kmeans_plusplus
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture

import lopal_envs
from lopal.alignment import align_demonstrations
from lopal.em import em_full, kmeans_plusplus_indices
from lopal.gmm import fit_gmm


def _sklearn(z, k, **kwargs):
    mixture = GaussianMixture(k, covariance_type="full", init_params="k-means++", **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return mixture.fit(z)


def _car_lp_data(n_demos=4):
    """``[phase, l, x, y]`` of shipped car demos, standardized: what LP-GMR fits."""
    demos = lopal_envs.default_demos("lopal/CarTrack-v0")[:n_demos]
    aligned = align_demonstrations(demos, 200, q=3, rotation_length=1.0)
    n, s, _ = aligned.poses.shape
    phase = np.broadcast_to(aligned.phase, (n, s))[..., None]
    data = np.concatenate([phase, aligned.performance[..., None], aligned.poses], axis=-1)
    data = data.reshape(n * s, -1)
    return (data - data.mean(0)) / data.std(0)


def _paused(rng):
    """Three clusters, one with a run of identical samples (a pause)."""
    blobs = [rng.normal(c, 0.3, size=(60, 3)) for c in ((0, 0, 0), (3, 0, 1), (0, 4, -2))]
    return np.vstack([*blobs, np.tile([[1.0, 1.0, 1.0]], (25, 1))])


@pytest.mark.parametrize("case", ["car", "paused"])
@pytest.mark.parametrize("n_init", [1, 2])
def test_every_iteration_and_the_result_equal_scikit_learn(case, n_init):
    z = _car_lp_data() if case == "car" else _paused(np.random.default_rng(0))
    k = 40 if case == "car" else 6
    kwargs = dict(reg_covar=1e-4, n_init=n_init, max_iter=200, tol=1e-3)
    ours = em_full(z, k, random_state=3, **kwargs)
    ref = _sklearn(z, k, random_state=3, **kwargs)
    bounds = np.array(ref.lower_bounds_)
    assert ours.lower_bounds.shape == bounds.shape and len(bounds) > 3
    np.testing.assert_allclose(ours.lower_bounds, bounds, rtol=1e-8)
    assert ours.converged == ref.converged_
    np.testing.assert_allclose(ours.weights, ref.weights_, rtol=0, atol=1e-6)
    np.testing.assert_allclose(ours.means, ref.means_, rtol=0, atol=1e-6)
    np.testing.assert_allclose(ours.covariances, ref.covariances_, rtol=0, atol=1e-6)


@pytest.mark.parametrize("case, k, seed", [("car", 95, 0), ("car", 12, 7), ("paused", 6, 1),
                                           ("paused", 40, 2)])
def test_kmeans_plusplus_seeds_are_scikit_learns(case, k, seed):
    z = _car_lp_data(15) if case == "car" else _paused(np.random.default_rng(seed))
    ours_rng, ref_rng = np.random.RandomState(seed), np.random.RandomState(seed)
    ours = kmeans_plusplus_indices(z, k, ours_rng)
    _, ref = kmeans_plusplus(z, k, random_state=ref_rng)
    np.testing.assert_array_equal(ours, ref)
    assert len(set(ours.tolist())) == k or case == "paused"
    # the same draws consumed: the next number either state gives is the same
    assert ours_rng.uniform() == ref_rng.uniform()


def test_a_capped_run_stops_where_scikit_learn_does():
    z = _car_lp_data(2)
    ours = em_full(z, 20, reg_covar=1e-4, random_state=0, max_iter=3, tol=1e-3)
    ref = _sklearn(z, 20, reg_covar=1e-4, random_state=0, max_iter=3, tol=1e-3)
    assert len(ours.lower_bounds) == 3 and not ours.converged and not ref.converged_
    np.testing.assert_allclose(ours.means, ref.means_, atol=1e-9)


def test_one_component_is_the_sample_mean_and_covariance_plus_reg():
    x = np.array([[0.0, 1.0], [2.0, 1.0], [1.0, 4.0], [1.0, 2.0]])
    fit = em_full(x, 1, reg_covar=0.5, random_state=0)
    np.testing.assert_allclose(fit.means, [[1.0, 2.0]])
    # population covariance by hand: var x = 0.5, var y = 1.5, cov = 0
    np.testing.assert_allclose(fit.covariances, [[[1.0, 0.0], [0.0, 2.0]]])
    np.testing.assert_allclose(fit.weights, [1.0])
    # log-likelihood of that Gaussian, mean over the 4 points, by hand
    inv = np.diag([1 / 1.0, 1 / 2.0])
    d = x - [1.0, 2.0]
    ll = -0.5 * (2 * np.log(2 * np.pi) + np.log(2.0) + np.einsum("ni,ij,nj->n", d, inv, d))
    assert fit.lower_bounds[-1] == pytest.approx(ll.mean(), rel=1e-12)


def test_fit_gmm_engines_agree_in_data_units():
    rng = np.random.default_rng(1)
    data = _paused(rng) * [10.0, 0.01, 1.0] + [100.0, 0.0, -5.0]
    a = fit_gmm(data, 5, random_state=2)
    b = fit_gmm(data, 5, random_state=2, em="sklearn")
    np.testing.assert_allclose(a.means, b.means, rtol=1e-6)
    np.testing.assert_allclose(a.covariances, b.covariances, rtol=1e-6, atol=1e-12)
    with pytest.raises(ValueError, match="em must be one of"):
        fit_gmm(data, 5, em="fast")


@pytest.fixture
def em_calls(monkeypatch):
    """The K of every EM that runs (fit_gmm's batched engine), in call order."""
    import lopal.gmm

    calls = []
    real = lopal.gmm.em_full
    monkeypatch.setattr(lopal.gmm, "em_full",
                        lambda *a, **k: calls.append(a[1]) or real(*a, **k))
    return calls


def test_shared_fits_fit_each_distinct_input_once(em_calls):
    import lopal
    from lopal.gmm import shared_fits
    from lopal.methods import METHODS

    demos = lopal_envs.default_demos("lopal/CarTrack-v0")[:2]
    with shared_fits() as fits:
        models = {m: lopal.fit(demos, m, n_components=10) for m in METHODS}
    # gmr and p-gmr fit [phase, pose] (p-gmr without the penalised samples); lp-gmr and
    # lp-gmr+i the same [phase, l, pose]
    assert len(em_calls) == 3 and len(fits) == 3
    assert models["lp-gmr"].gmm is models["lp-gmr+i"].gmm
    alone = lopal.fit(demos, "lp-gmr+i", n_components=10)  # outside the block: fitted anew
    assert len(em_calls) == 4
    np.testing.assert_array_equal(alone.reference(200).poses,
                                  models["lp-gmr+i"].reference(200).poses)
    with shared_fits():
        lopal.fit(demos, "gmr", n_components=10, random_state=np.random.RandomState(0))
        lopal.fit(demos, "gmr", n_components=10, random_state=np.random.RandomState(0))
    assert len(em_calls) == 6  # a RandomState's draws depend on its past: never shared


def test_fit_cache_keeps_the_most_recently_used_fits():
    from lopal.gmm import FitCache

    cache = FitCache(maxsize=2)
    cache["a"], cache["b"] = 1, 2
    assert cache["a"] == 1  # a used last: b is the oldest
    cache["c"] = 3
    assert list(cache) == ["a", "c"]
    with pytest.raises(ValueError, match="maxsize must be a positive integer"):
        FitCache(0)


def test_a_worker_reuses_the_fits_of_its_earlier_units(em_calls):
    from lopal_envs.experiments.lfd import EvaluationConfig, LfDStudy, session_order

    demos = lopal_envs.default_demos("lopal/CarTrack-v0")[:3]
    config = EvaluationConfig(methods=("gmr", "lp-gmr", "lp-gmr+i"), sessions=4, max_demos=1,
                              rollout=False, ref_points=100,
                              method_params={m: {"n_components": 8}
                                             for m in ("gmr", "lp-gmr", "lp-gmr+i")})
    study = LfDStudy(config, demos)
    firsts = [int(session_order(3, config.seed, s)[0]) for s in range(4)]
    assert len(set(firsts)) < 4  # 4 sessions from 3 demos: some start with the same one
    units = study.plan()

    def run(unit_list):
        context = study.open()
        try:
            return [r for u in unit_list for r in study.run(u.spec, frozenset(u.keys),
                                                            context).rows]
        finally:
            study.close(context)

    rows = run(units)
    # gmr fits [phase, pose], lp-gmr and lp-gmr+i share one [phase, l, pose] fit: two per
    # distinct first demo, none for a session that repeats an earlier one's
    assert len(em_calls) == 2 * len(set(firsts))
    alone = [r for u in units for r in run([u])]  # a fresh worker each
    assert len(em_calls) == 2 * len(set(firsts)) + 2 * 4
    for shared, fresh in zip(rows, alone, strict=True):
        for column in ("ref_penalty_fraction", "ref_path_length", "train_demos"):
            assert shared[column] == fresh[column]
