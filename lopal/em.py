"""Batched EM for full-covariance Gaussian mixtures: all K components in each array call.

The algorithm is scikit-learn's :class:`~sklearn.mixture.GaussianMixture`
(``covariance_type="full"``, ``init_params="k-means++"``), step for step: the same
k-means++ seeding (scikit-learn's :func:`~sklearn.cluster.kmeans_plusplus`, drawn from
the same random state), the same one-hot initial responsibilities, E- and M-steps, the
``10 eps`` added to every component's weight, ``reg_covar`` added to every covariance's
diagonal, the lower bound (the mean log-likelihood before each M-step) and the stopping
rule ``|change| < tol``. What differs is the arithmetic: scikit-learn loops over the
components in Python at every step (a Cholesky factorisation, a triangular solve and two
matrix products per component), which with K = 95 is almost all of its time. Here the
Mahalanobis terms and the weighted second moments are two matrix products each over the
quadratic features ``x_i x_j`` of the data (computed once per fit), and the K Cholesky
factors come from one stacked call. ``tests/test_method_gmm.py`` checks every
iteration's lower bound and the final parameters against scikit-learn.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sklearn.cluster import kmeans_plusplus
from sklearn.utils import check_random_state

__all__ = ["EMResult", "em_full"]

_EPS = 10 * np.finfo(np.float64).eps  # scikit-learn's weight floor per component
_LOG_2PI = np.log(2.0 * np.pi)
_LOG_FLOOR = -700.0  # exp(-700) ~ 1e-304, still a normal float


class _Features:
    """The data's linear and quadratic features, shared by every step of a fit.

    ``quadratic[:, p]`` is ``x_i x_j`` for the p-th pair ``i <= j``; a symmetric matrix
    ``A`` enters as ``pack(A)`` (off-diagonal pairs doubled), so that
    ``quadratic @ pack(A) = x^T A x``.
    """

    def __init__(self, x: np.ndarray):
        self.x = x
        self.i, self.j = np.triu_indices(x.shape[1])
        self.quadratic = x[:, self.i] * x[:, self.j]                       # (N, P)
        self.double = np.where(self.i == self.j, 1.0, 2.0)

    def pack(self, matrices: np.ndarray) -> np.ndarray:
        """``(K, d, d)`` symmetric -> ``(P, K)`` for ``quadratic @ pack``."""
        return (matrices[:, self.i, self.j] * self.double).T

    def unpack(self, packed: np.ndarray) -> np.ndarray:
        """``(K, P)`` moments ``sum_n r_nk x_i x_j`` -> ``(K, d, d)`` symmetric."""
        d = self.x.shape[1]
        out = np.empty((packed.shape[0], d, d))
        out[:, self.i, self.j] = packed
        out[:, self.j, self.i] = packed
        return out


def _precision_cholesky(covariances: np.ndarray) -> np.ndarray:
    """``P_k = L_k^-T`` with ``L_k L_k^T = Sigma_k``, so ``Sigma_k^-1 = P_k P_k^T``.

    Raises
    ------
    ValueError
        If a covariance is not positive definite (scikit-learn's condition).
    """
    try:
        chol = np.linalg.cholesky(covariances)                            # (K, d, d)
    except np.linalg.LinAlgError as exc:
        raise ValueError(
            "EM: a component's covariance is not positive definite (singleton or "
            "collapsed samples); use fewer components or a larger reg_covar") from exc
    return np.tril(np.linalg.inv(chol)).transpose(0, 2, 1)


def _log_gaussian(features: _Features, means: np.ndarray,
                  prec_chol: np.ndarray) -> np.ndarray:
    """``log N(x_n | mu_k, Sigma_k)``, shape (N, K).

    ``(x - mu)^T L (x - mu) = x^T L x - 2 x^T L mu + mu^T L mu`` with ``L = P P^T``,
    the first two as matrix products over the features.
    """
    precision = prec_chol @ prec_chol.transpose(0, 2, 1)                  # (K, d, d)
    pm = np.einsum("kij,kj->ki", precision, means)                        # (K, d)
    mahalanobis = (features.quadratic @ features.pack(precision)
                   - 2.0 * (features.x @ pm.T) + np.einsum("ki,ki->k", means, pm))
    log_det = np.log(np.diagonal(prec_chol, axis1=1, axis2=2)).sum(axis=1)
    d = means.shape[1]
    return -0.5 * (d * _LOG_2PI + np.maximum(mahalanobis, 0.0)) + log_det


def _m_step(features: _Features, resp: np.ndarray, reg_covar: float):
    """Weights (unnormalised ``n_k``), means and covariances from responsibilities (N, K)."""
    nk = resp.sum(axis=0) + _EPS
    means = (resp.T @ features.x) / nk[:, None]
    second = features.unpack(resp.T @ features.quadratic) / nk[:, None, None]
    covariances = second - means[:, :, None] * means[:, None, :]
    d = means.shape[1]
    covariances[:, np.arange(d), np.arange(d)] += reg_covar
    return nk, means, covariances


def _e_step(features: _Features, log_weights, means, prec_chol):
    """Mean log-likelihood and responsibilities (N, K).

    One ``exp`` serves both the log-sum-exp and the responsibilities. Log-ratios below
    :data:`_LOG_FLOOR` are raised to it first: their ``exp`` would be subnormal (tens
    of times slower to compute) and, at under 1e-300 of the largest term, changes
    nothing of either result.
    """
    weighted = _log_gaussian(features, means, prec_chol) + log_weights
    top = weighted.max(axis=1, keepdims=True)
    ratio = np.exp(np.maximum(weighted - top, _LOG_FLOOR, out=weighted), out=weighted)
    total = ratio.sum(axis=1, keepdims=True)
    log_norm = top[:, 0] + np.log(total[:, 0])
    return float(log_norm.mean()), np.divide(ratio, total, out=ratio)


@dataclass(frozen=True)
class EMResult:
    """A fitted mixture and how EM got there.

    Attributes
    ----------
    weights : ndarray, shape (K,)
    means : ndarray, shape (K, d)
    covariances : ndarray, shape (K, d, d)
    lower_bounds : ndarray, shape (n_iter,)
        Mean log-likelihood of the data at each iteration of the kept restart (before
        its M-step), as scikit-learn's ``lower_bounds_``.
    converged : bool
    """

    weights: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    lower_bounds: np.ndarray
    converged: bool


def _initial_parameters(x, features, n_components, reg_covar, random_state):
    """k-means++ seeds as one-hot responsibilities, then one M-step (scikit-learn's)."""
    n = x.shape[0]
    _, indices = kmeans_plusplus(x, n_components, random_state=random_state)
    resp = np.zeros((n, n_components))
    resp[indices, np.arange(n_components)] = 1.0
    nk, means, covariances = _m_step(features, resp, reg_covar)
    return nk / n, means, covariances


def em_full(x, n_components: int, *, reg_covar: float = 1e-6, random_state=None,
            n_init: int = 1, max_iter: int = 100, tol: float = 1e-3) -> EMResult:
    """Fit a full-covariance Gaussian mixture to ``x`` by EM.

    Parameters
    ----------
    x : ndarray, shape (N, d)
        Finite data, ``N >= n_components`` (checked by the caller,
        :func:`lopal.gmm.fit_gmm`).
    n_components : int
        K.
    reg_covar : float
        Added to the diagonal of every covariance at every M-step.
    random_state : None, int or numpy RandomState
        Seed of the k-means++ seeding, drawn from as scikit-learn does (one state for
        all restarts).
    n_init : int
        Restarts; the one with the highest final lower bound is kept (the first on ties).
    max_iter, tol
        At most ``max_iter`` iterations; stop once the lower bound changes by less than
        ``tol``.

    Returns
    -------
    EMResult
    """
    x = np.asarray(x, dtype=np.float64)
    # the moments are taken about the data's mean (EM is shift-invariant): less
    # cancellation in x x^T - mu mu^T; k-means++ seeds on x itself, as scikit-learn's
    center = x.mean(axis=0)
    features = _Features(x - center)
    rng = check_random_state(random_state)
    best = None
    for _ in range(n_init):
        weights, means, covariances = _initial_parameters(x, features, n_components,
                                                          reg_covar, rng)  # about center
        prec_chol = _precision_cholesky(covariances)
        lower_bound, bounds, converged = -np.inf, [], False
        for _ in range(max_iter):
            previous = lower_bound
            lower_bound, resp = _e_step(features, np.log(weights), means, prec_chol)
            nk, means, covariances = _m_step(features, resp, reg_covar)
            weights = nk / nk.sum()
            prec_chol = _precision_cholesky(covariances)
            bounds.append(lower_bound)
            if abs(lower_bound - previous) < tol:
                converged = True
                break
        if best is None or lower_bound > best.lower_bounds[-1]:
            best = EMResult(weights, means + center, covariances, np.array(bounds),
                            converged)
    return best
