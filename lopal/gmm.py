"""Gaussian mixture models: EM fitting and Gaussian mixture regression.

EM is :func:`lopal.em.em_full`, scikit-learn's :class:`~sklearn.mixture.GaussianMixture`
algorithm batched over the components (``em="sklearn"`` runs scikit-learn itself, the
reference the tests hold it to); it runs on the data with the dimensions chosen by
``standardize`` z-scored (``reg_covar`` is then relative to each standardized
dimension's spread, and in data units for the others) and the result is mapped back to
data units; :func:`fit_gmm_by_bic` chooses K among candidates by the Bayesian
information criterion (:func:`bic`). GMR (Sec. II-B) is written here, vectorized
over all queries and components: the ``gmr`` package's batched ``predict`` returns no
conditional covariance, which eq. 2 needs, and its per-query ``condition`` is far slower
than one batched evaluation (the factor: ``benchmarks/bench_methods.py``, docs/method.md).
"""

from __future__ import annotations

import collections
import contextlib
import contextvars
import hashlib
import warnings
from dataclasses import dataclass
from typing import Iterator, Sequence

import numpy as np

from lopal.em import GaussianFeatures, em_full, exp_rows, normalize_rows, precision_cholesky

__all__ = ["EM_ENGINES", "GMM", "FitCache", "bic", "condition", "fit_gmm", "fit_gmm_by_bic",
           "log_likelihood", "n_free_parameters", "shared_fits"]

#: ``em=`` of :func:`fit_gmm`: the batched EM (:mod:`lopal.em`) or scikit-learn's.
EM_ENGINES = ("batched", "sklearn")

# log of a zero weight, as a finite number: its component never wins, and the features'
# matrix product stays free of inf - inf
_LOG_ZERO_WEIGHT = -1e300

# A dimension whose spread is below this (relative to its magnitude) is treated as
# constant: it is centred but not scaled, and reg_covar alone keeps its variance positive.
_CONSTANT_RTOL = 1e-12


@dataclass(frozen=True)
class GMM:
    """A Gaussian mixture in data units.

    Parameters
    ----------
    weights : ndarray, shape (K,)
        Mixing weights (priors ``pi_k``), summing to 1.
    means : ndarray, shape (K, D)
    covariances : ndarray, shape (K, D, D)
        Full, symmetric positive-definite covariances.
    """

    weights: np.ndarray
    means: np.ndarray
    covariances: np.ndarray

    def __post_init__(self):
        weights = np.asarray(self.weights, dtype=np.float64)
        means = np.asarray(self.means, dtype=np.float64)
        covariances = np.asarray(self.covariances, dtype=np.float64)
        if weights.ndim != 1 or weights.shape[0] == 0:
            raise ValueError(f"GMM: weights must have shape (K,), got {weights.shape}")
        k = weights.shape[0]
        if means.ndim != 2 or means.shape[0] != k:
            raise ValueError(f"GMM: means must have shape ({k}, D), got {means.shape}")
        d = means.shape[1]
        if covariances.shape != (k, d, d):
            raise ValueError(
                f"GMM: covariances must have shape ({k}, {d}, {d}), got {covariances.shape}"
            )
        for name, arr in (("weights", weights), ("means", means), ("covariances", covariances)):
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"GMM: {name} contain NaN or inf")
        if np.any(weights < 0) or not np.isclose(weights.sum(), 1.0, atol=1e-6):
            raise ValueError("GMM: weights must be non-negative and sum to 1")
        object.__setattr__(self, "weights", weights)
        object.__setattr__(self, "means", means)
        object.__setattr__(self, "covariances", covariances)

    @property
    def n_components(self) -> int:
        return int(self.weights.shape[0])

    @property
    def n_dims(self) -> int:
        return int(self.means.shape[1])


#: The fits of the innermost :func:`shared_fits` block (None outside any).
_SHARED: contextvars.ContextVar = contextvars.ContextVar("lopal_shared_fits", default=None)


