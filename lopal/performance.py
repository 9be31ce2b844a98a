"""Local performance (eq. 1), the quality it is computed from, and phase (Sec. II-A)."""

from __future__ import annotations

import numpy as np

from lopal.demonstration import DemonstrationError
from lopal.rotations import pose_distance

__all__ = ["DEFAULT_ROTATION_LENGTH", "PERFORMANCE_SOURCES", "local_performance",
           "performance_penalties", "phase"]

#: What eq. 1's ``p`` is read from (:func:`performance_penalties`).
PERFORMANCE_SOURCES = ("penalty", "quality")

# Metres of travel that one radian of end-effector rotation counts for in the phase
# (and in the DS policy's nearest-pose search): a 10 cm lever, the order of a tool.
DEFAULT_ROTATION_LENGTH = 0.1


def local_performance(penalties, q: int) -> np.ndarray:
    """Smoothed local performance ``l`` of every sample (eq. 1).

    With 0-based indices: ``l[n] = 1 - mean(p[max(0, n - q) : min(N - 1, n + q) + 1])``,
    a centred moving average of the penalties over a window of half-width ``q`` that
    shrinks at both ends.

    Parameters
    ----------
    penalties : array_like, shape (N,)
        Binary or continuous penalties in [0, 1].
    q : int
        Half-window size, a positive integer.

    Returns
    -------
    ndarray, shape (N,)
        In [0, 1].

    Raises
    ------
    ValueError
        If ``q`` is not a positive integer, or ``penalties`` is not a non-empty 1-D array
        of finite values in [0, 1].
    """
    if isinstance(q, bool) or not float(q).is_integer() or q < 1:
        raise ValueError(f"local_performance: q must be an integer >= 1, got {q!r}")
    q = int(q)
    p = np.asarray(penalties, dtype=np.float64)
    if p.ndim != 1 or p.size == 0:
        raise ValueError(f"local_performance: penalties must have shape (N,), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("local_performance: penalties contain NaN or inf")
    if np.any(p < 0) or np.any(p > 1):
        raise ValueError("local_performance: penalties must lie in [0, 1]")
    n = p.size
    idx = np.arange(n)
    lo = np.maximum(0, idx - q)
    hi = np.minimum(n - 1, idx + q)
    cumulative = np.r_[0.0, np.cumsum(p)]
    window_mean = (cumulative[hi + 1] - cumulative[lo]) / (hi - lo + 1)
    return np.clip(1.0 - window_mean, 0.0, 1.0)


def performance_penalties(demo, source: str = "penalty") -> np.ndarray:
    """The per-sample ``p`` of eq. 1 of one demonstration.

    Sec. II-A: ``p`` is a binary penalty or a continuous score in [0, 1].

    Parameters
    ----------
    demo : Demonstration
    source : {"penalty", "quality"}
        ``"penalty"``: ``demo.penalties`` as recorded; ``"quality"``: ``p = 1 -
        demo.quality``, the continuous rating as a penalty (1 = worst).

    Returns
    -------
    ndarray, shape (N,)
        In [0, 1].

    Raises
    ------
    DemonstrationError
        ``"quality"`` for a demo recorded without quality (the message names its file).
    ValueError
        On an unknown ``source``.
    """
    if source not in PERFORMANCE_SOURCES:
        raise ValueError(f"performance_source must be one of {PERFORMANCE_SOURCES}, "
                         f"got {source!r}")
    if source == "penalty":
        return demo.penalties
    if demo.quality is None:
        raise DemonstrationError(
            f"{demo.source or 'a demonstration'}: performance_source='quality' needs the "
            "field 'quality' (record it with lopal_envs.rollout, or set it from the env's "
            "pose_quality(poses))")
    return 1.0 - demo.quality


def phase(poses, rotation_length: float = DEFAULT_ROTATION_LENGTH) -> np.ndarray:
    """Phase: normalized cumulative pose distance, from 0 at the first sample to 1.

    Consecutive 6-D poses ``[x, y, z, rx, ry, rz]`` are ``sqrt(|dx|^2 + (rotation_length
    * angle)^2)`` apart, ``angle`` being the minimal rotation between the two
    orientations; other poses are compared by Euclidean distance. Pauses (repeated
    poses) give flat stretches, which is fine for the phase itself (alignment makes it
    strictly increasing, see :func:`lopal.alignment.align_demonstrations`).

    Parameters
    ----------
    poses : array_like, shape (N, d)
    rotation_length : float
        Metres per radian (6-D poses only); 0 ignores orientation.

    Returns
    -------
    ndarray, shape (N,)
        Non-decreasing, ``phi[0] = 0`` and ``phi[-1] = 1``. A trajectory that never
        moves has no distance to normalise: its phase is then uniform in time,
        ``linspace(0, 1, N)``. A single pose has phase ``[0]``.

    Raises
    ------
    ValueError
        On a non-2-D, empty or non-finite ``poses`` or a negative ``rotation_length``.
    """
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[0] == 0 or poses.shape[1] == 0:
        raise ValueError(f"phase: poses must have shape (N, d), N, d >= 1; got {poses.shape}")
    if not np.all(np.isfinite(poses)):
        raise ValueError("phase: poses contain NaN or inf")
    if not rotation_length >= 0:
        raise ValueError(f"phase: rotation_length must be >= 0, got {rotation_length}")
    n = poses.shape[0]
    if n == 1:
        return np.zeros(1)
    steps = pose_distance(poses[1:], poses[:-1], rotation_length)
    cumulative = np.r_[0.0, np.cumsum(steps)]
    if cumulative[-1] <= 0:
        return np.linspace(0.0, 1.0, n)
    return cumulative / cumulative[-1]
