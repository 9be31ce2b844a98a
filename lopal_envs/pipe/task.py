"""The pipe-tracing task: pipe geometry, supports, contact penalty, quality and progress.

Everything here is plain numpy over the pipe's centerline (no simulator), so that
``pose_penalties`` can score generated references without running PyBullet. The
simulator builds its collision shapes from the same :class:`PipeGeometry`.

Conventions: world frame with the robot base at the origin, z up, table at z = 0. A
pipe is a polyline ``centerline (S + 1, 3)`` resampled at ``SPACING`` metres; a probe
pose is ``[x, y, z, rx, ry, rz]`` with the *centre of the probe's tip sphere* as the
position. Contact is a property of the tip position alone: the tip sphere touches the
pipe when the distance from its centre to the pipe axis is within ``contact_tolerance``
of ``PIPE_RADIUS + TIP_RADIUS``. The continuous quality (:meth:`PipeGeometry.quality`)
is a function of the same gap.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from lopal_envs.quality import edge_quality

# scipy.interpolate (0.3 s) is imported in make_centerline, its only user, so that
# importing lopal_envs.pipe (lopal-teach --help) does not pay for it.

__all__ = [
    "CONTACT_TOLERANCE",
    "PIPE_RADIUS",
    "PipeGeometry",
    "Support",
    "TIP_RADIUS",
    "make_centerline",
    "validate_centerline",
]

PIPE_RADIUS = 0.011  # 22 mm outer diameter copper pipe (EN 1057 size 22 x 1)
TIP_RADIUS = 0.008  # rounded probe tip (sphere radius of fr3_probe in the URDF)
CONTACT_TOLERANCE = 0.002  # gap (m) still counted as contact: sensor compliance + noise
SPACING = 0.005  # resampling step of the centerline (m)
RECENT_PROJECTIONS = 64  # single-point projections remembered (more than any reaction delay)
SHOULDER = np.array([0.0, 0.0, 0.333])  # FR3 joint-2 axis height: reach is measured from here
MAX_REACH = 0.78  # FR3 reach is 855 mm at the flange; keep 78 cm for the tip with a tilted probe
MIN_HEIGHT = 0.08  # centerline above the table (m): room for the probe under bends
MAX_TURN_DEG = 60.0  # sharpest corner allowed between consecutive centerline segments
SUPPORT_RADIUS = 0.008
SUPPORT_OFFSET = 0.03  # horizontal distance from the pipe axis to a support post's axis
SUPPORT_ABOVE = 0.05  # how far a post rises above the pipe axis


@dataclass(frozen=True)
class Support:
    """A support post: a vertical cylinder beside the pipe plus a bracket to the pipe.

    Attributes
    ----------
    base : ndarray, shape (3,)
        Bottom centre of the post (on the table).
    height : float
        Post length (m).
    bracket_start, bracket_end : ndarray, shape (3,)
        Ends of the horizontal bracket from the post to the pipe axis.
    """

    base: np.ndarray
    height: float
    bracket_start: np.ndarray
    bracket_end: np.ndarray


def make_centerline(seed: int) -> np.ndarray:
    """A smooth inclined pipe centerline in front of the robot, from an integer seed.

    The pipe runs roughly along y (about 45-60 cm long), rises 10-18 cm from start to
    end (the paper's inclined mounting) and bends sideways in x.

    Parameters
    ----------
    seed : int

    Returns
    -------
    ndarray, shape (K, 3)
        Control points, to be passed to :class:`PipeGeometry` (which resamples them).
    """
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"pipe seed must be an int, got {type(seed).__name__}")
    rng = np.random.default_rng(int(seed))
    n = 7
    t = np.linspace(0.0, 1.0, n)
    half = rng.uniform(0.22, 0.28)
    y = np.linspace(-half, half, n) * rng.choice([-1.0, 1.0])
    x = rng.uniform(0.46, 0.52) + rng.uniform(-0.06, 0.06) * np.sin(np.pi * t) \
        + rng.uniform(-0.025, 0.025) * np.sin(2 * np.pi * t)
    z0 = rng.uniform(0.16, 0.20)
    z = z0 + rng.uniform(0.10, 0.18) * t + rng.uniform(-0.02, 0.02) * np.sin(np.pi * t)
    control = np.stack([x, y, z], axis=1)
    dense_t = np.linspace(0.0, 1.0, 60)
    from scipy.interpolate import CubicSpline

    return CubicSpline(t, control, bc_type="natural")(dense_t)


def validate_centerline(points) -> np.ndarray:
    """Check a user-given pipe centerline and return it as float64.

    Parameters
    ----------
    points : array_like, shape (K, 3)
        Polyline nodes from the pipe's start to its end, in metres, world frame.

    Returns
    -------
    ndarray, shape (K', 3)
        The points, with exact consecutive duplicates removed.

    Raises
    ------
    ValueError
        Naming what is wrong: shape, non-finite values, fewer than 2 distinct points,
        length outside [0.1, 1.5] m, points out of the robot's reach or too low, or a
        corner sharper than ``MAX_TURN_DEG``.
    """
    try:
        arr = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"pipe centerline must be a numeric (K, 3) array ({exc})") from exc
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"pipe centerline must have shape (K, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("pipe centerline contains NaN or inf")
    keep = np.ones(len(arr), dtype=bool)
    keep[1:] = np.linalg.norm(np.diff(arr, axis=0), axis=1) > 1e-9
    arr = arr[keep]
    if len(arr) < 2:
        raise ValueError("pipe centerline needs at least 2 distinct points")
    seg = np.diff(arr, axis=0)
    length = float(np.linalg.norm(seg, axis=1).sum())
    if not 0.1 <= length <= 1.5:
        raise ValueError(f"pipe centerline length {length:.3f} m is outside [0.1, 1.5] m")
    reach = np.linalg.norm(arr - SHOULDER, axis=1)
    if np.any(reach > MAX_REACH):
        i = int(np.argmax(reach))
        raise ValueError(
            f"pipe centerline point {i} {arr[i].round(3).tolist()} is {reach[i]:.3f} m from "
            f"the robot's shoulder, beyond its reach of {MAX_REACH} m")
    if np.any(np.linalg.norm(arr[:, :2], axis=1) < 0.25):
        i = int(np.argmin(np.linalg.norm(arr[:, :2], axis=1)))
        raise ValueError(f"pipe centerline point {i} is closer than 0.25 m to the robot base axis")
    if np.any(arr[:, 2] < MIN_HEIGHT):
        i = int(np.argmin(arr[:, 2]))
        raise ValueError(
            f"pipe centerline point {i} is at z = {arr[i, 2]:.3f} m, below {MIN_HEIGHT} m")
    unit = seg / np.linalg.norm(seg, axis=1, keepdims=True)
    cos_turn = np.clip(np.sum(unit[1:] * unit[:-1], axis=1), -1.0, 1.0)
    if cos_turn.size and np.degrees(np.arccos(cos_turn.min())) > MAX_TURN_DEG:
        i = int(np.argmin(cos_turn)) + 1
        raise ValueError(
            f"pipe centerline turns by {np.degrees(np.arccos(cos_turn.min())):.1f} deg at "
            f"point {i}, more than {MAX_TURN_DEG} deg")
    return arr


def _resample(points: np.ndarray, spacing: float) -> np.ndarray:
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    n = max(2, int(np.ceil(arc[-1] / spacing)) + 1)
    s = np.linspace(0.0, arc[-1], n)
    return np.stack([np.interp(s, arc, points[:, k]) for k in range(3)], axis=1)


class PipeGeometry:
    """A pipe: resampled centerline, arc length, supports, contact and projection queries.

    Parameters
    ----------
    centerline : array_like, shape (K, 3)
        Validated with :func:`validate_centerline`, then resampled every ``SPACING`` m.
    support_fractions : sequence of float, optional
        Arc-length fractions of the support posts; default two, at 1/3 and 2/3.
    support_sides : sequence of float, optional
        +1 puts a post on the robot's side of the pipe, -1 on the far side.
    contact_tolerance : float
        See the module docstring.

    Attributes
    ----------
    points : ndarray, shape (S + 1, 3)
    arc : ndarray, shape (S + 1,)
        Cumulative arc length at each point; ``length = arc[-1]``.
    supports : list of Support
    """

    def __init__(self, centerline, support_fractions=(1 / 3, 2 / 3), support_sides=None,
                 contact_tolerance: float = CONTACT_TOLERANCE):
        self.points = _resample(validate_centerline(centerline), SPACING)
        self._recent = {}  # position bytes -> (distance, arc), see project_point
        seg = np.diff(self.points, axis=0)
        self._seg_start = self.points[:-1]
        self._seg = seg
        self._seg_len2 = np.sum(seg * seg, axis=1)
        self._seg_norm = np.sqrt(self._seg_len2)
        self.arc = np.concatenate([[0.0], np.cumsum(self._seg_norm)])
        self._arc_list = self.arc.tolist()
        self._unit = seg / self._seg_norm[:, None]
        top = np.array([0.0, 0.0, 1.0]) - self._unit[:, 2:3] * self._unit
        self._top = top / np.linalg.norm(top, axis=1, keepdims=True)
        self.length = float(self.arc[-1])
        if not contact_tolerance > 0:
            raise ValueError("contact_tolerance must be positive")
        self.contact_tolerance = float(contact_tolerance)
        fractions = np.asarray(support_fractions, dtype=np.float64)
        if fractions.ndim != 1 or np.any((fractions <= 0.05) | (fractions >= 0.95)):
            raise ValueError("support_fractions must be a 1-D sequence of values in (0.05, 0.95)")
        sides = np.ones(len(fractions)) if support_sides is None else np.asarray(support_sides)
        if sides.shape != fractions.shape:
            raise ValueError("support_sides must have one entry per support fraction")
        self.supports = [self._support(f, s) for f, s in zip(fractions, sides, strict=True)]

    # ------------------------------------------------------------------ frames
    def _locate(self, s):
        if isinstance(s, (float, int)):  # scalar fast path (the user calls this at 100 Hz)
            s = min(max(float(s), 0.0), self.length)
            return s, min(max(bisect.bisect_right(self._arc_list, s) - 1, 0), len(self._seg) - 1)
        s = np.clip(s, 0.0, self.length)
        i = np.clip(np.searchsorted(self.arc, s, side="right") - 1, 0, len(self._seg) - 1)
        return s, i

    def at(self, s) -> np.ndarray:
        """Centerline point at arc length ``s`` (clipped to the pipe), shape (..., 3)."""
        s, i = self._locate(s)
        frac = (s - self.arc[i]) / self._seg_norm[i]
        if isinstance(i, int):  # scalar s: no broadcasting needed
            return self._seg_start[i] + frac * self._seg[i]
        return self._seg_start[i] + np.asarray(frac)[..., None] * self._seg[i]

    def tangent(self, s) -> np.ndarray:
        """Unit tangent at arc length ``s``, shape (..., 3)."""
        return self._unit[self._locate(s)[1]]

    def top_normal(self, s) -> np.ndarray:
        """Unit normal of the pipe surface that points most upward, at arc length ``s``."""
        return self._top[self._locate(s)[1]]

    def _support(self, fraction: float, side: float) -> Support:
        s = fraction * self.length
        c, t = self.at(s), self.tangent(s)
        lateral = np.cross(np.array([0.0, 0.0, 1.0]), t)
        lateral /= np.linalg.norm(lateral)
        # +side points towards the robot base (the origin) in the horizontal plane
        if np.dot(lateral[:2], -c[:2]) < 0:
            lateral = -lateral
        post = c + side * SUPPORT_OFFSET * lateral
        return Support(base=np.array([post[0], post[1], 0.0]), height=float(c[2] + SUPPORT_ABOVE),
                       bracket_start=np.array([post[0], post[1], c[2]]), bracket_end=c.copy())

    # ------------------------------------------------------------------ queries
    def project(self, positions) -> tuple[np.ndarray, np.ndarray]:
        """Closest point of the pipe axis to each position.

        Parameters
        ----------
        positions : ndarray, shape (M, 3)

        Returns
        -------
        distance : ndarray, shape (M,)
            Distance from each position to the axis.
        arc : ndarray, shape (M,)
            Arc length of the closest axis point.
        """
        p = np.asarray(positions, dtype=np.float64)
        distance = np.empty(len(p))
        arc = np.empty(len(p))
        chunk = max(1, 200_000 // len(self._seg))  # bounds the (M, S) temporaries
        for lo in range(0, len(p), chunk):
            q = p[lo:lo + chunk, None, :] - self._seg_start
            t = np.einsum("msk,sk->ms", q, self._seg) / self._seg_len2
            t = np.minimum(np.maximum(t, 0.0), 1.0)
            r = q - t[..., None] * self._seg
            d2 = np.einsum("msk,msk->ms", r, r)
            j = d2.argmin(axis=1)
            rows = np.arange(len(j))
            distance[lo:lo + chunk] = np.sqrt(d2[rows, j])
            arc[lo:lo + chunk] = self.arc[j] + t[rows, j] * self._seg_norm[j]
        return distance, arc

    def project_point(self, position) -> tuple[float, float]:
        """:meth:`project` of one position (3,): ``(distance, arc)``, the same bits.

        The env (the tip, every step) and the simulated user (the tip it perceives, a
        reaction delay later) ask for single points: this path skips the batching, and
        the last ``RECENT_PROJECTIONS`` answers are remembered, so the user's query of
        a position the env has projected before costs a dictionary look-up.
        """
        p = np.asarray(position, dtype=np.float64)
        if p.shape != (3,):
            raise ValueError(f"position must have shape (3,), got {p.shape}")
        key = p.tobytes()
        hit = self._recent.get(key)
        if hit is not None:
            return hit
        q = p - self._seg_start
        t = np.einsum("sk,sk->s", q, self._seg) / self._seg_len2
        t = np.minimum(np.maximum(t, 0.0), 1.0)
        r = q - t[:, None] * self._seg
        d2 = np.einsum("sk,sk->s", r, r)
        j = int(d2.argmin())
        hit = self._recent[key] = (math.sqrt(d2[j]), float(self.arc[j] + t[j] * self._seg_norm[j]))
        if len(self._recent) > RECENT_PROJECTIONS:
            del self._recent[next(iter(self._recent))]  # the oldest
        return hit

    def gap(self, positions) -> np.ndarray:
        """Distance (m) between the tip sphere and the pipe surface, negative when inside."""
        return self.project(positions)[0] - (PIPE_RADIUS + TIP_RADIUS)

    def penalties(self, poses) -> np.ndarray:
        """Penalty 1.0 where the probe tip is not in contact with the pipe, else 0.0.

        Parameters
        ----------
        poses : ndarray, shape (M, 6) or (M, 3)
            Tip poses ``[x, y, z, rx, ry, rz]``; only the position is used.

        Returns
        -------
        ndarray, shape (M,)
        """
        poses = np.asarray(poses, dtype=np.float64)
        if poses.ndim != 2 or poses.shape[1] not in (3, 6):
            raise ValueError(f"poses must have shape (M, 6) (or (M, 3)), got {poses.shape}")
        if not np.all(np.isfinite(poses)):
            raise ValueError("poses contain NaN or inf")
        return (self.gap(poses[:, :3]) > self.contact_tolerance).astype(np.float64)

    def gap_quality(self, gap):
        """Quality (1 = perfect) of a tip-surface gap: the distance from the surface.

        :func:`lopal_envs.quality.edge_quality` of ``e = gap - contact_tolerance`` with
        ``w = contact_tolerance``: ``s = clip((gap - tol) / tol, -1, 1)``, ``quality =
        1/2 - 3/4 s + 1/4 s^3``. 1 while the tip touches (gap <= 0; pressing harder is
        not rated: the gap alone is a function of the pose), 0.5 at the penalty's
        boundary (gap = tol, 2 mm by default), 0 from twice it (4 mm). Penalty 1 implies
        quality <= 0.5, penalty 0 quality >= 0.5.

        Parameters
        ----------
        gap : float or ndarray, shape (M,)
            :meth:`gap`, metres.

        Returns
        -------
        float or ndarray, shape (M,)
            In [0, 1].
        """
        tol = self.contact_tolerance
        return edge_quality(gap - tol, tol)

    def quality(self, poses) -> np.ndarray:
        """:meth:`gap_quality` of tip poses (M, 6) or (M, 3): shape (M,)."""
        poses = np.asarray(poses, dtype=np.float64)
        if poses.ndim != 2 or poses.shape[1] not in (3, 6):
            raise ValueError(f"poses must have shape (M, 6) (or (M, 3)), got {poses.shape}")
        if not np.all(np.isfinite(poses)):
            raise ValueError("poses contain NaN or inf")
        return self.gap_quality(self.gap(poses[:, :3]))
