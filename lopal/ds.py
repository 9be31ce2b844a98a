"""Executing a reference with an autonomous dynamical system (Sec. III-B): eq. 5 and 6."""

from __future__ import annotations

import math

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from lopal.demonstration import Reference
from lopal.performance import DEFAULT_ROTATION_LENGTH
from lopal.rotations import _e_rot_floats, _nearest_equivalent, pose_dims

__all__ = ["DSPolicy", "check_policy_params", "speed_scale"]

# scipy.spatial (cKDTree, 0.1-0.2 s) is imported in DSPolicy.__init__, so that `import lopal`
# (every CLI and worker process) does not pay for it.

# Table I (Franka Research 3 at 1 kHz).
K_DS_TRANSLATION = 47.0
K_DS_ROTATION = 27.0
DELTA = 45
S_MIN = 0.4


def _check_speed_params(delta, s_min):
    if isinstance(delta, bool) or not float(delta).is_integer() or delta < 0:
        raise ValueError(f"delta must be a non-negative integer, got {delta!r}")
    if not 0.0 <= s_min <= 1.0:
        raise ValueError(f"s_min must lie in [0, 1], got {s_min}")


def check_policy_params(k_ds_translation: float = K_DS_TRANSLATION,
                        k_ds_rotation: float = K_DS_ROTATION, delta: int = DELTA,
                        s_min: float = S_MIN, search_window="auto",
                        rotation_length: float = DEFAULT_ROTATION_LENGTH) -> None:
    """Raise ``ValueError`` naming the first value :class:`DSPolicy` (eq. 5-6) refuses.

    Needs no reference: a command line checks its options with it before any unit runs.
    """
    _check_speed_params(delta, s_min)
    for name, value in (("k_ds_translation", k_ds_translation),
                        ("k_ds_rotation", k_ds_rotation),
                        ("rotation_length", rotation_length)):
        if not (np.isfinite(value) and value >= 0):
            raise ValueError(f"DSPolicy: {name} must be a non-negative number, got {value}")
    window_ok = search_window in ("auto", None) or (
        isinstance(search_window, (int, float, np.integer, np.floating))
        and not isinstance(search_window, bool) and float(search_window).is_integer()
        and search_window >= 1)
    if not window_ok:
        raise ValueError(f"DSPolicy: search_window must be a positive integer, "
                         f"'auto' or None, got {search_window!r}")


def speed_scale(l_ref, j: int, delta: int = DELTA, s_min: float = S_MIN) -> float:
    """Speed scale of the reference twist (eq. 6).

    ``s = s_min + (1 - s_min) min(clip(l_ref[j : min(j + delta, M - 1) + 1], 0, 1))``
    (0-based): the lowest performance in a lookahead window of ``delta`` samples.

    Parameters
    ----------
    l_ref : array_like, shape (M,)
        Reference performance (eq. 2), unclipped.
    j : int
        Index of the current reference sample, ``0 <= j < M``.
    delta : int
        Lookahead window, samples (0: the current sample only).
    s_min : float
        Minimum scale, in [0, 1].

    Returns
    -------
    float
        In ``[s_min, 1]``.
    """
    l_ref = np.asarray(l_ref, dtype=np.float64)
    if l_ref.ndim != 1 or l_ref.size == 0 or not np.all(np.isfinite(l_ref)):
        raise ValueError("speed_scale: l_ref must be a non-empty finite array of shape (M,)")
    _check_speed_params(delta, s_min)
    m = l_ref.size
    if not (float(j).is_integer() and 0 <= j < m):
        raise ValueError(f"speed_scale: j must be an index in [0, {m - 1}], got {j!r}")
    j = int(j)
    window = np.clip(l_ref[j:min(j + int(delta), m - 1) + 1], 0.0, 1.0)
    return float(s_min + (1.0 - s_min) * window.min())


def _speed_scales(l_ref: np.ndarray, delta: int, s_min: float) -> np.ndarray:
    """eq. 6 for every j at once (a sliding minimum over the padded performance)."""
    clipped = np.clip(l_ref, 0.0, 1.0)
    padded = np.r_[clipped, np.full(int(delta), np.inf)]
    window_min = sliding_window_view(padded, int(delta) + 1).min(axis=1)
    return s_min + (1.0 - s_min) * window_min