class FitCache(collections.OrderedDict):
    """Fits kept across :func:`shared_fits` blocks: the ``maxsize`` most recently used.

    A worker of a study passes one to every unit's block, so a unit that fits the same
    data as an earlier one (a protocol's sessions may draw the same ordered subset)
    reuses that GMM. The bound keeps a long run's memory flat (a K = 95 fit of 4-D
    samples is about 20 KB).

    Parameters
    ----------
    maxsize : int
        Fits kept, at least 1 (default 512).
    """

    def __init__(self, maxsize: int = 512):
        super().__init__()
        if int(maxsize) != maxsize or maxsize < 1:
            raise ValueError(f"FitCache: maxsize must be a positive integer, got {maxsize!r}")
        self.maxsize = int(maxsize)

    def __getitem__(self, key):
        value = super().__getitem__(key)
        self.move_to_end(key)
        return value

    def __setitem__(self, key, value):
        super().__setitem__(key, value)
        self.move_to_end(key)
        if len(self) > self.maxsize:
            self.popitem(last=False)


@contextlib.contextmanager
def shared_fits(fits: dict | None = None) -> Iterator[dict]:
    """Within the block, :func:`fit_gmm` fits each distinct input once.

    A fit is a pure function of its data and arguments, so a second call with the same
    content (LP-GMR and LP-GMR+I encode the same ``[phase, l, pose]`` samples; a
    protocol may refit an identical subset) returns the first call's GMM. The key is a
    SHA-256 of the data's bytes and shape and the arguments; an integer
    ``random_state`` is part of it, any other (a RandomState, whose draws depend on its
    history) bypasses the cache. Blocks nest; each has its own fits.

    Parameters
    ----------
    fits : dict or FitCache, optional
        Where the block keeps its fits, and finds earlier blocks' (a :class:`FitCache`
        carried across a worker's units); default a new dict, gone with the block.

    Yields
    ------
    dict
        The block's fits by key (for inspection).
    """
    fits = {} if fits is None else fits
    token = _SHARED.set(fits)
    try:
        yield fits
    finally:
        _SHARED.reset(token)


def _fit_key(data: np.ndarray, arguments: dict) -> str | None:
    if not isinstance(arguments["random_state"], (int, np.integer)):
        return None
    arguments = {**arguments, "random_state": int(arguments["random_state"])}
    digest = hashlib.sha256(np.ascontiguousarray(data).tobytes())
    digest.update(repr((data.shape, sorted(arguments.items()))).encode())
    return digest.hexdigest()


def fit_gmm(data, n_components: int, *, reg_covar: float = 1e-4, random_state=0,
            n_init: int = 1, standardize=True, max_iter: int = 200,
            tol: float = 1e-3, em: str = "batched") -> GMM:
    """Fit a full-covariance GMM by EM (k-means++ initialisation).

    Parameters
    ----------
    data : array_like, shape (N, D)
    n_components : int
        K, at least 1 and at most N (more components than samples is an error, not
        silently reduced: the caller chooses K).
    reg_covar : float
        Added to the diagonal of every covariance at each M-step, in the units EM sees:
        for a standardized dimension a variance floor of ``reg_covar`` times that
        dimension's variance, for an unstandardized one ``reg_covar`` in data units
        squared (a standard deviation of ``sqrt(reg_covar)``: 0.01 for 1e-4, 1 % of a
        dimension in [0, 1] such as the phase or ``l``).
    random_state : int or numpy RandomState
        Seed of the k-means++ initialisation; the same seed gives the same GMM.
    n_init : int
        EM restarts; the best lower bound is kept.
    standardize : bool or sequence of {True, False, "range"}, length D
        What EM is run on, per dimension (one value: every dimension): True
        ``(x - mean) / std``, "range" ``(x - min) / (max - min)`` (in [0, 1]), False the
        data as given; the result is mapped back. Constant dimensions are centred only.
    max_iter, tol : int, float
        EM stopping criteria (scikit-learn's).
    em : {"batched", "sklearn"}
        :func:`lopal.em.em_full` (all components per array call), or scikit-learn's
        :class:`~sklearn.mixture.GaussianMixture` (a Python loop over the components);
        the same algorithm, the same seeding, results equal to rounding.

    Returns
    -------
    GMM
        In the units of ``data``.

    Raises
    ------
    ValueError
        If ``data`` is not 2-D, is empty, contains NaN/inf, or has fewer samples than
        ``n_components``; or if a parameter is out of range.
    """
    data = np.asarray(data, dtype=np.float64)
    if data.ndim != 2:
        raise ValueError(f"fit_gmm: data must have shape (N, D), got {data.shape}")
    n, d = data.shape
    if n == 0 or d == 0:
        raise ValueError(f"fit_gmm: data is empty (shape {data.shape})")
    if not np.all(np.isfinite(data)):
        row = int(np.argwhere(~np.isfinite(data))[0][0])
        raise ValueError(f"fit_gmm: data contains NaN or inf (first in row {row})")
    if int(n_components) != n_components or n_components < 1:
        raise ValueError(f"fit_gmm: n_components must be a positive integer, got {n_components}")
    n_components = int(n_components)
    if n_components > n:
        raise ValueError(
            f"fit_gmm: n_components={n_components} exceeds the number of samples ({n})"
        )
    if not (np.isfinite(reg_covar) and reg_covar > 0):
        raise ValueError(f"fit_gmm: reg_covar must be positive, got {reg_covar}")
    if em not in EM_ENGINES:
        raise ValueError(f"fit_gmm: em must be one of {EM_ENGINES}, got {em!r}")
    if int(max_iter) != max_iter or max_iter < 1:
        raise ValueError(f"fit_gmm: max_iter must be a positive integer, got {max_iter}")
    standardize = _standardized_dims(standardize, d)
    fits = _SHARED.get()
    key = None if fits is None else _fit_key(data, dict(
        n_components=n_components, reg_covar=float(reg_covar), random_state=random_state,
        n_init=int(n_init), standardize=tuple(standardize.tolist()), max_iter=int(max_iter),
        tol=float(tol), em=em))
    if key is not None and key in fits:
        return fits[key]
    gmm = _fit(data, n_components, reg_covar=reg_covar, random_state=random_state,
               n_init=n_init, standardize=standardize, max_iter=int(max_iter), tol=tol,
               em=em)
    if key is not None:
        fits[key] = gmm
    return gmm


