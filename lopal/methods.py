"""The four LfD methods of the paper (Sec. IV-B) and their registration.

- ``"gmr"``: GMM on ``[phase, pose]``; reference = GMR pose | phase.
- ``"p-gmr"``: the same, after pruning penalized samples.
- ``"lp-gmr"``: GMM on ``[phase, l, pose]`` (Algorithm 1); ``l_ref`` from eq. 2, pose
  from eq. 3 conditioned on ``[phase, l_ref]`` (``l_ref`` unclipped).
- ``"lp-gmr+i"``: LP-GMR, then eq. 4 interpolation of positions where
  ``clip(l_ref) < l_th``, a zero-phase second-order Butterworth low-pass and numerical
  differentiation (Algorithm 2, lines 5-7).

Every method returns a :class:`TrajectoryModel`; ``lopal.fit(demos, name, **params)``
passes ``params`` to :func:`fit_trajectory_model`.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from lopal.alignment import align_demonstrations, check_demos
from lopal.demonstration import Reference
from lopal.ds import DSPolicy
from lopal.gmm import GMM, condition, fit_gmm
from lopal.interpolation import interpolate_low_performance, lowpass
from lopal.performance import DEFAULT_ROTATION_LENGTH
from lopal.registry import register_method
from lopal.rotations import pose_dims, twist_from_poses

__all__ = [
    "DegenerateDataWarning",
    "METHODS",
    "TrajectoryModel",
    "default_n_components",
    "default_n_samples",
    "fit_trajectory_model",
]

METHODS = ("gmr", "p-gmr", "lp-gmr", "lp-gmr+i")
DEFAULT_DT = 1.0 / 50.0
DEFAULT_M = 1000


class DegenerateDataWarning(UserWarning):
    """The data leaves a method nothing to work with; it falls back (the message says how)."""


def default_n_samples(lengths) -> int:
    """Aligned samples per demo: the median demo length, clipped to [100, 200].

    200 points along a lap of the car track (about 2,000 recorded samples) resolve
    every bend; more only slows EM down.
    """
    return int(np.clip(np.median(lengths), 100, 200))


def default_n_components(n_samples: int) -> int:
    """K: one component per 5 aligned samples of a demo, clipped to [4, 40].

    K follows the resolution along the path, not the number of demos: components are
    spread along the phase, and where demos disagree (a good and a bad pass) EM splits
    a phase slot between them.
    """
    return int(np.clip(n_samples // 5, 4, 40))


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
    performance_bandwidth : float
        Standard deviation added to the ``l`` variance of every component for eq. 3
        (see :func:`fit_trajectory_model`); eq. 2 uses ``gmm`` as fitted.
    l_th : float
        Interpolation threshold (lp-gmr+i).
    cutoff_hz : float
        Low-pass cutoff (lp-gmr+i).
    rotation_length : float
        Metres per radian, passed on to the policy's nearest-pose search.
    """

    method: str
    gmm: GMM
    pose_dim: int
    duration: float
    performance_bandwidth: float = 0.3
    l_th: float = 0.7
    cutoff_hz: float = 2.0
    rotation_length: float = DEFAULT_ROTATION_LENGTH

    @property
    def encodes_performance(self) -> bool:
        return self.method in ("lp-gmr", "lp-gmr+i")

    def reference(self, M: int = DEFAULT_M) -> Reference:
        """Generate the reference motion at ``M`` phase values ``linspace(0, 1, M)``.

        The reference is timed uniformly in phase over :attr:`duration`, i.e. sample
        ``m`` is at ``t = phi_m * duration``; ``twist`` is the time derivative.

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
            covariances = self.gmm.covariances.copy()
            covariances[:, 1, 1] += self.performance_bandwidth ** 2
            widened = GMM(self.gmm.weights, self.gmm.means, covariances)
            poses, _ = condition(widened, np.column_stack([phi, l_ref]), [0, 1],
                                 pose_out)  # eq. 3
        else:
            l_ref = np.ones(M)
            poses, _ = condition(self.gmm, phi, [0], pose_out)
        times = phi * self.duration
        if self.method == "lp-gmr+i":
            position, _ = pose_dims(self.pose_dim)
            poses[:, position] = interpolate_low_performance(poses[:, position], phi, l_ref,
                                                             self.l_th)  # eq. 4
            poses = lowpass(poses, (M - 1) / self.duration, self.cutoff_hz, order=2)
        return Reference(phase=phi, poses=poses, performance=l_ref,
                         twist=twist_from_poses(poses, times))

    def policy(self, M: int = DEFAULT_M, **params) -> DSPolicy:
        """A :class:`~lopal.ds.DSPolicy` tracking :meth:`reference` (``M`` samples).

        ``params`` go to :class:`~lopal.ds.DSPolicy` (``k_ds_translation``,
        ``k_ds_rotation``, ``delta``, ``s_min``, ``use_speed_scale``, ``search_window``).
        """
        params.setdefault("rotation_length", self.rotation_length)
        return DSPolicy(self.reference(M), **params)


def fit_trajectory_model(demos, method: str, *, n_components="auto", n_samples="auto",
                         q: int = 3, reg_covar: float = 1e-4, performance_bandwidth: float = 0.3,
                         prune_threshold: float = 0.0, l_th: float = 0.7,
                         cutoff_hz: float = 2.0, dt: float | None = None,
                         rotation_length: float = DEFAULT_ROTATION_LENGTH,
                         random_state=0, n_init: int = 1) -> TrajectoryModel:
    """Fit one of the four methods (Algorithm 1 for the LP variants).

    Parameters
    ----------
    demos : sequence of Demonstration
    method : str
        One of :data:`METHODS`.
    n_components : int or "auto"
        K; "auto" is :func:`default_n_components` (reduced to the number of samples
        left when that is smaller).
    n_samples : int or "auto"
        Samples per demo after alignment; "auto" is :func:`default_n_samples`.
    q : int
        Half-window of eq. 1 (on the original samples).
    reg_covar : float
        EM covariance floor, relative to each dimension's variance (standardized data).
    performance_bandwidth : float
        Standard deviation added to the ``l`` variance of every component when
        conditioning the pose on ``[phase, l_ref]`` (eq. 3), as if each ``l`` were
        measured with that noise. Without it a component of perfect samples (``l = 1``
        exactly) has a near-zero ``l`` variance, and conditioning on ``l_ref > 1``
        (eq. 2 is mean + 2 std) prefers the *widest* component, often a bad one, over
        the best one. eq. 2 itself uses the GMM as fitted, so the bandwidth does not
        raise ``l_ref`` where every demo is bad.
    prune_threshold : float
        p-gmr drops aligned samples with penalty above this.
    l_th : float
        eq. 4 threshold (lp-gmr+i).
    cutoff_hz : float
        Butterworth cutoff (lp-gmr+i); the sampling rate is ``(M - 1) / duration``.
    dt : float, optional
        Sample period of the demos, seconds; default: each demo's own ``dt``, else 1/50.
    rotation_length : float
        Metres per radian in the phase distance of 6-D poses.
    random_state : int
        Seed of EM's initialisation.
    n_init : int
        EM restarts.

    Returns
    -------
    TrajectoryModel

    Raises
    ------
    DemonstrationError
        On an empty or malformed demo set.
    ValueError
        On an unknown method or invalid parameter.
    """
    method = method.lower()
    if method not in METHODS:
        raise ValueError(f"unknown LOPAL method '{method}'; expected one of {METHODS}")
    demos = check_demos(demos)
    if dt is not None and not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number, got {dt}")
    if not performance_bandwidth >= 0:
        raise ValueError(f"performance_bandwidth must be >= 0, got {performance_bandwidth}")
    if not 0.0 <= l_th <= 1.0:
        raise ValueError(f"l_th must lie in [0, 1], got {l_th}")
    if not cutoff_hz > 0:
        raise ValueError(f"cutoff_hz must be positive, got {cutoff_hz}")
    if n_samples == "auto":
        n_samples = default_n_samples([len(d) for d in demos])
    aligned = align_demonstrations(demos, n_samples, q=q, rotation_length=rotation_length)
    n_demos, n_samples, pose_dim = aligned.poses.shape
    phi = np.broadcast_to(aligned.phase, (n_demos, n_samples))
    if method in ("lp-gmr", "lp-gmr+i"):
        columns = [phi[..., None], aligned.performance[..., None], aligned.poses]
    else:
        columns = [phi[..., None], aligned.poses]
    data = np.concatenate(columns, axis=-1).reshape(n_demos * n_samples, -1)
    if method == "p-gmr":
        keep = aligned.penalties.reshape(-1) <= prune_threshold
        if keep.sum() < 2:
            warnings.warn("p-gmr: every sample is penalized; fitting all samples instead "
                          "(the result is plain GMR)", DegenerateDataWarning, stacklevel=3)
        else:
            data = data[keep]
    if n_components == "auto":
        n_components = min(default_n_components(n_samples), data.shape[0])
    gmm = fit_gmm(data, n_components, reg_covar=reg_covar, random_state=random_state,
                  n_init=n_init)
    durations = [len(d) * (dt if dt is not None else (d.dt or DEFAULT_DT)) for d in demos]
    return TrajectoryModel(method=method, gmm=gmm, pose_dim=pose_dim,
                           duration=float(np.mean(durations)),
                           performance_bandwidth=float(performance_bandwidth), l_th=float(l_th),
                           cutoff_hz=float(cutoff_hz), rotation_length=float(rotation_length))


def _register() -> None:
    for name in METHODS:
        def fit_fn(demos, _name=name, **params):
            return fit_trajectory_model(demos, _name, **params)
        fit_fn.__name__ = f"fit_{name.replace('-', '_').replace('+', '_')}"
        fit_fn.__doc__ = f"Fit '{name}'; see :func:`lopal.methods.fit_trajectory_model`."
        register_method(name, fit_fn, overwrite=True)


_register()
