"""Orientations as rotation vectors: continuity, minimal rotation error, angular velocity.

Poses with 6 components are ``[x, y, z, rx, ry, rz]`` (position and rotation vector);
any other pose size is purely translational (the car's ``[x, y]``). All rotation algebra
goes through :class:`scipy.spatial.transform.Rotation`; only the choice among the
equivalent rotation vectors of one orientation (which scipy does not offer) is written
here.
"""

from __future__ import annotations

import math

import numpy as np

# scipy.spatial.transform (0.2 s) is imported in e_rot, its only user, so that
# `import lopal` (every CLI and worker process) does not pay for it.

__all__ = [
    "angular_velocity",
    "e_rot",
    "nearest_equivalent_rotvec",
    "pose_dims",
    "pose_distance",
    "twist_from_poses",
    "unwrap_rotvecs",
]

POSE_WITH_ORIENTATION = 6
TWO_PI = 2.0 * np.pi


def pose_dims(n_dims: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the position and rotation-vector components of a pose of ``n_dims``.

    Returns
    -------
    position : ndarray of int
        ``[0, 1, 2]`` for 6-D poses, else all of ``range(n_dims)``.
    rotation : ndarray of int
        ``[3, 4, 5]`` for 6-D poses, else empty.
    """
    if n_dims == POSE_WITH_ORIENTATION:
        return np.arange(3), np.arange(3, 6)
    return np.arange(n_dims), np.arange(0)


def nearest_equivalent_rotvec(rotvec, target) -> np.ndarray:
    """The rotation vector of the same orientation as ``rotvec`` nearest to ``target``.

    Every orientation with axis ``u`` and angle ``theta`` is also ``u (theta + 2 pi k)``
    for any integer ``k``; the distance to ``target`` is smallest for the ``k`` whose
    ``theta + 2 pi k`` is nearest to ``u . target``.

    Parameters
    ----------
    rotvec, target : ndarray, shape (3,)

    Returns
    -------
    ndarray, shape (3,)
    """
    x, y, z = np.asarray(rotvec, dtype=np.float64).tolist()
    return np.array(_nearest_equivalent(x, y, z,
                                        *np.asarray(target, dtype=np.float64).tolist()))


def _nearest_equivalent(x: float, y: float, z: float, tx: float, ty: float,
                        tz: float) -> tuple[float, float, float]:
    """:func:`nearest_equivalent_rotvec` on Python floats (the DS policy's every step)."""
    theta = math.sqrt(x * x + y * y + z * z)
    if theta < 1e-12:
        # Identity: equivalent to any multiple of 2 pi about any axis; take the target's.
        norm = math.sqrt(tx * tx + ty * ty + tz * tz)
        if norm < 1e-12:
            return 0.0, 0.0, 0.0
        scale = TWO_PI * round(norm / TWO_PI) / norm
        return scale * tx, scale * ty, scale * tz
    along = (x * tx + y * ty + z * tz) / theta
    scale = (theta + TWO_PI * round((along - theta) / TWO_PI)) / theta
    return scale * x, scale * y, scale * z


def unwrap_rotvecs(rotvecs, start=None) -> np.ndarray:
    """Make a rotation-vector trajectory continuous (no jumps where the angle crosses pi).

    Each sample is replaced by its equivalent rotation vector nearest to the previous
    (already unwrapped) sample; the first one by the equivalent nearest to ``start``.
    Unwrapping several demonstrations against the same ``start`` puts them on the same
    branch, so that averaging them (GMR) is meaningful.

    Parameters
    ----------
    rotvecs : array_like, shape (N, 3)
    start : array_like, shape (3,), optional
        Defaults to the first sample itself.

    Returns
    -------
    ndarray, shape (N, 3)
        The same orientations, continuous from sample to sample.
    """
    rotvecs = np.asarray(rotvecs, dtype=np.float64)
    if rotvecs.ndim != 2 or rotvecs.shape[1] != 3:
        raise ValueError(f"unwrap_rotvecs: rotvecs must have shape (N, 3), got {rotvecs.shape}")
    out = np.empty_like(rotvecs)
    previous = rotvecs[0] if start is None else np.asarray(start, dtype=np.float64)
    for n, rotvec in enumerate(rotvecs):
        previous = out[n] = nearest_equivalent_rotvec(rotvec, previous)
    return out


def e_rot(gamma_1, gamma_2) -> np.ndarray:
    """Minimal rotation from ``gamma_2`` to ``gamma_1`` as a rotation vector (eq. 5).

    The world-frame rotation ``R_e = R_1 R_2^T`` (so that ``R_e R_2 = R_1``) with angle
    in ``[0, pi]``; equivalent rotation vectors of either input give the same result.

    Parameters
    ----------
    gamma_1, gamma_2 : array_like, shape (3,) or (M, 3)

    Returns
    -------
    ndarray, shape (3,) or (M, 3)
    """
    gamma_1 = np.asarray(gamma_1, dtype=np.float64)
    gamma_2 = np.asarray(gamma_2, dtype=np.float64)
    if gamma_1.shape == gamma_2.shape == (3,):
        return _e_rot_one(gamma_1, gamma_2)
    from scipy.spatial.transform import Rotation

    r1 = Rotation.from_rotvec(gamma_1)
    r2 = Rotation.from_rotvec(gamma_2)
    return (r1 * r2.inv()).as_rotvec()


def _quaternion(x: float, y: float, z: float) -> tuple[float, float, float, float]:
    theta = math.sqrt(x * x + y * y + z * z)
    # sin(theta / 2) / theta, with its limit 1/2 - theta^2 / 48 near 0.
    k = math.sin(0.5 * theta) / theta if theta > 1e-6 else 0.5 - theta * theta / 48.0
    return math.cos(0.5 * theta), k * x, k * y, k * z


def _e_rot_one(gamma_1: np.ndarray, gamma_2: np.ndarray) -> np.ndarray:
    """:func:`e_rot` of one pair with scalar quaternion algebra."""
    return np.array(_e_rot_floats(*gamma_1.tolist(), *gamma_2.tolist()))


def _e_rot_floats(x1: float, y1: float, z1: float, x2: float, y2: float,
                  z2: float) -> tuple[float, float, float]:
    """:func:`e_rot` of one pair of rotation vectors given as Python floats.

    The DS policy calls this every control step; scipy's ``Rotation`` costs about
    70 us per call for a single rotation (array-API overhead), 10x the step budget.
    """
    w1, a1, b1, c1 = _quaternion(x1, y1, z1)
    w2, a2, b2, c2 = _quaternion(x2, y2, z2)
    # q1 * conj(q2)
    w = w1 * w2 + a1 * a2 + b1 * b2 + c1 * c2
    x = -w1 * a2 + a1 * w2 - b1 * c2 + c1 * b2
    y = -w1 * b2 + b1 * w2 - c1 * a2 + a1 * c2
    z = -w1 * c2 + c1 * w2 - a1 * b2 + b1 * a2
    if w < 0:  # the same rotation; w >= 0 is the one with angle <= pi
        w, x, y, z = -w, -x, -y, -z
    norm = math.sqrt(x * x + y * y + z * z)
    angle = 2.0 * math.atan2(norm, w)
    scale = angle / norm if norm > 1e-12 else 2.0 / max(w, 1e-12)
    return scale * x, scale * y, scale * z


def angular_velocity(rotvecs, times) -> np.ndarray:
    """World-frame angular velocity along a rotation-vector trajectory.

    Central differences ``log(R_{m+1} R_{m-1}^T) / (t_{m+1} - t_{m-1})`` inside,
    one-sided at both ends (the rotational counterpart of :func:`numpy.gradient`).

    Parameters
    ----------
    rotvecs : array_like, shape (M, 3)
    times : array_like, shape (M,)
        Strictly increasing, seconds.

    Returns
    -------
    ndarray, shape (M, 3)
        rad/s.
    """
    rotvecs = np.asarray(rotvecs, dtype=np.float64)
    times = np.asarray(times, dtype=np.float64)
    if rotvecs.ndim != 2 or rotvecs.shape[1] != 3 or times.shape != rotvecs.shape[:1]:
        raise ValueError("angular_velocity: need rotvecs (M, 3) and times (M,)")
    if rotvecs.shape[0] < 2:
        raise ValueError("angular_velocity: needs at least 2 samples")
    if np.any(np.diff(times) <= 0):
        raise ValueError("angular_velocity: times must be strictly increasing")
    after = np.r_[1:rotvecs.shape[0], rotvecs.shape[0] - 1]
    before = np.r_[0, 0:rotvecs.shape[0] - 1]
    delta = e_rot(rotvecs[after], rotvecs[before])
    return delta / (times[after] - times[before])[:, None]


def twist_from_poses(poses, times) -> np.ndarray:
    """Numerical derivative of a pose trajectory: linear velocity and angular velocity.

    Parameters
    ----------
    poses : array_like, shape (M, d)
    times : array_like, shape (M,)
        Strictly increasing, seconds.

    Returns
    -------
    ndarray, shape (M, d)
        :func:`numpy.gradient` for positions; :func:`angular_velocity` for the rotation
        vector of 6-D poses.
    """
    poses = np.asarray(poses, dtype=np.float64)
    times = np.asarray(times, dtype=np.float64)
    position, rotation = pose_dims(poses.shape[1])
    twist = np.empty_like(poses)
    twist[:, position] = np.gradient(poses[:, position], times, axis=0)
    if rotation.size:
        twist[:, rotation] = angular_velocity(poses[:, rotation], times)
    return twist


def pose_distance(poses_a, poses_b, rotation_length: float) -> np.ndarray:
    """Distance between poses: ``sqrt(|dx|^2 + (rotation_length * angle)^2)``.

    ``angle`` is the angle of the minimal rotation between the two orientations (6-D
    poses only); ``rotation_length`` (m/rad) converts it to a length.

    Parameters
    ----------
    poses_a, poses_b : array_like, shape (M, d)
    rotation_length : float

    Returns
    -------
    ndarray, shape (M,)
    """
    poses_a = np.asarray(poses_a, dtype=np.float64)
    poses_b = np.asarray(poses_b, dtype=np.float64)
    position, rotation = pose_dims(poses_a.shape[1])
    squared = np.sum((poses_a[:, position] - poses_b[:, position]) ** 2, axis=1)
    if rotation.size and rotation_length > 0:
        angle = np.linalg.norm(e_rot(poses_a[:, rotation], poses_b[:, rotation]), axis=1)
        squared = squared + (rotation_length * angle) ** 2
    return np.sqrt(squared)