def _standardized_dims(standardize, d: int) -> np.ndarray:
    """``standardize`` of :func:`fit_gmm` as one of "z", "range", "none" per dimension."""
    if isinstance(standardize, (bool, np.bool_)):
        return np.full(d, "z" if standardize else "none")
    choices = list(standardize) if not isinstance(standardize, str) else None
    codes = {True: "z", False: "none", "range": "range"}
    if choices is None or len(choices) != d or not all(
            isinstance(c, (bool, np.bool_, str)) and c in codes for c in choices):
        raise ValueError(f"fit_gmm: standardize must be a bool or {d} values of True, False "
                         f"or 'range' (one per dimension), got {standardize!r}")
    return np.array([codes[c if isinstance(c, str) else bool(c)] for c in choices])


def _fit(data, n_components, *, reg_covar, random_state, n_init, standardize, max_iter,
         tol, em) -> GMM:
    z, to_range = standardize == "z", standardize == "range"
    mean, low = data.mean(axis=0), data.min(axis=0)
    center = np.where(z, mean, np.where(to_range, low, 0.0))
    spread = np.where(z, data.std(axis=0), np.ptp(data, axis=0))
    varying = (z | to_range) & (spread > _CONSTANT_RTOL * np.maximum(np.abs(center), 1.0))
    scale = np.where(varying, spread, 1.0)
    z = (data - center) / scale

    if em == "batched":
        fit = em_full(z, n_components, reg_covar=reg_covar, random_state=random_state,
                      n_init=n_init, max_iter=max_iter, tol=tol)
        weights, means, covariances = fit.weights, fit.means, fit.covariances
    else:  # imported here: scikit-learn takes a second to import, the batched EM needs none
        from sklearn.exceptions import ConvergenceWarning
        from sklearn.mixture import GaussianMixture

        mixture = GaussianMixture(
            n_components=n_components, covariance_type="full", init_params="k-means++",
            reg_covar=reg_covar, random_state=random_state, n_init=n_init,
            max_iter=max_iter, tol=tol,
        )
        with warnings.catch_warnings():
            # Duplicate points (pauses) make k-means report fewer distinct clusters than
            # K; EM still returns a valid mixture, so that note is noise to the caller.
            warnings.filterwarnings("ignore", category=ConvergenceWarning)
            mixture.fit(z)
        weights, means, covariances = (mixture.weights_, mixture.means_,
                                       mixture.covariances_)

    return GMM(weights=weights / weights.sum(), means=means * scale + center,
               covariances=covariances * scale[None, :, None] * scale[None, None, :])


