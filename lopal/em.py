"""Batched EM for full-covariance Gaussian mixtures: all K components in each array call.

The algorithm is scikit-learn's :class:`~sklearn.mixture.GaussianMixture`
(``covariance_type="full"``, ``init_params="k-means++"``), step for step: the same
greedy k-means++ seeding as scikit-learn's :func:`~sklearn.cluster.kmeans_plusplus`
(:func:`kmeans_plusplus_indices`: the same draws from the same random state, the same
seeds), the same one-hot initial responsibilities, E- and M-steps, the
``10 eps`` added to every component's weight, ``reg_covar`` added to every covariance's
diagonal, the lower bound (the mean log-likelihood before each M-step) and the stopping
rule ``|change| < tol``. What differs is the arithmetic: scikit-learn loops over the
components in Python at every step (a Cholesky factorisation, a triangular solve and two
matrix products per component), which with K = 95 is almost all of its time. Here a
Gaussian's log-density is linear in the features ``[x_i x_j, x_i, 1]`` of a sample
(computed once per fit), so the E-step's weighted log-densities of all samples under all
components are one matrix product, and so are the M-step's moments; the K Cholesky
factors come from one stacked call. ``tests/test_method_em.py`` checks every
iteration's lower bound and the final parameters against scikit-learn, and the seeds
against scikit-learn's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["EMResult", "GaussianFeatures", "em_full", "kmeans_plusplus_indices",
           "normalize_rows", "precision_cholesky"]

_EPS = 10 * np.finfo(np.float64).eps  # scikit-learn's weight floor per component
_LOG_2PI = np.log(2.0 * np.pi)
_LOG_FLOOR = -700.0  # exp(-700) ~ 1e-304, still a normal float


class GaussianFeatures:
    """The quadratic, linear and constant features of points, shared by every step of a
    fit (and by every GMR query of :func:`lopal.gmm.condition`).

    ``table = [x_i x_j (i <= j), x, 1]``, shape (N, P + d + 1). A Gaussian's log-density
    is linear in these features, so one matrix product ``table @ coefficients`` gives the
    weighted log-densities of every sample under every component (E-step), and one
    ``resp.T @ table`` every component's zeroth, first and second moments (M-step).
    """

    def __init__(self, x: np.ndarray):
        n, d = x.shape
        self.d = d
        self.i, self.j = np.triu_indices(d)
        self.table = np.concatenate([x[:, self.i] * x[:, self.j], x, np.ones((n, 1))],
                                    axis=1)
        # x^T A x = sum over i <= j of (2 - [i == j]) A_ij x_i x_j for a symmetric A
        self.double = np.where(self.i == self.j, 1.0, 2.0)

    def log_density_coefficients(self, log_weights, means, prec_chol) -> np.ndarray:
        """``(P + d + 1, K)`` with ``table @ c = log pi_k + log N(x | mu_k, Sigma_k)``.

        ``-0.5 (x - mu)^T L (x - mu) = -0.5 x^T L x + x^T L mu - 0.5 mu^T L mu`` with
        ``L = P P^T``, and ``log det P_k`` from the factor's diagonal.
        """
        precision = prec_chol @ prec_chol.transpose(0, 2, 1)              # (K, d, d)
        pm = np.einsum("kij,kj->ki", precision, means)                    # (K, d)
        log_det = np.log(np.diagonal(prec_chol, axis1=1, axis2=2)).sum(axis=1)
        constant = (log_weights + log_det
                    - 0.5 * (self.d * _LOG_2PI + np.einsum("ki,ki->k", means, pm)))
        return np.concatenate([-0.5 * (precision[:, self.i, self.j] * self.double).T,
                               pm.T, constant[None, :]], axis=0)

    def moments(self, resp: np.ndarray, row_scale: np.ndarray | None = None):
        """``n_k`` (K,), means (K, d) and second moments about 0 (K, d, d) of ``resp``.

        ``row_scale`` (N,), if given, multiplies every row of ``resp`` first (applied to
        the (N, P + d + 1) table, which is narrower than ``resp`` when K is large).
        """
        table = self.table if row_scale is None else self.table * row_scale[:, None]
        packed = resp.T @ table                                           # (K, P + d + 1)
        p = self.i.size
        nk = packed[:, -1] + _EPS
        means = packed[:, p:p + self.d] / nk[:, None]
        second = np.empty((resp.shape[1], self.d, self.d))
        second[:, self.i, self.j] = packed[:, :p]
        second[:, self.j, self.i] = packed[:, :p]
        return nk, means, second / nk[:, None, None]


def precision_cholesky(covariances: np.ndarray) -> np.ndarray:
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


def _m_step(features: GaussianFeatures, resp: np.ndarray, reg_covar: float,
            row_scale: np.ndarray | None = None):
    """Weights (unnormalised ``n_k``), means and covariances from responsibilities
    ``resp * row_scale[:, None]`` (N, K)."""
    nk, means, second = features.moments(resp, row_scale)
    covariances = second - means[:, :, None] * means[:, None, :]
    d = means.shape[1]
    covariances[:, np.arange(d), np.arange(d)] += reg_covar
    return nk, means, covariances


def exp_rows(weighted: np.ndarray):
    """Log-sum-exp and unnormalised exponentials of each row, overwriting ``weighted``.

    One ``exp`` serves both. Log-ratios to a row's largest entry below
    :data:`_LOG_FLOOR` are raised to it first: their ``exp`` would be subnormal (tens of
    times slower to compute) and, at under 1e-300 of the largest term, changes nothing
    of either result.

    Parameters
    ----------
    weighted : ndarray, shape (N, K)
        Finite log-weights, e.g. ``log pi_k + log N(x_n | k)``.

    Returns
    -------
    log_norm : ndarray, shape (N,)
        ``log sum_k exp(weighted[n, k])``.
    ratio : ndarray, shape (N, K)
        ``exp(weighted - max_k weighted)``, in ``weighted``'s memory.
    total : ndarray, shape (N,)
        Row sums of ``ratio``: ``ratio / total[:, None]`` are the normalised rows.
    """
    top = weighted.max(axis=1, keepdims=True)
    weighted -= top
    ratio = np.exp(np.maximum(weighted, _LOG_FLOOR, out=weighted), out=weighted)
    total = ratio.sum(axis=1)
    return top[:, 0] + np.log(total), ratio, total


def normalize_rows(weighted: np.ndarray):
    """Log-sum-exp and normalised exponentials of each row, overwriting ``weighted``
    (:func:`exp_rows`, then every row divided by its sum).

    Parameters
    ----------
    weighted : ndarray, shape (N, K)
        Finite log-weights, e.g. ``log pi_k + log N(x_n | k)``.

    Returns
    -------
    log_norm : ndarray, shape (N,)
        ``log sum_k exp(weighted[n, k])``.
    ratio : ndarray, shape (N, K)
        ``exp(weighted - log_norm)`` (rows sum to 1), in ``weighted``'s memory.
    """
    log_norm, ratio, total = exp_rows(weighted)
    return log_norm, np.divide(ratio, total[:, None], out=ratio)


def _e_step(features: GaussianFeatures, log_weights, means, prec_chol):
    """Mean log-likelihood, unnormalised responsibilities (N, K) and the factor (N,) that
    normalises their rows (the M-step applies it to the narrower feature table)."""
    log_norm, ratio, total = exp_rows(
        features.table @ features.log_density_coefficients(log_weights, means, prec_chol))
    return float(log_norm.mean()), ratio, 1.0 / total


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


def kmeans_plusplus_indices(x: np.ndarray, n_clusters: int, random_state) -> np.ndarray:
    """Greedy k-means++ seeds: the indices scikit-learn's
    :func:`~sklearn.cluster.kmeans_plusplus` returns for the same random state.

    The first seed is drawn uniformly; each next one is the best of ``2 + int(log K)``
    candidates drawn with probability proportional to the squared distance to the
    nearest seed so far, "best" meaning the lowest sum of squared distances after
    adding it (Arthur and Vassilvitskii's greedy variant, as scikit-learn implements
    it, drawing from ``random_state`` in the same order). Written out because
    scikit-learn's input checks at each of the K steps cost three times the arithmetic
    at K = 95; ``tests/test_method_em.py`` checks the indices against it.

    Parameters
    ----------
    x : ndarray, shape (N, d)
    n_clusters : int
        K <= N.
    random_state : numpy RandomState

    Returns
    -------
    ndarray of int, shape (K,)
    """
    n = x.shape[0]
    n_trials = 2 + int(np.log(n_clusters))
    squared_norms = np.einsum("nd,nd->n", x, x)[:, None]
    ones = np.ones_like(squared_norms)
    # |a - b|^2 = |a|^2 - 2 a.b + |b|^2 = [a, |a|^2, 1] . [-2 b, 1, |b|^2]: one product
    left = np.hstack([x, squared_norms, ones])
    right_t = np.hstack([-2.0 * x, ones, squared_norms]).T.copy()

    def squared_distances(rows):  # (len(rows), N), at least 0
        return np.maximum(left[rows] @ right_t, 0.0)

    indices = np.empty(n_clusters, dtype=int)
    indices[0] = random_state.choice(n, p=np.ones(n) / n)
    closest = squared_distances(indices[:1])[0]                            # (N,)
    potential = closest.sum()
    for c in range(1, n_clusters):
        draws = random_state.uniform(size=n_trials) * potential
        candidates = np.minimum(np.searchsorted(np.cumsum(closest), draws), n - 1)
        distances = squared_distances(candidates)                         # (trials, N)
        np.minimum(closest, distances, out=distances)
        potentials = distances.sum(axis=1)
        best = int(np.argmin(potentials))
        potential, closest, indices[c] = potentials[best], distances[best], candidates[best]
    return indices


def random_state_of(seed) -> np.random.RandomState:
    """The random state a seed names, as scikit-learn reads ``random_state``: None the
    global numpy state, an int a new ``RandomState(seed)``, a ``RandomState`` itself."""
    if seed is None:
        return np.random.mtrand._rand
    if isinstance(seed, np.random.RandomState):
        return seed
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
        return np.random.RandomState(seed)
    raise ValueError(f"random_state must be None, an int or a numpy RandomState, got "
                     f"{seed!r}")


def _initial_parameters(x, features, n_components, reg_covar, random_state):
    """k-means++ seeds as one-hot responsibilities, then one M-step (scikit-learn's)."""
    n = x.shape[0]
    indices = kmeans_plusplus_indices(x, n_components, random_state)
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
    features = GaussianFeatures(x - center)
    rng = random_state_of(random_state)
    best = None
    for _ in range(n_init):
        weights, means, covariances = _initial_parameters(x, features, n_components,
                                                          reg_covar, rng)  # about center
        prec_chol = precision_cholesky(covariances)
        lower_bound, bounds, converged = -np.inf, [], False
        for _ in range(max_iter):
            previous = lower_bound
            lower_bound, ratio, row_scale = _e_step(features, np.log(weights), means,
                                                    prec_chol)
            nk, means, covariances = _m_step(features, ratio, reg_covar, row_scale)
            weights = nk / nk.sum()
            prec_chol = precision_cholesky(covariances)
            bounds.append(lower_bound)
            if abs(lower_bound - previous) < tol:
                converged = True
                break
        if best is None or lower_bound > best.lower_bounds[-1]:
            best = EMResult(weights, means + center, covariances, np.array(bounds),
                            converged)
    return best
