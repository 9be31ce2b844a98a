"""The task part of the car env: a closed road given by its centerline.

A :class:`Track` is built either from an integer seed (a procedurally generated,
CarRacing-like closed loop: random checkpoints around a circle, smoothed with a periodic
spline, with curves of varied sharpness) or from a user's ``(K, 2)`` centerline, which is
validated (enough points, finite, no self-intersection) and used as a closed polyline.

The road is every point within ``track_width / 2`` of the centerline. Per-step queries go
through :meth:`Track.project`, a local walk along the segments from the previous
position: it keeps the arc-length position continuous (a shortcut across the infield or
a reverse lap cannot make it jump) and costs O(1) per step. Arbitrary points are scored
with :meth:`Track.distance`, a k-d tree search followed by an exact segment distance.
"""

from __future__ import annotations

import math

import numpy as np

# scipy.interpolate and scipy.spatial (0.3 s) are imported in the functions that build a
# track, so that importing lopal_envs.car (lopal-collect --help) does not pay for them.

__all__ = ["LOOKAHEAD", "Track", "TrackError", "generate_centerline", "make_track"]

# Distances (m) ahead of the car at which the observation reports the road curvature.
LOOKAHEAD = (0.0, 10.0, 20.0, 35.0, 50.0)
# Generated tracks are resampled to this arc-length spacing (m).
GENERATED_SPACING = 1.0
# Sharpest allowed bend of a generated track (radius, m) and the smallest gap (m, edge to
# edge) between two parts of its road that are far apart along the lap.
MIN_GENERATED_RADIUS = 11.0
MIN_ROAD_GAP = 6.0


class TrackError(ValueError):
    """A centerline that cannot be used as a closed track (the message says why)."""


def _segments_intersect(p, r, q, s):
    """Whether segments p + t r and q + u s (t, u in [0, 1]) meet, vectorized over rows;
    touching at an end point counts (callers leave out neighbouring segments)."""
    cross = r[:, 0] * s[:, 1] - r[:, 1] * s[:, 0]
    qp = q - p
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (qp[:, 0] * s[:, 1] - qp[:, 1] * s[:, 0]) / cross
        u = (qp[:, 0] * r[:, 1] - qp[:, 1] * r[:, 0]) / cross
    return (np.abs(cross) > 1e-12) & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)


def _first_self_intersection(points: np.ndarray):
    """Indices (i, j) of two crossing segments of the closed polyline, or None.

    Candidate pairs come from a k-d tree over segment midpoints (two segments can only
    cross if their midpoints are closer than the longest segment), so this is about
    O(K log K) instead of the O(K^2) all-pairs test.
    """
    k = len(points)
    starts = points
    vecs = np.roll(points, -1, axis=0) - points
    mids = starts + 0.5 * vecs
    reach = float(np.max(np.hypot(vecs[:, 0], vecs[:, 1])))
    from scipy.spatial import cKDTree

    pairs = cKDTree(mids).query_pairs(reach * 1.0001, output_type="ndarray")
    if len(pairs) == 0:
        return None
    i, j = pairs[:, 0], pairs[:, 1]
    adjacent = (np.abs(i - j) == 1) | (np.abs(i - j) == k - 1)
    i, j = i[~adjacent], j[~adjacent]
    hit = _segments_intersect(starts[i], vecs[i], starts[j], vecs[j])
    if np.any(hit):
        first = int(np.argmax(hit))
        return int(min(i[first], j[first])), int(max(i[first], j[first]))
    return None