def n_free_parameters(n_components: int, n_dims: int) -> int:
    """Free parameters of a full-covariance GMM: ``K - 1`` weights (they sum to 1),
    ``K d`` means and ``K d (d + 1) / 2`` covariance entries (symmetric)."""
    k, d = int(n_components), int(n_dims)
    return k - 1 + k * d + k * d * (d + 1) // 2


def log_likelihood(gmm: GMM, data) -> float:
    """``sum_n log sum_k pi_k N(x_n | mu_k, Sigma_k)``.

    Parameters
    ----------
    gmm : GMM
    data : array_like, shape (N, D)

    Returns
    -------
    float
    """
    x = np.asarray(data, dtype=np.float64)
    # the E-step's weighted log-densities (lopal.em), about the data's mean
    origin = x.mean(axis=0)
    features = GaussianFeatures(x - origin)
    with np.errstate(divide="ignore"):  # a zero weight: a component that never wins
        log_weights = np.maximum(np.log(gmm.weights), _LOG_ZERO_WEIGHT)
    log_norm, _, _ = exp_rows(features.table @ features.log_density_coefficients(
        log_weights, gmm.means - origin, precision_cholesky(gmm.covariances)))
    return float(log_norm.sum())


def bic(gmm: GMM, data) -> float:
    """Bayesian information criterion of ``gmm`` on ``data`` (lower is better):
    ``-2 log L + p log N``, ``p`` from :func:`n_free_parameters`.

    Parameters
    ----------
    gmm : GMM
    data : array_like, shape (N, D)

    Returns
    -------
    float
        As scikit-learn's ``GaussianMixture.bic`` for the same parameters.
    """
    n = np.asarray(data).shape[0]
    return float(-2.0 * log_likelihood(gmm, data)
                 + n_free_parameters(gmm.n_components, gmm.n_dims) * np.log(n))


def fit_gmm_by_bic(data, candidates, **fit_kwargs) -> tuple[GMM, dict]:
    """Fit a GMM for every candidate K (:func:`fit_gmm`) and keep the one of lowest BIC.

    The BIC is taken in the units of ``data``; standardizing rescales every candidate's
    likelihood by the same Jacobian, so the choice is the same in EM's units.

    Parameters
    ----------
    data : array_like, shape (N, D)
    candidates : sequence of int
        Candidate K; those above N are skipped (at least one must remain).
    **fit_kwargs
        Passed to :func:`fit_gmm` (``reg_covar``, ``random_state``, ``standardize``,
        ``em``, ...): every candidate is fitted alike, so the choice is deterministic.

    Returns
    -------
    gmm : GMM
        The fit of lowest BIC (the smallest K on ties).
    bics : dict
        ``{K: BIC}`` of every candidate fitted.

    Raises
    ------
    ValueError
        If no candidate is at most N (or :func:`fit_gmm` refuses the data).
    """
    data = np.asarray(data, dtype=np.float64)
    n = data.shape[0] if data.ndim == 2 else 0
    ks = sorted({int(k) for k in candidates if 1 <= int(k) <= n})
    if not ks:
        raise ValueError(f"fit_gmm_by_bic: no candidate K in {list(candidates)} fits "
                         f"{n} samples")
    fits = {k: fit_gmm(data, k, **fit_kwargs) for k in ks}
    bics = {k: bic(gmm, data) for k, gmm in fits.items()}
    best = min(ks, key=lambda k: bics[k])
    return fits[best], bics


def _as_dims(dims, n_dims: int, name: str) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(dims))
    if arr.ndim != 1 or arr.size == 0 or not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"condition: {name} must be a non-empty sequence of integers")
    if np.any(arr < 0) or np.any(arr >= n_dims):
        raise ValueError(f"condition: {name} {arr.tolist()} out of range for a {n_dims}-D GMM")
    if np.unique(arr).size != arr.size:
        raise ValueError(f"condition: {name} {arr.tolist()} repeats a dimension")
    return arr