class DSPolicy:
    """Track a :class:`~lopal.Reference` with the dynamical system of eq. 5.

    ``twist_d = K_DS [x_ref,j - x ; e_rot(gamma_ref,j, gamma)] + s twist_ref,j`` with
    ``s`` from eq. 6 and ``j`` the reference sample nearest to the current pose.

    Nearest-sample search. The first :meth:`act` after :meth:`reset` searches the whole
    reference with a k-d tree (built once); where several samples are about as near
    (a closed loop's start and end, a path crossing itself) the earliest one is taken.
    Afterwards the search covers only ``search_window`` samples starting at the last
    index, so progress is monotonic and never jumps back to an earlier pass nor ahead to
    a later one; ``search_window=None`` searches the whole tree every step instead
    (the paper's plain rule). For 6-D poses the distance is ``sqrt(|dx|^2 +
    (rotation_length * d_rot)^2)`` with the current rotation vector moved onto the
    reference's branch first.

    Parameters
    ----------
    reference : Reference
    k_ds_translation : float
        Translational stiffness ``k_DS,t`` (1/s), also used for every component of a pose
        without orientation.
    k_ds_rotation : float
        Rotational stiffness ``k_DS,r`` (1/s), 6-D poses.
    delta : int
        Lookahead of eq. 6, reference samples.
    s_min : float
        Minimum speed scale of eq. 6.
    use_speed_scale : bool
        False fixes ``s = 1``.
    search_window : int, "auto" or None
        Samples searched ahead of the last index; "auto" (the default) is
        ``max(10, M // 20)``, a deviation from eq. 5 that keeps progress monotonic.
        None: the nearest sample of the whole reference every step (k-d tree), eq. 5
        and Algorithm 2 as the paper writes them; a pose pushed onto another part of
        the path (a correction, a closed loop's end near its start) then jumps there.
        Measured (docs/fidelity.md): None drives held-out car tracks a little better
        with one demo, but in the pipe's teaching study P-GMR's autonomous execution
        falls from 85 % to 52 % of the pipe with it.
    rotation_length : float
        Metres per radian in the nearest-sample distance (6-D poses).

    Attributes
    ----------
    action_mode : str
        ``"twist"``.
    index : int
        The last nearest reference sample ``j`` (0 before the first :meth:`act`).
    speed_scale : float
        The last ``s``.
    finished : bool
        ``index`` is the last sample. The feed-forward term keeps pushing there, so a
        pose held at the end settles ``twist_ref / K_DS`` past it: stop when finished.
    """

    action_mode = "twist"

    def __init__(self, reference: Reference, k_ds_translation: float = K_DS_TRANSLATION,
                 k_ds_rotation: float = K_DS_ROTATION, delta: int = DELTA,
                 s_min: float = S_MIN, use_speed_scale: bool = True,
                 search_window="auto", rotation_length: float = DEFAULT_ROTATION_LENGTH):
        if not isinstance(reference, Reference):
            raise TypeError(f"DSPolicy: reference must be a Reference, got "
                            f"{type(reference).__name__}")
        check_policy_params(k_ds_translation, k_ds_rotation, delta, s_min, search_window,
                            rotation_length)
        m, d = reference.poses.shape
        if search_window == "auto":
            search_window = max(10, m // 20)
        self.reference = reference
        self.search_window = None if search_window is None else int(search_window)
        self._position, self._rotation = pose_dims(d)
        # A slice (a view, not a fancy-index copy): act() runs every control step.
        self._rot = slice(3, 6) if self._rotation.size else None
        self._dim = d
        self._gain = np.full(d, float(k_ds_translation))
        self._gain[self._rotation] = k_ds_rotation
        self._rotation_length = float(rotation_length)
        self._poses = reference.poses
        self._twist = reference.twist
        # Reference orientations as Python floats, for the per-step scalar rotation maths.
        self._ref_rotations = (self._poses[:, 3:6].tolist() if self._rot is not None
                               else None)
        self._keys = self._poses.copy()
        self._keys[:, self._rotation] *= self._rotation_length
        from scipy.spatial import cKDTree

        self._tree = cKDTree(self._keys)
        steps = np.linalg.norm(np.diff(self._keys, axis=0), axis=1)
        # Distances within this of the nearest count as a tie (closed loops, crossings).
        self._tie = float(np.median(steps))
        self._scales = (_speed_scales(reference.performance, delta, s_min)
                        if use_speed_scale else np.ones(m))
        self.reset()

    @property
    def finished(self) -> bool:
        """The last nearest sample is the reference's end (Algorithm 2 runs while j < M)."""
        return self.index == len(self.reference) - 1

    def reset(self) -> None:
        """Forget the progress along the reference (call at the start of an episode)."""
        self.index = 0
        self.speed_scale = float(self._scales[0])
        self._searched = False

    def _key(self, pose: np.ndarray, j: int) -> np.ndarray:
        if self._rot is None:
            return pose
        x, y, z, rx, ry, rz = pose.tolist()
        length = self._rotation_length
        gx, gy, gz = _nearest_equivalent(rx, ry, rz, *self._ref_rotations[j])
        return np.array([x, y, z, length * gx, length * gy, length * gz])

    def _nearest(self, pose: np.ndarray) -> int:
        if self._searched and self.search_window is not None:
            lo = self.index
            window = self._keys[lo:lo + self.search_window]
            diff = window - self._key(pose, lo)
            return lo + int(np.argmin(np.einsum("ij,ij->i", diff, diff)))
        key = self._key(pose, self.index)
        distance, j = self._tree.query(key)
        if not self._searched:
            # Samples about as near form runs of consecutive indices, one per pass of
            # the path near the pose; take the nearest sample of the earliest pass.
            ties = np.sort(self._tree.query_ball_point(key, distance + self._tie))
            if ties.size:
                first_pass = np.split(ties, np.flatnonzero(np.diff(ties) > 1) + 1)[0]
                diff = self._keys[first_pass] - key
                j = first_pass[np.argmin(np.einsum("ij,ij->i", diff, diff))]
        return int(j)

    def act(self, pose) -> np.ndarray:
        """Desired twist at ``pose`` (eq. 5).

        Parameters
        ----------
        pose : array_like, shape (d,)

        Returns
        -------
        ndarray, shape (d,)
            Per second (m/s, rad/s); updates :attr:`index` and :attr:`speed_scale`.
        """
        pose = np.asarray(pose, dtype=np.float64)
        if pose.shape != (self._dim,):
            raise ValueError(f"DSPolicy.act: pose must have shape ({self._dim},), "
                             f"got {pose.shape}")
        # A finite sum means finite entries (cheaper than isfinite().all() per step).
        if not math.isfinite(pose.sum()) and not np.isfinite(pose).all():
            raise ValueError("DSPolicy.act: pose contains NaN or inf")
        j = self._nearest(pose)
        self._searched = True
        self.index = j
        s = self._scales[j]
        self.speed_scale = float(s)
        error = self._poses[j] - pose
        if self._rot is not None:
            error[self._rot] = _e_rot_floats(*self._ref_rotations[j], *pose[self._rot].tolist())
        return self._gain * error + s * self._twist[j]
