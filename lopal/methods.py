"""The four LfD methods of the paper (Sec. IV-B) and their registration.

- ``"gmr"``: GMM on ``[phase, pose]``; reference = GMR pose | phase.
- ``"p-gmr"``: the same, after pruning penalized samples.
- ``"lp-gmr"``: GMM on ``[phase, l, pose]`` (Algorithm 1); ``l_ref`` from eq. 2, pose
  from eq. 3 conditioned on ``[phase, l_ref]`` (the ``eq3`` parameter says how).
- ``"lp-gmr+i"``: LP-GMR, then eq. 4 interpolation of positions where
  ``clip(l_ref) < l_th``, a second-order Butterworth low-pass (the ``lowpass``
  parameter says which) and numerical differentiation (Algorithm 2, lines 5-7).

Every method returns a :class:`TrajectoryModel`; ``lopal.fit(demos, name, preset=None,
**params)`` passes ``preset`` and ``params`` to :func:`fit_trajectory_model`. Every
parameter and its value in the ``"default"`` and ``"paper"`` presets is declared once,
in :data:`lopal.presets.PARAMETERS`.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field, replace

import numpy as np

from lopal.alignment import align_demonstrations, check_demos
from lopal.demonstration import Reference
from lopal.ds import DSPolicy, check_policy_params
from lopal.gmm import EM_ENGINES, GMM, condition, fit_gmm, fit_gmm_by_bic
from lopal.interpolation import LOWPASS_MODES, interpolate_low_performance, lowpass
from lopal.performance import PERFORMANCE_SOURCES, performance_penalties
from lopal.presets import PRESETS, resolve_preset
from lopal.registry import register_method
from lopal.rotations import pose_dims, twist_from_poses

__all__ = [
    "BIC_N_COMPONENTS",
    "DegenerateDataWarning",
    "EQ3_MODES",
    "METHODS",
    "NORMALIZE_MODES",
    "TrajectoryModel",
    "check_params",
    "condition_pose_on_performance",
    "default_n_components",
    "default_normalize",
    "default_performance_bandwidth",
    "default_n_samples",
    "fit_trajectory_model",
    "normalize_data",
]

METHODS = ("gmr", "p-gmr", "lp-gmr", "lp-gmr+i")
EQ3_MODES = ("paper", "clip", "widen")
NORMALIZE_MODES = ("auto", "all", "all-but-l", "none", "range")
_DEFAULT = PRESETS["default"]
DEFAULT_DT = 1.0 / 50.0
DEFAULT_M = 1000


class DegenerateDataWarning(UserWarning):
    """The data leaves a method nothing to work with; it falls back (the message says how)."""


def default_n_samples(lengths) -> int:
    """Aligned samples per demo (``n_samples="auto"``): the median demo length, clipped
    to [100, 200].

    200 points along a lap of the car track (about 2,000 recorded samples) resolve
    every bend; more only slows EM down. ``n_samples="median"`` keeps the median
    length unclipped (the paper's "N samples" per demo, no down-sampling).
    """
    return int(np.clip(np.median(lengths), 100, 200))


#: Table I's K, the component count of ``n_components="auto"`` for planar poses
TABLE_I_K = 95


def default_n_components(n_samples: int, pose_dim: int) -> int:
    """K of ``n_components="auto"``: Table I's K = 95 for poses of up to 3 numbers (the
    car's ``[x, y]``), ``clip(n_samples // 5, 4, 40)`` for 6-D poses (the pipe).

    An empirical rule, measured (``docs/fidelity.md``), not the paper's: on five held-out
    car tracks K = 95 drove LP-GMR+I's closed-loop laps with a quarter of the penalised
    path of K = 40 (one demo), while in the pipe's teaching study (6-D poses, a few
    trials guided against the FR3's joint friction) LOPAL's autonomous performance fell
    from trial to trial with K = 95 (76.6 -> 60.1 %) and grew with the clipped rule
    (65.1 -> 77.0 %). The clipped rule is one component per 5 aligned
    samples of a demo: components spread along the phase, and where demos disagree EM
    splits a phase slot between them. ``n_components=95`` is Table I for any pose.
    """
    if pose_dim <= 3:
        return TABLE_I_K
    return int(np.clip(n_samples // 5, 4, 40))


def default_normalize(pose_dim: int) -> str:
    """NormalizeData of ``normalize="auto"``: ``"range"`` for poses of up to 3 numbers
    (the car's ``[x, y]``), ``"all"`` (z-scores) for 6-D poses (the pipe).

    An option, not the default (``docs/normalization.md``): on the car ``"range"`` lowers
    every method's reference penalties (the benchmark's car families, the held-out tracks,
    the shipped demos), most of all P-GMR's, but on the held-out tracks' scripted-driver
    demos it makes LP-GMR+I's closed-loop penalised path three to four times as large;
    on the pipe it raises LP-GMR+I's references, and with ``l_th`` 0.7 (before 0.4.0) it
    stalled teaching against the FR3's joint friction.
    """
    return "range" if pose_dim <= 3 else "all"


def default_performance_bandwidth(pose_dim: int) -> float:
    """The ``eq3="widen"`` bandwidth of ``performance_bandwidth="auto"``: 0.1 for poses of
    up to 3 numbers (the car's ``[x, y]``), 0.3 for 6-D poses (the pipe).

    An empirical rule, measured (``docs/fidelity_candidates.md``): on the imperfection
    benchmark 0.1 halves LP-GMR+I's reference and closed-loop penalties against 0.3 (the
    default before 0.4.0), and on the car's held-out tracks it drives with less penalty
    at 1-2 demos; on the shipped pipe demos (6-D poses) the references are no worse
    but the driven probe stops short of the pipe's end (LP-GMR traces 49-93 % without
    penalty against 81-100 % with 0.3, LP-GMR+I loses up to 24 points with 3-4 demos),
    while 0.3 with ``l_th`` 0.9 traces 97-100 %.
    """
    return 0.1 if pose_dim <= 3 else 0.3


#: The K that ``n_components="bic"`` tries (roughly 1.6x apart up to Table I's 95); those
#: above the samples left are skipped
BIC_N_COMPONENTS = (1, 2, 3, 5, 8, 12, 20, 30, 50, TABLE_I_K)


def normalize_data(n_dims: int, normalize: str, has_l: bool) -> list:
    """Algorithm 1's NormalizeData: what :func:`lopal.gmm.fit_gmm` does to each column.

    Parameters
    ----------
    n_dims : int
        Columns of the data, ``[phase, l, pose...]`` (``has_l``) or ``[phase, pose...]``.
    normalize : {"auto", "all", "all-but-l", "none", "range"}
        ``"all"``: z-score every column; ``"all-but-l"``: every column but ``l``
        (column 1); ``"none"``: none; ``"range"``: every pose column min-max scaled to
        [0, 1], phase and ``l`` (already in [0, 1]) as they are; ``"auto"``:
        :func:`default_normalize` of the pose's size.

    Returns
    -------
    list, length n_dims
        ``fit_gmm``'s ``standardize``: True (z-score), False (as given) or "range".
    """
    if normalize not in NORMALIZE_MODES:
        raise ValueError(f"normalize must be one of {NORMALIZE_MODES}, got {normalize!r}")
    first = 2 if has_l else 1
    if normalize == "auto":
        normalize = default_normalize(n_dims - first)
    if normalize == "range":
        return [False] * first + ["range"] * (n_dims - first)
    out = [normalize != "none"] * n_dims
    if normalize == "all-but-l" and has_l:
        out[1] = False
    return out


def condition_pose_on_performance(gmm: GMM, phi, l_ref, pose_out, eq3: str = "paper",
                                  performance_bandwidth: float = 0.0) -> np.ndarray:
    """Reference poses of eq. 3: GMR of the pose given ``[phase, l]``.

    The GMM's dimensions are ``[phase, l, ...]``. What the pose is conditioned on:

    - ``"paper"``: ``[phi, l_ref]`` with ``l_ref`` unclipped, eq. 3 as written. eq. 2
      puts ``l_ref`` at mean + 2 std, which exceeds 1 (the largest ``l`` of the data)
      wherever good and bad samples share a phase; a component of perfect samples has
      an ``l`` variance of about ``reg_covar`` only, so the query beyond 1 is then
      likelier under the widest component in ``l`` (a bad or mixed one) than under the
      best one.
    - ``"clip"``: ``[phi, min(l_ref, 1)]``: eq. 2's target clipped to the range of
      ``l`` (eq. 1 gives ``l`` in [0, 1]), for eq. 3 only (a deviation).
    - ``"widen"``: ``[phi, l_ref]`` unclipped, with ``performance_bandwidth ** 2`` added
      to every component's ``l`` variance, as if every ``l`` were measured with that
      noise (a deviation): far queries in ``l`` then weigh components by their mean
      ``l``, not by their spread.

    Parameters
    ----------
    gmm : GMM
        Over ``[phase, l, pose...]``.
    phi, l_ref : ndarray, shape (M,)
    pose_out : sequence of int
        The pose dimensions of ``gmm``.
    eq3 : {"paper", "clip", "widen"}
    performance_bandwidth : float
        Standard deviation of the widening (``"widen"`` only).

    Returns
    -------
    ndarray, shape (M, len(pose_out))
    """
    if eq3 not in EQ3_MODES:
        raise ValueError(f"eq3 must be one of {EQ3_MODES}, got {eq3!r}")
    target = np.minimum(l_ref, 1.0) if eq3 == "clip" else l_ref
    if eq3 == "widen":
        covariances = gmm.covariances.copy()
        covariances[:, 1, 1] += performance_bandwidth ** 2
        gmm = GMM(gmm.weights, gmm.means, covariances)
    poses, _ = condition(gmm, np.column_stack([phi, target]), [0, 1], pose_out,
                         covariance=False)
    return poses


@dataclass(frozen=True)
class TrajectoryModel:
    """A fitted GMM and what is needed to generate a reference from it.

    Parameters
    ----------
    method : str
        One of :data:`METHODS`.
    gmm : GMM
        Over ``[phase, pose]`` (gmr, p-gmr) or ``[phase, l, pose]`` (lp-gmr, lp-gmr+i).
    pose_dim : int
        d.
    duration : float
        Seconds the reference takes at full speed (mean demo duration ``N dt``).
    eq3 : {"paper", "clip", "widen"}
        What eq. 3 conditions on (:func:`condition_pose_on_performance`).
    performance_bandwidth : float or "auto"
        Standard deviation of ``eq3="widen"``; eq. 2 uses ``gmm`` as fitted. "auto":
        :func:`default_performance_bandwidth` of ``pose_dim``.
    l_th : float
        Interpolation threshold (lp-gmr+i).
    lowpass : {"single-pass", "zero-phase", "none"}
        Low-pass after eq. 4 (lp-gmr+i; :func:`lopal.interpolation.lowpass`).
    cutoff_hz : float
        Low-pass cutoff (lp-gmr+i).
    lowpass_rate : float or "reference"
        Sampling rate (Hz) the low-pass assumes; "reference" is ``(M - 1) / duration``.
    rotation_length : float
        Metres per radian, passed on to the policy's nearest-pose search.
    policy_params : dict
        Defaults of :meth:`policy` (from the preset or ``fit``'s policy parameters).
    """

    method: str
    gmm: GMM
    pose_dim: int
    duration: float
    eq3: str = _DEFAULT["eq3"]
    performance_bandwidth: float | str = _DEFAULT["performance_bandwidth"]
    l_th: float = _DEFAULT["l_th"]
    lowpass: str = _DEFAULT["lowpass"]
    cutoff_hz: float = _DEFAULT["cutoff_hz"]
    lowpass_rate: float | str = _DEFAULT["lowpass_rate"]
    rotation_length: float = _DEFAULT["rotation_length"]
    policy_params: dict = field(default_factory=dict)

    @property
    def bandwidth(self) -> float:
        """:attr:`performance_bandwidth` with "auto" resolved for :attr:`pose_dim`."""
        if self.performance_bandwidth == "auto":
            return default_performance_bandwidth(self.pose_dim)
        return float(self.performance_bandwidth)

    @property
    def encodes_performance(self) -> bool:
        return self.method in ("lp-gmr", "lp-gmr+i")

    def reference(self, M: int = DEFAULT_M) -> Reference:
        """Generate the reference motion at ``M`` phase values ``linspace(0, 1, M)``.

        The reference is timed uniformly in phase over :attr:`duration`, i.e. sample
        ``m`` is at ``t = phi_m * duration``; ``twist`` is the time derivative. (The
        path speed is not constant: reference poses evenly spaced in phase are not
        evenly spaced in distance where GMR blends or switches between demos.)

        Returns
        -------
        Reference
            ``performance`` is the unclipped ``l_ref`` of eq. 2 (ones for gmr, p-gmr).
        """
        if int(M) != M or M < 2:
            raise ValueError(f"reference: M must be an integer >= 2, got {M}")
        M = int(M)
        phi = np.linspace(0.0, 1.0, M)
        pose_out = np.arange(self.gmm.n_dims - self.pose_dim, self.gmm.n_dims)
        if self.encodes_performance:
            l_mean, l_cov = condition(self.gmm, phi, [0], [1])
            l_ref = l_mean[:, 0] + 2.0 * np.sqrt(np.maximum(l_cov[:, 0, 0], 0.0))  # eq. 2
            poses = condition_pose_on_performance(self.gmm, phi, l_ref, pose_out, self.eq3,
                                                  self.bandwidth)  # eq. 3
        else:
            l_ref = np.ones(M)
            poses, _ = condition(self.gmm, phi, [0], pose_out, covariance=False)
        times = phi * self.duration
        if self.method == "lp-gmr+i":
            position, _ = pose_dims(self.pose_dim)
            poses[:, position] = interpolate_low_performance(poses[:, position], phi, l_ref,
                                                             self.l_th)  # eq. 4
            rate = ((M - 1) / self.duration if self.lowpass_rate == "reference"
                    else float(self.lowpass_rate))
            poses = lowpass(poses, rate, self.cutoff_hz, order=2, mode=self.lowpass)
        return Reference(phase=phi, poses=poses, performance=l_ref,
                         twist=twist_from_poses(poses, times))

    def policy(self, M: int = DEFAULT_M, **params) -> DSPolicy:
        """A :class:`~lopal.ds.DSPolicy` tracking :meth:`reference` (``M`` samples).

        ``params`` go to :class:`~lopal.ds.DSPolicy` (``k_ds_translation``,
        ``k_ds_rotation``, ``delta``, ``s_min``, ``use_speed_scale``, ``search_window``)
        and override :attr:`policy_params`.
        """
        params = {"rotation_length": self.rotation_length, **self.policy_params, **params}
        return DSPolicy(self.reference(M), **params)


def _is_integer(value, low: int) -> bool:
    return _is_number(value) and float(value).is_integer() and value >= low


def _is_number(value) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, bool)


def check_params(preset: str | None = None, **params) -> None:
    """Raise on a parameter value :func:`fit_trajectory_model` or its
    :meth:`~TrajectoryModel.policy` would refuse, without fitting anything.

    For a command line's ``--param`` options, checked before any unit runs.

    Raises
    ------
    ValueError
        On an unknown preset or an invalid value (the message names the parameter).
    TypeError
        On an unknown parameter.
    """
    fit_params, policy_params = resolve_preset(preset, params)
    _check_params(fit_params)
    check_policy_params(**policy_params, rotation_length=fit_params["rotation_length"])


def _check_params(p: dict) -> None:
    if not _is_integer(p["q"], 1):
        raise ValueError(f"q must be an integer >= 1, got {p['q']!r}")
    if p["dt"] is not None and not (np.isfinite(p["dt"]) and p["dt"] > 0):
        raise ValueError(f"dt must be a positive number, got {p['dt']}")
    if p["performance_bandwidth"] != "auto" and not (
            _is_number(p["performance_bandwidth"]) and p["performance_bandwidth"] >= 0):
        raise ValueError(f"performance_bandwidth must be >= 0, got {p['performance_bandwidth']}")
    if not 0.0 <= p["l_th"] <= 1.0:
        raise ValueError(f"l_th must lie in [0, 1], got {p['l_th']}")
    if not (_is_number(p["reg_covar"]) and p["reg_covar"] > 0):
        raise ValueError(f"reg_covar must be a positive number, got {p['reg_covar']!r}")
    if not _is_integer(p["n_init"], 1):
        raise ValueError(f"n_init must be an integer >= 1, got {p['n_init']!r}")
    if not (_is_number(p["prune_threshold"]) and np.isfinite(p["prune_threshold"])):
        raise ValueError(f"prune_threshold must be a number, got {p['prune_threshold']!r}")
    if not (_is_number(p["rotation_length"]) and p["rotation_length"] >= 0):
        raise ValueError(f"rotation_length must be a number >= 0, got "
                         f"{p['rotation_length']!r}")
    if not p["cutoff_hz"] > 0:
        raise ValueError(f"cutoff_hz must be positive, got {p['cutoff_hz']}")
    if p["eq3"] not in EQ3_MODES:
        raise ValueError(f"eq3 must be one of {EQ3_MODES}, got {p['eq3']!r}")
    if p["normalize"] not in NORMALIZE_MODES:
        raise ValueError(f"normalize must be one of {NORMALIZE_MODES}, got "
                         f"{p['normalize']!r}")
    if p["em"] not in EM_ENGINES:
        raise ValueError(f"em must be one of {EM_ENGINES}, got {p['em']!r}")
    if p["performance_source"] not in PERFORMANCE_SOURCES:
        raise ValueError(f"performance_source must be one of {PERFORMANCE_SOURCES}, got "
                         f"{p['performance_source']!r}")
    if p["lowpass"] not in LOWPASS_MODES:
        raise ValueError(f"lowpass must be one of {LOWPASS_MODES}, got {p['lowpass']!r}")
    rate = p["lowpass_rate"]
    if rate != "reference" and not (_is_number(rate) and np.isfinite(rate) and rate > 0):
        raise ValueError(f"lowpass_rate must be 'reference' or a positive number (Hz), "
                         f"got {rate!r}")
    n = p["n_samples"]
    if n not in ("auto", "median") and not _is_integer(n, 2):
        raise ValueError(f"n_samples must be 'auto', 'median' or an integer >= 2, got {n!r}")
    k = p["n_components"]
    if k not in ("auto", "bic") and not _is_integer(k, 1):
        raise ValueError(f"n_components must be 'auto', 'bic' or a positive integer, "
                         f"got {k!r}")


def fit_trajectory_model(demos, method: str, *, preset: str | None = None,
                         **params) -> TrajectoryModel:
    """Fit one of the four methods (Algorithm 1 for the LP variants).

    Every parameter, its project default and its value in the paper's preset is
    declared in :data:`lopal.presets.PARAMETERS` (shown in ``docs/fidelity.md``).

    Parameters
    ----------
    demos : sequence of Demonstration
    method : str
        One of :data:`METHODS`.
    preset : {None, "default", "paper"}
        Parameter set; explicit ``params`` override it. ``"paper"`` is the method as
        the paper writes it (Table I: K = 95, q = 3, l_th = 0.7; eq. 3 literal; the
        single-pass Butterworth; global nearest search).

    Other Parameters
    ----------------
    n_samples : int, "auto" or "median"
        Samples per demo after alignment; "auto" is :func:`default_n_samples`,
        "median" the median demo length.
    n_components : int, "auto" or "bic"
        K; "auto" (the default) is :func:`default_n_components`: Table I's 95 for
        planar poses, fewer for 6-D ones. Either is reduced to the number of samples
        left when that is smaller (one demo of few samples, or P-GMR's pruning).
        "bic": every K of :data:`BIC_N_COMPONENTS` up to the samples left is fitted
        and the one of lowest BIC kept (:func:`lopal.gmm.fit_gmm_by_bic`).
    q : int
        Half-window of eq. 1 (on the original samples); every demo needs at least
        ``2 q + 1`` samples.
    performance_source : {"penalty", "quality"}
        Eq. 1's ``p`` (:func:`lopal.performance.performance_penalties`): the demos'
        penalties, or ``1 - quality`` (every demo needs its ``quality``). P-GMR prunes
        by the same ``p``.
    normalize : {"auto", "all", "all-but-l", "none", "range"}
        Algorithm 1's NormalizeData (:func:`normalize_data`): which columns are
        z-scored or range-scaled before EM; "auto" is :func:`default_normalize`:
        "range" for planar poses, "all" for 6-D.
    reg_covar : float
        EM covariance floor: relative to each z-scored column's variance, in data units
        squared for the others (``"none"``: 1e-4 is a standard deviation of 0.01 in
        phase and ``l``, 1 cm for the car's metres and the pipe's, 0.01 rad).
    eq3 : {"paper", "clip", "widen"}
        What eq. 3 conditions the pose on (lp-gmr, lp-gmr+i); see
        :func:`condition_pose_on_performance`.
    performance_bandwidth : float or "auto"
        Standard deviation added to every component's ``l`` for ``eq3="widen"``. eq. 2
        uses the GMM as fitted, so the bandwidth does not raise ``l_ref`` where every
        demo is bad. "auto" (the default) is :func:`default_performance_bandwidth`: 0.1
        for planar poses, 0.3 for 6-D.
    prune_threshold : float
        p-gmr drops aligned samples with penalty above this.
    l_th : float
        eq. 4 threshold (lp-gmr+i).
    lowpass : {"single-pass", "zero-phase", "none"}
        The Butterworth after eq. 4 (lp-gmr+i); see :func:`lopal.interpolation.lowpass`.
    cutoff_hz : float
        Its cutoff.
    lowpass_rate : float or "reference"
        Its sampling rate (Hz); "reference": ``(M - 1) / duration``, the rate at which
        the reference of M samples is timed.
    dt : float, optional
        Sample period of the demos, seconds; default: each demo's own ``dt``, else 1/50.
    rotation_length : float
        Metres per radian in the phase distance of 6-D poses.
    random_state : int
        Seed of EM's initialisation.
    n_init : int
        EM restarts.
    em : {"batched", "sklearn"}
        EM implementation (:func:`lopal.gmm.fit_gmm`).
    search_window, k_ds_translation, k_ds_rotation, delta, s_min : see lopal.presets.PARAMETERS
        Policy parameters (eq. 5-6): kept as :attr:`TrajectoryModel.policy_params`.

    Returns
    -------
    TrajectoryModel

    Raises
    ------
    DemonstrationError
        On an empty or malformed demo set, or a degenerate demo (fewer than ``2 q + 1``
        samples, zero path length); the message names the file.
    ValueError
        On an unknown method, preset or invalid parameter.
    TypeError
        On an unknown parameter.
    """
    method = method.lower()
    if method not in METHODS:
        raise ValueError(f"unknown LOPAL method '{method}'; expected one of {METHODS}")
    p, policy_params = resolve_preset(preset, params)
    _check_params(p)
    demos = check_demos(demos, q=p["q"], rotation_length=p["rotation_length"])
    if p["performance_source"] != "penalty":  # eq. 1 (and p-gmr's pruning) read p
        demos = [replace(d, penalties=performance_penalties(d, p["performance_source"]))
                 for d in demos]
    lengths = [len(d) for d in demos]
    n_samples = p["n_samples"]
    if n_samples == "auto":
        n_samples = default_n_samples(lengths)
    elif n_samples == "median":
        n_samples = int(np.median(lengths))
    aligned = align_demonstrations(demos, n_samples, q=p["q"],
                                   rotation_length=p["rotation_length"], checked=True)
    n_demos, n_samples, pose_dim = aligned.poses.shape
    phi = np.broadcast_to(aligned.phase, (n_demos, n_samples))
    if method in ("lp-gmr", "lp-gmr+i"):
        columns = [phi[..., None], aligned.performance[..., None], aligned.poses]
    else:
        columns = [phi[..., None], aligned.poses]
    data = np.concatenate(columns, axis=-1).reshape(n_demos * n_samples, -1)
    if method == "p-gmr":
        keep = aligned.penalties.reshape(-1) <= p["prune_threshold"]
        if keep.sum() < 2:
            warnings.warn("p-gmr: every sample is penalized; fitting all samples instead "
                          "(the result is plain GMR)", DegenerateDataWarning, stacklevel=3)
        else:
            data = data[keep]
    standardize = normalize_data(data.shape[1], p["normalize"],
                                 method in ("lp-gmr", "lp-gmr+i"))
    em_params = dict(reg_covar=p["reg_covar"], random_state=p["random_state"],
                     n_init=p["n_init"], standardize=standardize, em=p["em"])
    n_components = p["n_components"]
    if n_components == "bic":
        gmm, _ = fit_gmm_by_bic(data, BIC_N_COMPONENTS, **em_params)
    else:
        if n_components == "auto":
            n_components = default_n_components(n_samples, pose_dim)
        gmm = fit_gmm(data, min(int(n_components), data.shape[0]), **em_params)
    dt = p["dt"]
    durations = [len(d) * (dt if dt is not None else (d.dt or DEFAULT_DT)) for d in demos]
    lowpass_rate = p["lowpass_rate"]
    bandwidth = p["performance_bandwidth"]
    if bandwidth == "auto":
        bandwidth = default_performance_bandwidth(pose_dim)
    return TrajectoryModel(
        method=method, gmm=gmm, pose_dim=pose_dim, duration=float(np.mean(durations)),
        eq3=p["eq3"], performance_bandwidth=float(bandwidth),
        l_th=float(p["l_th"]), lowpass=p["lowpass"], cutoff_hz=float(p["cutoff_hz"]),
        lowpass_rate=lowpass_rate if lowpass_rate == "reference" else float(lowpass_rate),
        rotation_length=float(p["rotation_length"]), policy_params=policy_params)


def _register() -> None:
    for name in METHODS:
        def fit_fn(demos, _name=name, **params):
            return fit_trajectory_model(demos, _name, **params)
        fit_fn.__name__ = f"fit_{name.replace('-', '_').replace('+', '_')}"
        fit_fn.__doc__ = f"Fit '{name}'; see :func:`lopal.methods.fit_trajectory_model`."
        register_method(name, fit_fn, overwrite=True)


_register()