def condition(gmm: GMM, inputs, in_dims: Sequence[int], out_dims: Sequence[int],
              covariance: bool = True):
    """Gaussian mixture regression: the distribution of ``out_dims`` given ``in_dims``.

    For every query ``a`` (Sec. II-B):

    - ``h_k(a) = pi_k N(a | mu_k^a, S_k^a) / sum_i pi_i N(a | mu_i^a, S_i^a)``,
      evaluated in the log domain (:func:`lopal.em.normalize_rows`) so that far-away
      queries do not underflow to 0/0;
    - ``mu_hat_k(a) = mu_k^b + S_k^ba (S_k^a)^-1 (a - mu_k^a)``;
    - ``mean(a) = sum_k h_k mu_hat_k``;
    - ``cov(a) = sum_k h_k (S_k^b - S_k^ba (S_k^a)^-1 S_k^ab
      + (mu_hat_k - mean)(mu_hat_k - mean)^T)``.

    Parameters
    ----------
    gmm : GMM
    inputs : array_like, shape (M, i)
        Query points; shape (M,) is accepted when ``len(in_dims) == 1``.
    in_dims : sequence of int, length i
        Dimensions of the GMM conditioned on.
    out_dims : sequence of int, length o
        Dimensions regressed; disjoint from ``in_dims``.
    covariance : bool
        False skips ``cov(a)`` (most of the cost for a 2-D output): for callers that
        use the mean only (eq. 3, GMR's reference).

    Returns
    -------
    means : ndarray, shape (M, o)
    covariances : ndarray, shape (M, o, o), or None if ``covariance`` is False

    Raises
    ------
    ValueError
        On wrong shapes, NaN inputs, overlapping or out-of-range dimensions, or an input
        block of a component covariance that is not positive definite.
    """
    in_dims = _as_dims(in_dims, gmm.n_dims, "in_dims")
    out_dims = _as_dims(out_dims, gmm.n_dims, "out_dims")
    if np.intersect1d(in_dims, out_dims).size:
        raise ValueError("condition: in_dims and out_dims overlap")
    a = np.asarray(inputs, dtype=np.float64)
    if a.ndim == 1 and in_dims.size == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[1] != in_dims.size:
        raise ValueError(
            f"condition: inputs must have shape (M, {in_dims.size}), got {a.shape}"
        )
    if not np.all(np.isfinite(a)):
        raise ValueError("condition: inputs contain NaN or inf")

    mu_a = gmm.means[:, in_dims]                                   # (K, i)
    mu_b = gmm.means[:, out_dims]                                  # (K, o)
    cov = gmm.covariances
    s_aa = cov[:, in_dims[:, None], in_dims[None, :]]              # (K, i, i)
    s_ba = cov[:, out_dims[:, None], in_dims[None, :]]             # (K, o, i)
    s_bb = cov[:, out_dims[:, None], out_dims[None, :]]            # (K, o, o)
    # the queries' responsibilities h (M, K): a Gaussian's log-density is linear in the
    # features [a_i a_j, a_i, 1] (lopal.em); about the components' mean, to keep the
    # quadratic terms small
    origin = mu_a.mean(axis=0)
    try:
        prec_chol = precision_cholesky(s_aa)                       # (K, i, i)
    except ValueError as exc:
        raise ValueError(
            "condition: the input block of a component covariance is not positive definite"
        ) from exc
    with np.errstate(divide="ignore"):  # a zero weight is a valid, never-chosen component
        log_weights = np.log(gmm.weights)
    features = GaussianFeatures(a - origin)
    _, h = normalize_rows(features.table @ features.log_density_coefficients(
        np.maximum(log_weights, _LOG_ZERO_WEIGHT), mu_a - origin, prec_chol))

    precision = prec_chol @ prec_chol.transpose(0, 2, 1)           # (S^a)^-1
    gain = s_ba @ precision                                        # S^ba (S^a)^-1, (K, o, i)
    # mu_hat_k(a) = (mu_k^b - G_k mu_k^a) + G_k a, all k at once: (M, i) @ (i, K o)
    offset = mu_b - np.einsum("koi,ki->ko", gain, mu_a)            # (K, o)
    k, o = offset.shape
    mu_hat = (a @ gain.transpose(2, 0, 1).reshape(a.shape[1], k * o)).reshape(-1, k, o)
    mu_hat += offset
    mean = np.einsum("mk,mko->mo", h, mu_hat)
    if not covariance:
        return mean, None
    cond_cov = s_bb - gain @ s_ba.transpose(0, 2, 1)               # (K, o, o)
    spread = mu_hat - mean[:, None, :]
    within = h @ cond_cov.reshape(k, o * o)                        # (M, o o)
    return mean, within.reshape(-1, o, o) + (h[:, :, None] * spread).transpose(0, 2, 1) @ spread
