"""TLFSD: trajectory learning from failed and successful demonstrations.

A reimplementation of Hertel & Ahmadzadeh, "Learning from Successful and Failed
Demonstrations via Optimization" (IROS 2021), from the facts in ``REFERENCES.md`` (the
public code has no licence and is not used). Demonstrations are judged *globally*: a
penalty-free one is a success (set S), any other a failure (set F). Each set gets its own
GMM on ``[t; x]``; GMR gives per-step means and covariances, and the reproduction
``X = (x_0 .. x_{N-1})`` minimises

.. math::

    J(X) = \\sum_n (x_n - \\mu_{s,n})^T \\Sigma_{s,n}^{-1} (x_n - \\mu_{s,n})
           - w_n (x_n - \\mu_{f,n})^T P_n (x_n - \\mu_{f,n})
           + \\tfrac{K}{2} \\sum_n \\lVert x_{n+1} - x_n \\rVert^2

with both endpoints fixed. ``J`` is quadratic, so its minimum is one sparse (banded)
linear solve; the released code's BFGS with numeric gradients and a 1e12 endpoint penalty
is not reproduced. The LOPAL paper (Sec. IV-B/C) uses TLFSD as a baseline: with failed
demonstrations only it pushes away from them and often gets more penalties than they do.

What is TLFSD's and what is this project's (``fit(..., preset=...)``):

- **TLFSD's** (the paper and the released code, ``REFERENCES.md``): global success,
  one GMM per set on ``[t; x]`` (3-8 components, reg 1e-5), GMR means and covariances,
  the weights ``w_n``, the cost ``J`` with ``K``, the straight line between the
  endpoints as the success mean when there are failures only, iterative generative
  learning. The paper's failure metric is ``P_n = Sigma_f,n^-1``; the released code's is
  ``Sigma_f,n`` (:data:`PRESETS` ``"released"``), which has no curvature handling (BFGS
  on whatever ``J`` is) and a ``K`` hand-tuned per task (10 to 1e5 in its scripts).
- **This project's extensions** (``preset=None``): the *curvature margin* (``J`` must
  keep ``min_curvature`` of its curvature, :func:`has_curvature_margin`), the *weight
  scaling* (or stiffening) that restores it (``on_indefinite``), the *straight-line
  prior's covariance* (the isotropic ML variance of :func:`line_prior`; TLFSD gives the
  line no covariance), the *spring-constant rule* ``K = 2 / sigma_s^2`` when ``K`` is
  None, and resampling by arc length.

Importing this module registers ``"tlfsd"``: ``lopal.fit(demos, "tlfsd", **params)``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

import lopal
from lopal import Demonstration, Reference
from lopal.ds import DSPolicy
from lopal.gmm import condition, fit_gmm
from lopal.methods import DEFAULT_DT, DEFAULT_M, DegenerateDataWarning, default_n_samples
from lopal.performance import DEFAULT_ROTATION_LENGTH, phase
from lopal.rotations import pose_dims, twist_from_poses, unwrap_rotvecs

# scipy.sparse and scipy.linalg (0.15 s) are imported in the three functions that solve:
# importing lopal_baselines (which registers "tlfsd") is on lopal-train-rlpd's start-up.

__all__ = [
    "IndefiniteCostError",
    "IndefiniteCostWarning",
    "PRESETS",
    "TLFSDIteration",
    "TLFSDModel",
    "failure_weights",
    "fit",
    "iterate",
    "has_curvature_margin",
    "line_prior",
    "quadratic_system",
    "resample",
    "solve_trajectory",
    "split_by_success",
    "tlfsd_cost",
    "tlfsd_hessian",
]


#: ``PRESETS[preset][name]``: the settings a preset gives the parameters of :func:`fit`
#: left None. ``None``: the project's (TLFSD with its extensions: the paper's Mahalanobis
#: metric, a curvature margin of one half kept by scaling the failure weights, resampling
#: by arc length). ``"released"``: the released reference code's: the failure metric
#: ``Sigma_f,n`` uninverted, no curvature handling (only an exact minimum is solved for:
#: an indefinite ``J`` raises :class:`IndefiniteCostError`, where BFGS would descend
#: without bound), demos resampled evenly in time (``t = linspace(0, 1, N)`` over the
#: samples), and no ``K`` rule (``K`` must be given).
PRESETS = {
    None: {"failure_metric": "inverse", "on_indefinite": "scale_weights",
           "min_curvature": 0.5, "resample_by": "arc_length"},
    "released": {"failure_metric": "covariance", "on_indefinite": "raise",
                 "min_curvature": 0.0, "resample_by": "time"},
}


class IndefiniteCostError(ValueError):
    """The Hessian of J is not positive definite: J is unbounded below."""


class IndefiniteCostWarning(RuntimeWarning):
    """J was indefinite and the spring constant or the failure weights were changed."""


# --------------------------------------------------------------------------- data prep
def split_by_success(demos: Sequence[Demonstration]):
    """Split demonstrations by global success.

    Returns
    -------
    successes, failures : list of Demonstration
        Penalty-free demonstrations (every penalty exactly 0) and all the others.
    """
    successes = [d for d in demos if not np.any(d.penalties > 0)]
    failures = [d for d in demos if np.any(d.penalties > 0)]
    return successes, failures


def resample(poses: np.ndarray, n_points: int, by: str = "arc_length",
             rotation_length: float = DEFAULT_ROTATION_LENGTH) -> np.ndarray:
    """Resample a pose sequence to ``n_points`` evenly spaced points.

    Parameters
    ----------
    poses : ndarray, shape (T, d)
    n_points : int
    by : {"arc_length", "time"}
        ``"arc_length"``: even in the LOPAL variants' phase (:func:`lopal.performance.phase`,
        cumulative pose distance; pauses are skipped, a pose sequence that never moves
        falls back to time). ``"time"``: even in sample index.
    rotation_length : float
        Metres per radian in the arc length of 6-D poses.

    Returns
    -------
    ndarray, shape (n_points, d)
        Linear interpolation (rotation vectors included: they are continuous along a
        demonstration and close between neighbouring samples).
    """
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[0] < 2:
        raise ValueError(f"resample needs poses of shape (T >= 2, d), got {poses.shape}")
    if by == "time":
        u = np.linspace(0.0, 1.0, poses.shape[0])
    elif by == "arc_length":
        u = phase(poses, rotation_length)
        keep = np.r_[True, np.diff(u) > 0]  # np.interp needs increasing abscissae
        poses, u = poses[keep], u[keep]
    else:
        raise ValueError(f"resample: 'by' must be 'arc_length' or 'time', got {by!r}")
    t = np.linspace(0.0, 1.0, n_points)
    return np.column_stack([np.interp(t, u, poses[:, j]) for j in range(poses.shape[1])])


def failure_weights(mu_s: np.ndarray, mu_f: np.ndarray) -> np.ndarray:
    """``w_n = ||mu_s,n - mu_f,n|| / max_m ||mu_s,m - mu_f,m||`` (TLFSD's weights).

    Parameters
    ----------
    mu_s, mu_f : ndarray, shape (N, d)

    Returns
    -------
    ndarray, shape (N,)
        In [0, 1]; all zeros when the two means coincide everywhere.
    """
    dist = np.linalg.norm(np.asarray(mu_s) - np.asarray(mu_f), axis=1)
    top = dist.max()
    return dist / top if top > 0 else np.zeros_like(dist)


def line_prior(start: np.ndarray, end: np.ndarray, mu_f: np.ndarray, cov_f: np.ndarray):
    """The success prior that replaces GMR of S when there are failures only.

    The mean is the straight line from ``start`` to ``end``. The covariance is isotropic,
    ``sigma^2 I``, with sigma^2 the maximum-likelihood variance of an isotropic Gaussian
    around the line for the failure distribution: the mean over n and dimensions of
    ``E||x_n - line_n||^2 = tr(Sigma_f,n) + ||mu_f,n - line_n||^2``. The prior is thus
    as wide as the failures spread around the line, in the data's units.

    Parameters
    ----------
    start, end : ndarray, shape (d,)
    mu_f : ndarray, shape (N, d)
    cov_f : ndarray, shape (N, d, d)

    Returns
    -------
    mu_line : ndarray, shape (N, d)
    cov_line : ndarray, shape (N, d, d)
    """
    n, d = mu_f.shape
    mu_line = np.linspace(0.0, 1.0, n)[:, None] * (end - start) + start
    second_moment = np.trace(cov_f, axis1=1, axis2=2) + np.sum((mu_f - mu_line) ** 2, axis=1)
    variance = max(float(np.mean(second_moment)) / d, np.finfo(float).tiny)
    return mu_line, np.broadcast_to(variance * np.eye(d), (n, d, d)).copy()


# --------------------------------------------------------------------------- the cost
def tlfsd_cost(X, mu_s, prec_s, mu_f, metric_f, w, K) -> float:
    """TLFSD's cost J(X) (REFERENCES.md, TLFSD step 6).

    ``J = sum_n [(x_n - mu_s,n)^T A_n (x_n - mu_s,n) - w_n (x_n - mu_f,n)^T P_n
    (x_n - mu_f,n)] + K/2 sum_n ||x_{n+1} - x_n||^2``.

    Parameters
    ----------
    X, mu_s, mu_f : ndarray, shape (N, d)
    prec_s : ndarray, shape (N, d, d)
        ``A_n = Sigma_s,n^-1``.
    metric_f : ndarray, shape (N, d, d)
        ``P_n`` (``Sigma_f,n^-1`` or ``Sigma_f,n``).
    w : ndarray, shape (N,)
    K : float

    Returns
    -------
    float
    """
    es, ef = X - mu_s, X - mu_f
    attract = np.einsum("ni,nij,nj->", es, prec_s, es)
    repel = np.einsum("n,ni,nij,nj->", w, ef, metric_f, ef)
    return float(attract - repel + 0.5 * K * np.sum(np.diff(X, axis=0) ** 2))


def tlfsd_hessian(prec_s, metric_f, w, K):
    """Hessian of J over the free points ``x_1 .. x_{N-2}`` (the endpoints are fixed).

    ``H = blockdiag(2 (A_n - w_n P_n)) + K (L kron I_d)``, ``L = tridiag(-1, 2, -1)``:
    ``D^T D`` of the first differences with the endpoint columns removed.

    Parameters
    ----------
    prec_s, metric_f : ndarray, shape (N, d, d)
    w : ndarray, shape (N,)
    K : float

    Returns
    -------
    scipy.sparse.csc_array, shape ((N-2) d, (N-2) d)
        Symmetric, banded (bandwidth d).
    """
    n, d = prec_s.shape[:2]
    if n < 3:
        raise ValueError(f"TLFSD needs at least 3 points (one free point), got {n}")
    import scipy.sparse as sp

    blocks = 2.0 * (prec_s[1:-1] - w[1:-1, None, None] * metric_f[1:-1])
    size = (n - 2) * d
    block_diagonal = sp.bsr_array((blocks, np.arange(n - 2), np.arange(n - 1)),
                                  shape=(size, size))
    spring = sp.diags_array([-np.ones(size - d), 2.0 * np.ones(size), -np.ones(size - d)],
                            offsets=[-d, 0, d])  # L kron I_d
    return sp.csc_array(block_diagonal + K * spring)


def quadratic_system(mu_s, prec_s, mu_f, metric_f, w, K, start, end):
    """The linear system ``H z = b`` of the stationary point of J over the free points.

    ``z`` stacks ``x_1 .. x_{N-2}``; ``x_0 = start`` and ``x_{N-1} = end`` are eliminated:
    ``b_n = 2 A_n mu_s,n - 2 w_n P_n mu_f,n``, plus ``K start`` on the first and
    ``K end`` on the last free point. ``H`` is :func:`tlfsd_hessian`.

    Parameters
    ----------
    mu_s, mu_f : ndarray, shape (N, d)
    prec_s, metric_f : ndarray, shape (N, d, d)
    w : ndarray, shape (N,)
    K : float
    start, end : ndarray, shape (d,)

    Returns
    -------
    H : scipy.sparse.csc_array, shape ((N-2) d, (N-2) d)
    b : ndarray, shape ((N-2) d,)
    """
    H = tlfsd_hessian(prec_s, metric_f, w, K)
    inner = slice(1, mu_s.shape[0] - 1)
    b = 2.0 * (np.einsum("nij,nj->ni", prec_s[inner], mu_s[inner])
               - w[inner, None] * np.einsum("nij,nj->ni", metric_f[inner], mu_f[inner]))
    b[0] += K * np.asarray(start)
    b[-1] += K * np.asarray(end)
    return H, b.ravel()


def _banded_cholesky(H, bandwidth: int):
    """Cholesky factor of banded ``H`` in LAPACK upper band storage, or None if not PD.

    The factorisation (LAPACK ``pbtrf``, O(N d^3)) is both the exact positive-definiteness
    test and the solver: scipy has no general sparse Cholesky, but H is banded.
    """
    from scipy.linalg import LinAlgError, cholesky_banded

    band = np.zeros((bandwidth + 1, H.shape[0]))
    for k in range(bandwidth + 1):
        band[bandwidth - k, k:] = H.diagonal(k)
    try:
        return cholesky_banded(band, lower=False, check_finite=False)
    except LinAlgError:
        return None


def has_curvature_margin(prec_s, metric_f, w, K, min_curvature: float = 0.0) -> bool:
    """Whether ``H >= min_curvature * H_s`` (positive definite when ``min_curvature = 0``).

    ``H_s = tlfsd_hessian(prec_s, ., 0, K)`` is the Hessian without the failure term.
    ``H - delta H_s = (1 - delta) H_s - W`` is PD iff the Hessian built with weights
    ``w / (1 - delta)`` is, so one banded Cholesky decides. With the margin,
    ``x - mu_f = H^-1 H_s (x_s - mu_f)`` (``x_s`` the minimiser without failures) gives
    ``||x - mu_f||_{H_s} <= ||x_s - mu_f||_{H_s} / delta``: the failures push the
    reproduction at most ``1 / delta`` times as far from their mean.

    Parameters
    ----------
    prec_s, metric_f : ndarray, shape (N, d, d)
    w : ndarray, shape (N,)
    K : float
    min_curvature : float
        delta, in [0, 1).

    Returns
    -------
    bool
    """
    H = tlfsd_hessian(prec_s, metric_f, w / (1.0 - min_curvature), K)
    return _banded_cholesky(H, prec_s.shape[1]) is not None


def solve_trajectory(mu_s, prec_s, mu_f, metric_f, w, K, start, end) -> np.ndarray:
    """Minimise J exactly: one banded Cholesky solve of :func:`quadratic_system`.

    The parameters are those of :func:`quadratic_system`.

    Returns
    -------
    ndarray, shape (N, d)
        The minimiser, ``start`` and ``end`` included.

    Raises
    ------
    IndefiniteCostError
        If H is not positive definite (J is unbounded below, no minimum exists).
    """
    n, d = mu_s.shape
    H, b = quadratic_system(mu_s, prec_s, mu_f, metric_f, w, K, start, end)
    factor = _banded_cholesky(H, d)
    if factor is None:
        raise IndefiniteCostError(
            f"the TLFSD cost is unbounded below: its Hessian is not positive definite "
            f"(K={K:g}); raise K, lower the failure weights, or fit with "
            f"on_indefinite='stiffen' or 'scale_weights'"
        )
    from scipy.linalg import cho_solve_banded

    inner = cho_solve_banded((factor, False), b, check_finite=False).reshape(n - 2, d)
    return np.vstack([start, inner, end])


def _geometric_bisection(ok, bad: float, good: float, steps: int = 10) -> float:
    """Narrow ``[bad, good]`` (``ok(bad)`` False, ``ok(good)`` True) to a ratio 2^(1/1024)."""
    for _ in range(steps):
        mid = np.sqrt(bad * good)
        if ok(mid):
            good = mid
        else:
            bad = mid
    return good


def _adjust_for_margin(prec_s, metric_f, w, K, min_curvature, on_indefinite):
    """K and weight scale meeting :func:`has_curvature_margin`, nearest to the asked ones.

    ``"stiffen"`` doubles K, ``"scale_weights"`` halves the weights, until the margin
    holds, then bisects (geometrically) to within 0.1 % of the boundary. Terminates:
    ``lambda_min(H - delta H_s) >= (1 - delta) (min_n lambda_min(2 A_n) + K lambda_min(L))
    - max_n lambda_max(2 w_n P_n)`` grows linearly in K, and the weight term vanishes
    with the scale.

    Returns
    -------
    K_used : float
    weight_scale : float
    """
    if has_curvature_margin(prec_s, metric_f, w, K, min_curvature):
        return K, 1.0
    if on_indefinite == "raise":
        raise IndefiniteCostError(
            f"the TLFSD cost is unbounded below, or the failure term removes more than "
            f"{1 - min_curvature:.0%} of its curvature (K={K:g}); raise K, lower the failure "
            f"weights, or fit with on_indefinite='stiffen' or 'scale_weights'"
        )
    if on_indefinite == "stiffen":
        def ok(K_try):
            return has_curvature_margin(prec_s, metric_f, w, K_try, min_curvature)
        K_used = K if K > 0 else np.finfo(float).eps
        while not ok(K_used):
            K_used *= 2.0
        if K_used / 2.0 >= K and K_used / 2.0 > 0 and not ok(K_used / 2.0):
            K_used = _geometric_bisection(ok, K_used / 2.0, K_used)
        return K_used, 1.0

    def ok(scale):
        return has_curvature_margin(prec_s, metric_f, scale * w, K, min_curvature)
    scale = 0.5
    while scale > 1e-12 and not ok(scale):
        scale /= 2.0
    if scale <= 1e-12:
        return K, 0.0
    return K, _geometric_bisection(ok, 2.0 * scale, scale)


# --------------------------------------------------------------------------- model
@dataclass(frozen=True)
class TLFSDModel:
    """A fitted TLFSD reproduction (registry model, ``method == "tlfsd"``).

    Attributes
    ----------
    trajectory : ndarray, shape (N, d)
        The minimiser of J at ``t = linspace(0, 1, N)``.
    mu_s, cov_s : ndarray, shape (N, d) and (N, d, d)
        Success prior (GMR of S, or the straight line of :func:`line_prior`).
    mu_f, cov_f : ndarray or None
        GMR of F (None when every demonstration succeeded).
    weights : ndarray, shape (N,)
        ``w_n`` as used (after any scaling).
    K : float
        Spring constant used; ``K_requested`` is the one asked for.
    weight_scale : float
        Factor applied to the weights (1 unless ``on_indefinite="scale_weights"`` acted).
    adjustment : str or None
        What was done because J lacked the curvature margin (also issued as an
        :class:`IndefiniteCostWarning`); None if nothing was.
    failures_only : bool
    n_successes, n_failures : int
    duration : float
        Mean demonstration duration, seconds (sets the reference twist).
    """

    trajectory: np.ndarray
    mu_s: np.ndarray
    cov_s: np.ndarray
    mu_f: np.ndarray | None
    cov_f: np.ndarray | None
    weights: np.ndarray
    K: float
    K_requested: float
    weight_scale: float
    adjustment: str | None
    failures_only: bool
    n_successes: int
    n_failures: int
    duration: float
    params: dict = field(default_factory=dict)
    method: str = "tlfsd"

    def reference(self, M: int = DEFAULT_M) -> Reference:
        """The reproduction as a :class:`lopal.Reference` of ``M`` points.

        Parameters
        ----------
        M : int
            Number of points (the LOPAL variants' default); linear interpolation of
            :attr:`trajectory` at ``phase = linspace(0, 1, M)``.

        Returns
        -------
        Reference
            ``performance`` is ones (TLFSD encodes no local performance); ``twist`` is
            per second, the phase running from 0 to 1 in :attr:`duration`
            (:func:`lopal.rotations.twist_from_poses`: angular velocity for 6-D poses).
        """
        if int(M) != M or M < 2:
            raise ValueError(f"reference: M must be an integer >= 2, got {M}")
        n, M = self.trajectory.shape[0], int(M)
        ref_phase = np.linspace(0.0, 1.0, M)
        t = np.linspace(0.0, 1.0, n)
        poses = np.column_stack([np.interp(ref_phase, t, col) for col in self.trajectory.T])
        twist = twist_from_poses(poses, ref_phase * self.duration)
        return Reference(phase=ref_phase, poses=poses, performance=np.ones(M), twist=twist)

    def policy(self, M: int = DEFAULT_M, **params) -> DSPolicy:
        """The project's DS policy (:class:`lopal.ds.DSPolicy`) tracking :meth:`reference`.

        ``params`` go to ``DSPolicy`` (``k_ds_translation``, ``search_window``, ...);
        with performance all ones its speed scale stays 1.
        """
        params.setdefault("rotation_length", self.params["rotation_length"])
        return DSPolicy(self.reference(M), **params)


def _check_demos(demos) -> list[Demonstration]:
    demos = list(demos)
    if not demos:
        raise ValueError("TLFSD needs at least one demonstration, got none")
    for i, demo in enumerate(demos):
        if not isinstance(demo, Demonstration):
            raise TypeError(f"demos[{i}] is a {type(demo).__name__}, not a lopal.Demonstration")
        demo.validate(f"demos[{i}]")  # poses may have been edited after construction
        if len(demo) < 2:
            raise ValueError(f"demos[{i}] has {len(demo)} pose(s); TLFSD needs at least 2")
    dims = {demo.poses.shape[1] for demo in demos}
    if len(dims) > 1:
        found = ", ".join(f"demos[{i}]: d={d.poses.shape[1]}" for i, d in enumerate(demos))
        raise ValueError(f"demonstrations have different pose dimensions ({found})")
    return demos


def _gmr_of_set(curves: np.ndarray, n_components, reg_covar, random_state, n_init, name):
    """GMM on [t; x] of resampled curves (S, N, d) and GMR at each t_n."""
    n_curves, n, d = curves.shape
    t = np.linspace(0.0, 1.0, n)
    data = np.column_stack([np.tile(t, n_curves), curves.reshape(-1, d)])
    if n_components > data.shape[0]:
        raise ValueError(
            f"n_components={n_components} exceeds the {data.shape[0]} samples of the {name} "
            f"set; lower n_components or raise n_points"
        )
    gmm = fit_gmm(data, n_components, reg_covar=reg_covar, random_state=random_state,
                  n_init=n_init, standardize=True)
    return condition(gmm, t[:, None], [0], list(range(1, d + 1)))


def fit(demos: Sequence[Demonstration], *, preset: str | None = None, n_points="auto",
        n_components: int = 8, K: float | None = None, failure_metric: str | None = None,
        on_indefinite: str | None = None, min_curvature: float | None = None,
        resample_by: str | None = None, endpoints: np.ndarray | None = None,
        reg_covar: float = 1e-5, n_init: int = 1, random_state: int | None = 0,
        dt: float | None = None,
        rotation_length: float = DEFAULT_ROTATION_LENGTH) -> TLFSDModel:
    """Fit TLFSD to demonstrations (registered as ``"tlfsd"``).

    Parameters
    ----------
    demos : sequence of Demonstration
        Penalty-free ones form S, the others F (either may be empty, not both).
    preset : {None, "released"}
        The settings of ``failure_metric``, ``on_indefinite``, ``min_curvature`` and
        ``resample_by`` left None (:data:`PRESETS`): None the project's, ``"released"``
        the released reference code's (which also needs an explicit ``K``).
    n_points : int or "auto"
        N, points of every resampled demonstration and of the reproduction (>= 3);
        "auto" is the LOPAL variants' :func:`lopal.methods.default_n_samples` (median
        demo length clipped to [100, 200]).
    n_components : int
        Components of each set's GMM on [t; x] (TLFSD uses 3-8).
    K : float, optional
        Spring constant, in 1 / (pose units)^2. None (``preset=None`` only; a project
        extension): ``2 / sigma_s^2``, with sigma_s^2 the mean per-dimension variance of
        the success prior, so that the spring smooths over about one point whatever the
        units.
    failure_metric : {"inverse", "covariance"}, optional
        ``P_n = Sigma_f,n^-1`` (the paper's Mahalanobis distance; ``preset=None``) or
        ``Sigma_f,n`` (what the released code does; ``"released"``).
    on_indefinite : {"scale_weights", "stiffen", "raise"}, optional
        What to do when the failure term leaves less than ``min_curvature`` of the
        curvature (:func:`has_curvature_margin`; with 0 this is "J's Hessian is not
        positive definite", J unbounded below): scale the failure weights down, or raise
        K, to the nearest value (within 0.1 %) where the margin holds (a warning says
        what was done; ``model.adjustment``, ``model.K``, ``model.weight_scale`` record
        it), or raise :class:`IndefiniteCostError`. Scaling keeps the shape of the
        success prior; stiffening often needs K orders of magnitude larger, which pulls
        the reproduction towards the straight line between the endpoints. Default:
        ``"scale_weights"`` (``"released"``: ``"raise"``).
    min_curvature : float, optional
        delta in [0, 1) (default 0.5, ``"released"``: 0): require ``H >= delta H_s``, which bounds how far the failures
        push the reproduction from their mean (at most ``1 / delta`` times as far as
        the success prior alone, see :func:`has_curvature_margin`). 0 only excludes
        an unbounded cost, and then a barely convex J can fling the solution away.
    resample_by : {"arc_length", "time"}, optional
        How demonstrations are brought to N points (see :func:`resample`); default
        ``"arc_length"`` (``"released"``: ``"time"``).
    endpoints : ndarray, shape (2, d), optional
        Fixed first and last point. Default: the mean first and last resampled pose of S
        (of F when S is empty).
    reg_covar, n_init, random_state
        Passed to :func:`lopal.gmm.fit_gmm` (reg_covar on standardized data).
    dt : float, optional
        Sample period of the demos, seconds (sets :attr:`TLFSDModel.duration`);
        default: each demo's own ``dt``, else 1/50.
    rotation_length : float
        Metres per radian in the arc length of 6-D poses and in the policy's
        nearest-pose search.

    Returns
    -------
    TLFSDModel

    Raises
    ------
    ValueError
        On no demonstrations, mismatched pose dimensions, demonstrations shorter than two
        poses, bad parameters, or (``on_indefinite="raise"``, as
        :class:`IndefiniteCostError`) a cost without the curvature margin.
    """
    settings = _resolve_settings(preset, K, failure_metric=failure_metric,
                                 on_indefinite=on_indefinite, min_curvature=min_curvature,
                                 resample_by=resample_by)
    failure_metric, on_indefinite = settings["failure_metric"], settings["on_indefinite"]
    min_curvature, resample_by = settings["min_curvature"], settings["resample_by"]
    demos = _check_demos(demos)
    n = _check_params(demos, n_points, failure_metric, K, on_indefinite, dt, min_curvature)
    d = demos[0].poses.shape[1]
    successes, failures = split_by_success(demos)
    curves = _resampled_sets(demos, successes, failures, n, resample_by, rotation_length)
    start, end = _endpoints(curves, endpoints, d)
    gmr = {name: _gmr_of_set(c, n_components, reg_covar, random_state, n_init, name)
           for name, c in curves.items()}
    mu_f, cov_f = gmr.get("failed", (None, None))
    mu_s, cov_s = gmr["successful"] if successes else _line_prior_of(curves, start, end,
                                                                       mu_f, cov_f)
    prec_s = np.linalg.inv(cov_s)
    if failures:
        repel_from = mu_f
        metric_f = np.linalg.inv(cov_f) if failure_metric == "inverse" else cov_f
        w = failure_weights(mu_s, mu_f)
    else:  # nothing to push away from
        repel_from, metric_f, w = mu_s, np.zeros_like(cov_s), np.zeros(n)
    if K is None:
        K = 2.0 / (np.mean(np.trace(cov_s, axis1=1, axis2=2)) / d)
    X, K_used, scale, adjustment = _solve_with_margin(
        mu_s, prec_s, repel_from, metric_f, w, float(K), start, end, min_curvature,
        on_indefinite)

    durations = [len(demo) * (dt or demo.dt or DEFAULT_DT) for demo in demos]
    return TLFSDModel(
        trajectory=X, mu_s=mu_s, cov_s=cov_s, mu_f=mu_f, cov_f=cov_f,
        weights=scale * w, K=K_used, K_requested=float(K), weight_scale=scale,
        adjustment=adjustment, failures_only=not successes,
        n_successes=len(successes), n_failures=len(failures),
        duration=float(np.mean(durations)),
        params=dict(preset=preset, n_points=n, n_components=n_components,
                    failure_metric=failure_metric,
                    on_indefinite=on_indefinite, min_curvature=min_curvature,
                    resample_by=resample_by, reg_covar=reg_covar, n_init=n_init,
                    random_state=random_state, rotation_length=rotation_length),
    )


def _resolve_settings(preset: str | None, K: float | None, **given) -> dict:
    """The :data:`PRESETS` settings of ``preset`` for the parameters ``given`` as None."""
    if preset not in PRESETS:
        raise ValueError(f"preset must be None or 'released', got {preset!r}")
    chosen = {name: PRESETS[preset][name] if value is None else value
              for name, value in given.items()}
    if preset == "released" and K is None:
        raise ValueError("preset='released' needs K: the released code hand-tunes the "
                         "spring constant per task (10 to 1e5 in its scripts), it has no "
                         "rule for it")
    return chosen


def _check_params(demos, n_points, failure_metric, K, on_indefinite, dt, min_curvature
                  ) -> int:
    """Check :func:`fit`'s parameters; the number of points N ("auto" resolved)."""
    if n_points == "auto":
        n_points = default_n_samples([len(demo) for demo in demos])
    if not isinstance(n_points, (int, np.integer)) or n_points < 3:
        raise ValueError(f"n_points must be an integer >= 3 or 'auto', got {n_points!r}")
    if failure_metric not in ("inverse", "covariance"):
        raise ValueError(f"failure_metric must be 'inverse' or 'covariance', "
                         f"got {failure_metric!r}")
    if K is not None and not (np.isfinite(K) and K >= 0):
        raise ValueError(f"K must be a finite number >= 0, got {K}")
    if on_indefinite not in ("stiffen", "scale_weights", "raise"):
        raise ValueError(f"on_indefinite must be 'stiffen', 'scale_weights' or 'raise', "
                         f"got {on_indefinite!r}")
    if dt is not None and not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number, got {dt}")
    if not 0.0 <= min_curvature < 1.0:
        raise ValueError(f"min_curvature must lie in [0, 1), got {min_curvature}")
    return int(n_points)


def _resampled_sets(demos, successes, failures, n: int, resample_by: str,
                    rotation_length: float) -> dict[str, np.ndarray]:
    """``{"successful": (S, N, d), "failed": (F, N, d)}``, the non-empty sets resampled."""
    _, rotation = pose_dims(demos[0].poses.shape[1])
    start_rotvec = demos[0].poses[0, rotation]

    def curve(demo):
        poses = demo.poses.copy()
        if rotation.size:  # all orientations on one branch, so that GMR can average them
            poses[:, rotation] = unwrap_rotvecs(poses[:, rotation], start=start_rotvec)
        return resample(poses, n, resample_by, rotation_length)

    return {name: np.stack([curve(demo) for demo in group])
            for name, group in (("successful", successes), ("failed", failures)) if group}


def _endpoints(curves: dict, endpoints, d: int) -> tuple[np.ndarray, np.ndarray]:
    """The fixed first and last point: given, or the mean of S's (of F's without S)."""
    anchor = curves.get("successful", curves.get("failed"))
    if endpoints is None:
        return anchor[:, 0].mean(axis=0), anchor[:, -1].mean(axis=0)
    endpoints = np.asarray(endpoints, dtype=np.float64)
    if endpoints.shape != (2, d) or not np.all(np.isfinite(endpoints)):
        raise ValueError(f"endpoints must be a finite array of shape (2, {d}), "
                         f"got shape {endpoints.shape}")
    return endpoints[0], endpoints[1]


def _line_prior_of(curves: dict, start, end, mu_f, cov_f):
    """The straight-line success prior of failures only (:func:`line_prior`).

    Warns (``DegenerateDataWarning``, at :func:`fit`'s caller) when the endpoints are
    close on the failures' paths: the prior is then nearly a single point.
    """
    mu_s, cov_s = line_prior(start, end, mu_f, cov_f)
    path = np.linalg.norm(np.diff(curves["failed"], axis=1), axis=2).sum(axis=1).mean()
    if np.linalg.norm(end - start) < 0.05 * path:
        warnings.warn(
            f"TLFSD with failed demonstrations only: the first and last points are "
            f"{np.linalg.norm(end - start):.3g} apart on paths of {path:.3g} (a closed "
            f"loop?), so the straight-line success prior is nearly a single point",
            DegenerateDataWarning, stacklevel=3)
    return mu_s, cov_s


def _solve_with_margin(mu_s, prec_s, repel_from, metric_f, w, K: float, start, end,
                       min_curvature: float, on_indefinite: str) -> tuple:
    """The reproduction with the curvature margin held (:func:`_adjust_for_margin`).

    Returns the trajectory, the K used, the failure weights' scale and what was adjusted
    (None: nothing), which also goes out as an ``IndefiniteCostWarning`` at :func:`fit`'s
    caller.
    """
    K_used, scale = _adjust_for_margin(prec_s, metric_f, w, K, min_curvature, on_indefinite)
    X = solve_trajectory(mu_s, prec_s, repel_from, metric_f, scale * w, K_used, start, end)
    adjustment = None
    if K_used != K or scale != 1.0:
        done = (f"stiffened to K={K_used:g}" if K_used != K
                else f"failure weights scaled by {scale:g}")
        adjustment = (f"TLFSD: with K={K:g} the failure term left less than "
                      f"{min_curvature:.0%} of the cost's curvature (or made it unbounded "
                      f"below); {done}")
        warnings.warn(adjustment, IndefiniteCostWarning, stacklevel=3)
    return X, K_used, scale, adjustment


# --------------------------------------------------------------------------- iterate
@dataclass
class TLFSDIteration:
    """One round of iterative generative learning.

    Attributes
    ----------
    iteration : int
        0-based.
    model : TLFSDModel
        The model that generated the reproduction.
    poses : ndarray, shape (N, d)
    penalties : ndarray, shape (N,)
        From ``evaluate_fn``.
    success : bool
        Penalty-free (the reproduction joined S and the loop stopped).
    """

    iteration: int
    model: TLFSDModel
    poses: np.ndarray
    penalties: np.ndarray
    success: bool


def iterate(demos: Sequence[Demonstration],
            evaluate_fn: Callable[[np.ndarray], np.ndarray],
            n_iterations: int = 10, **params):
    """TLFSD's iterative generative learning (REFERENCES.md, TLFSD step 9).

    Reproduce, score the reproduction with ``evaluate_fn``, add it to the data (to S if
    penalty-free, then stop; to F otherwise, then repeat), at most ``n_iterations`` times.

    Parameters
    ----------
    demos : sequence of Demonstration
    evaluate_fn : callable
        ``evaluate_fn(poses (N, d)) -> penalties (N,)`` in [0, 1], e.g. an env's
        ``env.unwrapped.pose_penalties``.
    n_iterations : int
        Maximum number of reproductions (>= 1).
    **params
        Passed to :func:`fit`.

    Returns
    -------
    model : TLFSDModel
        The model of the last reproduction (the penalty-free one if any).
    history : list of TLFSDIteration
    """
    if int(n_iterations) < 1:
        raise ValueError(f"n_iterations must be >= 1, got {n_iterations}")
    data = _check_demos(demos)
    history: list[TLFSDIteration] = []
    for i in range(int(n_iterations)):
        model = fit(data, **params)
        poses = model.trajectory.copy()
        penalties = np.asarray(evaluate_fn(poses), dtype=np.float64)
        if penalties.shape != (poses.shape[0],):
            raise ValueError(f"evaluate_fn must return shape ({poses.shape[0]},) penalties, "
                             f"got shape {penalties.shape}")
        if not np.all(np.isfinite(penalties)) or penalties.min() < 0 or penalties.max() > 1:
            raise ValueError("evaluate_fn must return finite penalties in [0, 1]")
        success = not np.any(penalties > 0)
        history.append(TLFSDIteration(i, model, poses, penalties, success))
        data.append(Demonstration(poses=poses, penalties=penalties,
                                  dt=model.duration / poses.shape[0],
                                  meta={"source": "tlfsd", "iteration": i}))
        if success:
            break
    return model, history


lopal.register_method("tlfsd", fit)
