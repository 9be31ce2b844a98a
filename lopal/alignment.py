"""AlignDemonstrations (Algorithm 1): demos of any length -> a common sample count.

Each demonstration is resampled to ``n_samples`` points uniformly spaced in phase, so
that every demo weighs the same in EM whatever its length or speed, and a slow or
paused stretch does not pile up samples. NormalizeData (Algorithm 1) is the
standardization inside :func:`lopal.gmm.fit_gmm`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from lopal.demonstration import Demonstration, DemonstrationError
from lopal.performance import DEFAULT_ROTATION_LENGTH, local_performance, phase
from lopal.rotations import pose_dims, pose_distance, unwrap_rotvecs

__all__ = ["AlignedDemonstrations", "align_demonstrations", "check_demos"]

# Weight of time against distance in the strictly increasing phase used for
# resampling: small enough never to move a sample measurably, large enough that a
# pause (zero distance) still orders its samples by time.
_TIME_EPSILON = 1e-6


@dataclass(frozen=True)
class AlignedDemonstrations:
    """D demonstrations resampled to n samples each, uniformly in phase.

    Parameters
    ----------
    phase : ndarray, shape (n,)
        The common phase grid ``linspace(0, 1, n)``.
    poses : ndarray, shape (D, n, d)
        Rotation vectors (6-D poses) unwrapped onto one continuous branch.
    performance : ndarray, shape (D, n)
        Local performance ``l`` (eq. 1, computed on the original samples).
    penalties : ndarray, shape (D, n)
        Penalties, linearly interpolated (> 0 wherever a penalized sample is adjacent).
    """

    phase: np.ndarray
    poses: np.ndarray
    performance: np.ndarray
    penalties: np.ndarray


def check_demos(demos, q: int = 1,
                rotation_length: float = DEFAULT_ROTATION_LENGTH) -> list[Demonstration]:
    """Validate a demonstration set; returns it as a list.

    A demonstration the method cannot learn from is an error, not a silent result:
    fewer samples than the window of eq. 1 (``2 q + 1``), or a path of zero length
    (every pose the same: the phase, the normalized cumulative pose distance of
    Sec. II-A, cannot advance, and a reference from it would stand still and score
    "no penalty" for any method).

    Parameters
    ----------
    demos : sequence of Demonstration
    q : int
        Half-window of eq. 1; every demo needs at least ``max(2, 2 q + 1)`` samples.
    rotation_length : float
        Metres per radian in the path length of 6-D poses.

    Raises
    ------
    DemonstrationError
        If the set is empty, an item is not a :class:`Demonstration`, one is malformed,
        too short or has zero path length, or pose sizes differ. The message names the
        demo's file (:attr:`Demonstration.source`) where it has one, and its index.
    """
    if isinstance(demos, Demonstration):
        demos = [demos]
    try:
        demos = list(demos)
    except TypeError as exc:
        raise DemonstrationError(f"demos must be a sequence of Demonstration ({exc})") from exc
    if not demos:
        raise DemonstrationError("demos: the demonstration set is empty")
    where = []
    for i, demo in enumerate(demos):
        if not isinstance(demo, Demonstration):
            raise DemonstrationError(
                f"demos[{i}] is a {type(demo).__name__}, not a Demonstration"
            )
        where.append(f"{demo.source} (demos[{i}])" if demo.source else f"demos[{i}]")
        demo.validate(where=where[i])
    first = demos[0].poses.shape[1]
    for i, demo in enumerate(demos):
        if demo.poses.shape[1] != first:  # name the first file that differs
            raise DemonstrationError(f"{where[i]}: poses have {demo.poses.shape[1]} "
                                     f"dimension(s), {where[0]} has {first}: pose sizes "
                                     "differ")
    min_samples = max(2, 2 * int(q) + 1)
    for demo, name in zip(demos, where, strict=True):
        if len(demo) < min_samples:
            raise DemonstrationError(
                f"{name}: field 'poses' has {len(demo)} samples; needs at least "
                f"{min_samples} (at least 2, and the window 2 q + 1 of eq. 1 with q = {q})")
        steps = pose_distance(demo.poses[1:], demo.poses[:-1], rotation_length)
        scale = max(1.0, float(np.abs(demo.poses).max()))
        if not steps.sum() > 1e-12 * scale:
            raise DemonstrationError(
                f"{name}: field 'poses' has zero path length (all {len(demo)} poses are "
                "the same), so its phase cannot advance")
    return demos


def align_demonstrations(demos: Sequence[Demonstration], n_samples: int, q: int = 3,
                         rotation_length: float = DEFAULT_ROTATION_LENGTH, *,
                         checked: bool = False) -> AlignedDemonstrations:
    """Compute phase and local performance per demo, then resample uniformly in phase.

    Phase is non-decreasing and flat where a demo pauses; for resampling it is made
    strictly increasing as ``(phi + eps t) / (1 + eps)`` with ``t`` the normalized
    sample time and ``eps = 1e-6``, so interpolation is well defined and a pause
    collapses onto its single pose. 6-D orientations are unwrapped, all demos against
    the first demo's first orientation.

    Parameters
    ----------
    demos : sequence of Demonstration
    n_samples : int
        Samples per demo after alignment (>= 2).
    q : int
        Half-window of eq. 1.
    rotation_length : float
        Metres per radian in the phase distance (6-D poses).
    checked : bool
        True: ``demos`` is a list that :func:`check_demos` returned for the same ``q``
        and ``rotation_length`` (as in :func:`lopal.methods.fit_trajectory_model`), so
        it is not validated twice.

    Returns
    -------
    AlignedDemonstrations
    """
    if not checked:
        demos = check_demos(demos, q=q, rotation_length=rotation_length)
    if int(n_samples) != n_samples or n_samples < 2:
        raise ValueError(f"align_demonstrations: n_samples must be an integer >= 2, "
                         f"got {n_samples}")
    n_samples = int(n_samples)
    grid = np.linspace(0.0, 1.0, n_samples)
    _, rotation = pose_dims(demos[0].poses.shape[1])
    start = demos[0].poses[0, rotation] if rotation.size else None
    poses_out, perf_out, pen_out = [], [], []
    for demo in demos:
        poses = demo.poses.copy()
        if rotation.size:
            poses[:, rotation] = unwrap_rotvecs(poses[:, rotation], start=start)
        phi = phase(poses, rotation_length)
        time = np.linspace(0.0, 1.0, len(demo))
        strict = (phi + _TIME_EPSILON * time) / (1.0 + _TIME_EPSILON)
        perf = local_performance(demo.penalties, q)
        poses_out.append(np.column_stack([np.interp(grid, strict, c) for c in poses.T]))
        perf_out.append(np.interp(grid, strict, perf))
        pen_out.append(np.interp(grid, strict, demo.penalties))
    return AlignedDemonstrations(phase=grid, poses=np.stack(poses_out),
                                 performance=np.stack(perf_out), penalties=np.stack(pen_out))