def _validate_centerline(centerline) -> np.ndarray:
    try:
        points = np.array(centerline, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TrackError(f"track centerline must be a (K, 2) array of numbers ({exc})") from exc
    if points.ndim != 2 or points.shape[1] != 2:
        raise TrackError(f"track centerline must have shape (K, 2), got {points.shape}")
    if not np.all(np.isfinite(points)):
        bad = int(np.argwhere(~np.isfinite(points))[0][0])
        raise TrackError(f"track centerline contains NaN or inf (first at point {bad})")
    # A closed loop given with its first point repeated at the end, and repeated
    # consecutive points, are harmless: drop the zero-length segments they make.
    step = np.hypot(*(np.roll(points, -1, axis=0) - points).T)
    points = points[step > 1e-9]
    if len(points) < 4:
        raise TrackError(
            f"track centerline needs at least 4 distinct points to form a closed loop, "
            f"got {len(points)}"
        )
    crossing = _first_self_intersection(points)
    if crossing is not None:
        raise TrackError(
            f"track centerline is self-intersecting: segment {crossing[0]} crosses "
            f"segment {crossing[1]}"
        )
    return points


def _resample_closed(points: np.ndarray, spacing: float) -> np.ndarray:
    """Periodic cubic spline through ``points``, resampled at even arc length."""
    from scipy.interpolate import splev, splprep

    tck, _ = splprep([points[:, 0], points[:, 1]], s=0.0, per=True, k=3)
    u_dense = np.linspace(0.0, 1.0, 20 * len(points) * 8, endpoint=False)
    dense = np.stack(splev(u_dense, tck), axis=1)
    seg = np.hypot(*(np.roll(dense, -1, axis=0) - dense).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    length = s[-1]
    n = max(int(round(length / spacing)), 8)
    s_new = np.linspace(0.0, length, n, endpoint=False)
    u_closed = np.concatenate([u_dense, [1.0]])
    u_new = np.interp(s_new, s, u_closed)
    return np.stack(splev(u_new, tck), axis=1)


def _turning_curvature(points: np.ndarray) -> np.ndarray:
    """Signed curvature (1/m, left turns positive) at each vertex of a closed polyline:
    the turning angle divided by the mean length of the two adjacent segments."""
    vin = points - np.roll(points, 1, axis=0)
    vout = np.roll(points, -1, axis=0) - points
    heading_in = np.arctan2(vin[:, 1], vin[:, 0])
    heading_out = np.arctan2(vout[:, 1], vout[:, 0])
    turn = (heading_out - heading_in + np.pi) % (2 * np.pi) - np.pi
    mean_len = 0.5 * (np.hypot(*vin.T) + np.hypot(*vout.T))
    return turn / mean_len


def generate_centerline(seed: int, *, n_checkpoints: int = 12, radius: float = 90.0,
                        track_width: float = 10.0, max_tries: int = 200) -> np.ndarray:
    """A procedurally generated closed centerline, CarRacing-like.

    Checkpoints at jittered angles around a circle with random radii in
    ``[radius / 3, radius]`` are joined by a periodic cubic spline and resampled every
    ``GENERATED_SPACING`` m. Candidates whose sharpest bend is tighter than
    ``MIN_GENERATED_RADIUS`` or whose road would touch itself are rejected and redrawn
    from the same generator, so the result depends on ``seed`` only.

    Returns
    -------
    ndarray, shape (K, 2)
        Counter-clockwise loop, starting in the middle of its longest straight-ish part.
    """
    rng = np.random.default_rng(seed)
    for _ in range(max_tries):
        base = 2 * np.pi * np.arange(n_checkpoints) / n_checkpoints
        angles = base + rng.uniform(0.0, 0.8 * 2 * np.pi / n_checkpoints, n_checkpoints)
        radii = rng.uniform(radius / 3, radius, n_checkpoints)
        checkpoints = np.stack([radii * np.cos(angles), radii * np.sin(angles)], axis=1)
        points = _resample_closed(checkpoints, GENERATED_SPACING)
        curvature = _turning_curvature(points)
        if np.max(np.abs(curvature)) > 1.0 / MIN_GENERATED_RADIUS:
            continue
        if _first_self_intersection(points) is not None:
            continue
        # No two parts of the road (far apart along the lap) may come closer than the
        # road width plus a gap: the penalty must be unambiguous.
        n = len(points)
        from scipy.spatial import cKDTree

        pairs = cKDTree(points).query_pairs(track_width + MIN_ROAD_GAP, output_type="ndarray")
        if len(pairs):
            gap = np.abs(pairs[:, 0] - pairs[:, 1])
            along = np.minimum(gap, n - gap) * GENERATED_SPACING
            if np.any(along > 3.0 * (track_width + MIN_ROAD_GAP)):
                continue
        # Start where the road is straightest over the next 60 m (a start line).
        window = int(60.0 / GENERATED_SPACING)
        bend = np.abs(curvature)
        ahead = np.array([bend.take(range(i, i + window), mode="wrap").sum() for i in range(n)])
        return np.roll(points, -int(np.argmin(ahead)), axis=0)
    raise TrackError(f"could not generate a valid track from seed {seed} in {max_tries} tries")


class Track:
    """A closed road: centerline polyline of K vertices, half width, and queries.

    Parameters
    ----------
    centerline : array_like, shape (K, 2)
        Vertices of the closed polyline (the last one connects to the first), metres.
    track_width : float
        Road width in metres; the road is every point within ``track_width / 2`` of the
        centerline.

    Attributes
    ----------
    centerline : ndarray, shape (K, 2)
    length : float
        Lap length along the centerline, metres.
    s_vertex : ndarray, shape (K,)
        Arc length at each vertex.
    heading : ndarray, shape (K,)
        Direction of segment i (vertex i to i + 1), radians.
    curvature : ndarray, shape (K,)
        Signed curvature at each vertex, 1/m (left turns positive).
    """

    def __init__(self, centerline, track_width: float = 10.0):
        track_width = float(track_width)
        if not math.isfinite(track_width) or track_width <= 0:
            raise TrackError(f"track_width must be a positive number, got {track_width}")
        points = _validate_centerline(centerline)
        self.centerline = points
        self.track_width = track_width
        self.half_width = 0.5 * track_width
        vecs = np.roll(points, -1, axis=0) - points
        seg_len = np.hypot(vecs[:, 0], vecs[:, 1])
        self.n = len(points)
        self.seg_len = seg_len
        self.s_vertex = np.concatenate([[0.0], np.cumsum(seg_len)[:-1]])
        self.length = float(np.sum(seg_len))
        self.heading = np.arctan2(vecs[:, 1], vecs[:, 0])
        self.curvature = _turning_curvature(points)
        lo, hi = points.min(axis=0), points.max(axis=0)
        self.bounds = (lo, hi)
        # curvature at each LOOKAHEAD distance from each vertex, for the observation
        ahead = np.stack([
            np.searchsorted(self.s_vertex, (self.s_vertex + d) % self.length, side="right") - 1
            for d in LOOKAHEAD
        ], axis=1)
        self.curvature_ahead = self.curvature[ahead]
        # Plain Python lists: per-step indexing of a list is several times faster than
        # indexing numpy arrays with Python ints.
        self._sx = points[:, 0].tolist()
        self._sy = points[:, 1].tolist()
        self._dx = vecs[:, 0].tolist()
        self._dy = vecs[:, 1].tolist()
        self._inv_len2 = (1.0 / seg_len**2).tolist()
        self._seg_len = seg_len.tolist()
        self._s_vertex = self.s_vertex.tolist()
        self._heading = self.heading.tolist()
        self._curv_ahead = [tuple(row) for row in self.curvature_ahead.tolist()]
        # Dense samples (<= 0.5 m apart) with their segment, for global distance queries.
        per_seg = np.maximum(np.ceil(seg_len / 0.5).astype(int), 1)
        seg_id = np.repeat(np.arange(self.n), per_seg)
        frac = np.concatenate([np.arange(m) / m for m in per_seg])
        dense = points[seg_id] + frac[:, None] * vecs[seg_id]
        self._dense_seg = seg_id
        from scipy.spatial import cKDTree

        self._tree = cKDTree(dense)
        self._build_grid(dense, seg_id)

    def _build_grid(self, dense: np.ndarray, seg_id: np.ndarray, cell: float = 2.0,
                    reach: float = 40.0) -> None:
        """Classify square cells around the road for :meth:`is_off_road`.

        A cell whose centre is nearer than ``half_width - cell / sqrt(2)`` to the
        centerline lies on the road entirely, one farther than ``half_width + cell /
        sqrt(2)`` off it entirely; the rest straddle an edge and keep the segments that
        can be nearest to a point inside them.
        """
        lo = self.bounds[0] - self.half_width - reach
        hi = self.bounds[1] + self.half_width + reach
        shape = np.ceil((hi - lo) / cell).astype(int)
        gx, gy = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
        centres = lo + (np.stack([gx.ravel(), gy.ravel()], axis=1) + 0.5) * cell
        dist = self.distance(centres)
        half_diag = cell / math.sqrt(2.0) + 0.01  # + slack for rounding
        # 0: on the road, 1: off the road, else an index into _cell_segments
        code = np.where(dist < self.half_width - half_diag, 0, 1).astype(np.int64)
        edge = np.flatnonzero(np.abs(dist - self.half_width) <= half_diag)
        # any point of the cell is within half_diag of its centre, so its nearest
        # segment passes within dist + 2 half_diag (+ 0.25 m of dense sampling) of it
        radius = dist[edge] + 2 * half_diag + 0.25
        neighbours = self._tree.query_ball_point(centres[edge], radius)
        self._cell_segments = [None, None]
        for k, idx in zip(edge, neighbours, strict=True):
            code[k] = len(self._cell_segments)
            self._cell_segments.append(tuple(np.unique(seg_id[idx]).tolist()))
        self._grid = code.reshape(shape).tolist()
        # every point of a cell is at least this far from the centerline
        self._grid_near = np.maximum(dist - half_diag, 0.0).reshape(shape).tolist()
        self._grid_reach = reach
        self._grid_lo = lo.tolist()
        self._grid_shape = shape.tolist()
        self._grid_cell = cell

    # ----------------------------------------------------------------- queries
    def project(self, j: int, x: float, y: float):
        """Walk from segment ``j`` (an unwrapped index: laps add ``K``) to the local
        projection of the point ``(x, y)``.

        Returns
        -------
        j : int
            Unwrapped segment index of the projection.
        s : float
            Continuous arc length of the projection (``j // K`` laps plus the position
            within the lap), metres: negative behind the start, >= ``length`` after a lap.
        offset : float
            Signed distance from the projection (left of the road direction positive).
        """
        n = self.n
        sx, sy, dx, dy, inv = self._sx, self._sy, self._dx, self._dy, self._inv_len2
        for _ in range(n):
            i = j % n
            t = ((x - sx[i]) * dx[i] + (y - sy[i]) * dy[i]) * inv[i]
            if t > 1.0:
                j += 1
                continue
            if t < 0.0:
                p = (j - 1) % n
                tp = ((x - sx[p]) * dx[p] + (y - sy[p]) * dy[p]) * inv[p]
                if tp < 1.0:
                    j -= 1
                    continue
                t = 0.0
            break
        i = j % n
        ex = x - sx[i] - t * dx[i]
        ey = y - sy[i] - t * dy[i]
        dist = math.hypot(ex, ey)
        # Inside a bend the next segment may be nearer although this one still covers
        # the point: move on so that the lateral offset is the true local one.
        q = (j + 1) % n
        tq = ((x - sx[q]) * dx[q] + (y - sy[q]) * dy[q]) * inv[q]
        if 0.0 <= tq <= 1.0:
            fx = x - sx[q] - tq * dx[q]
            fy = y - sy[q] - tq * dy[q]
            dq = math.hypot(fx, fy)
            if dq < dist:
                j, i, t, ex, ey, dist = j + 1, q, tq, fx, fy, dq
        s = (j // n) * self.length + self._s_vertex[i] + t * self._seg_len[i]
        offset = dist if dx[i] * ey - dy[i] * ex >= 0.0 else -dist
        return j, s, offset

    def is_off_road(self, x: float, y: float) -> bool:
        """Exact off-road test of one point, in O(1) (a lookup grid, then at most the
        few segments near a road edge)."""
        i = int((x - self._grid_lo[0]) // self._grid_cell)
        j = int((y - self._grid_lo[1]) // self._grid_cell)
        if not (0 <= i < self._grid_shape[0] and 0 <= j < self._grid_shape[1]):
            return True
        code = self._grid[i][j]
        if code < 2:
            return code == 1
        sx, sy, dx, dy, inv = self._sx, self._sy, self._dx, self._dy, self._inv_len2
        limit = self.half_width * self.half_width
        for k in self._cell_segments[code]:
            t = ((x - sx[k]) * dx[k] + (y - sy[k]) * dy[k]) * inv[k]
            t = 0.0 if t < 0.0 else 1.0 if t > 1.0 else t
            ex = x - sx[k] - t * dx[k]
            ey = y - sy[k] - t * dy[k]
            if ex * ex + ey * ey <= limit:
                return False
        return True

    def may_be_within(self, x: float, y: float, radius: float) -> bool:
        """False only if the point is certainly farther than ``radius`` (<= 40 m beyond
        the road's edge) from the centerline: an O(1) lookup in the grid of
        :meth:`is_off_road`, a prefilter for the exact (k-d tree) query."""
        i = int((x - self._grid_lo[0]) // self._grid_cell)
        j = int((y - self._grid_lo[1]) // self._grid_cell)
        if not (0 <= i < self._grid_shape[0] and 0 <= j < self._grid_shape[1]):
            return radius > self.half_width + self._grid_reach
        return self._grid_near[i][j] <= radius

    def nearest_segment(self, x: float, y: float) -> int:
        """Index of the segment nearest to the point (global search, k-d tree)."""
        return int(self._dense_seg[self._tree.query((x, y))[1]])

    def distance(self, points) -> np.ndarray:
        """Exact distance from each point to the centerline polyline.

        Parameters
        ----------
        points : array_like, shape (M, 2)

        Returns
        -------
        ndarray, shape (M,)
        """
        points = np.asarray(points, dtype=np.float64)
        _, nearest = self._tree.query(points)
        seg = self._dense_seg[nearest]
        best = np.full(len(points), np.inf)
        # the nearest dense sample lies on the nearest segment or one next to it
        for shift in (-1, 0, 1):
            i = (seg + shift) % self.n
            start = self.centerline[i]
            vec = np.roll(self.centerline, -1, axis=0)[i] - start
            t = np.einsum("ij,ij->i", points - start, vec) / np.einsum("ij,ij->i", vec, vec)
            proj = start + np.clip(t, 0.0, 1.0)[:, None] * vec
            best = np.minimum(best, np.hypot(*(points - proj).T))
        return best

    def off_road(self, points) -> np.ndarray:
        """Whether each point lies off the road, shape (M,) bool."""
        return self.distance(points) > self.half_width

    def point_at(self, s) -> np.ndarray:
        """Centerline point(s) at arc length ``s`` (wrapped to the lap), shape (..., 2)."""
        s = np.asarray(s, dtype=np.float64) % self.length
        i = np.searchsorted(self.s_vertex, s, side="right") - 1
        t = (s - self.s_vertex[i]) / self.seg_len[i]
        nxt = (i + 1) % self.n
        return self.centerline[i] + t[..., None] * (self.centerline[nxt] - self.centerline[i])

    def heading_at(self, s) -> np.ndarray:
        """Direction (radians) of the centerline at arc length ``s`` (wrapped)."""
        s = np.asarray(s, dtype=np.float64) % self.length
        return self.heading[np.searchsorted(self.s_vertex, s, side="right") - 1]


def make_track(track, track_width: float = 10.0) -> Track:
    """A :class:`Track` from an int seed (generated) or a ``(K, 2)`` centerline."""
    if isinstance(track, Track):
        return track
    if isinstance(track, (int, np.integer)) and not isinstance(track, bool):
        if track < 0:  # numpy's SeedSequence would say "expected non-negative integer"
            raise TrackError(f"track must be an int seed >= 0 or a (K, 2) centerline "
                             f"array, got {track!r}")
        return Track(generate_centerline(int(track), track_width=track_width), track_width)
    if isinstance(track, (str, bytes, bool)) or track is None:
        raise TrackError(
            f"track must be an int seed or a (K, 2) centerline array, got {track!r}"
        )
    return Track(track, track_width)
