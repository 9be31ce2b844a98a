"""Franka Research 3 with a probe: model, Cartesian variable impedance control, energy tank.

The control law (torque control at the physics rate, 1 kHz)::

    tau = g(q) + c(q, qd)                       gravity + Coriolis (calculateInverseDynamics)
        + tau_lim(q, qd)                        joint position / velocity limit avoidance
        + J^T (beta (K e + D v_d) - D v)        Cartesian impedance, K = c K_imp, D = 2 sqrt(K)
        + beta N kn c (q0 - q) - dn N qd        nullspace posture task
    tau <- clip(tau, -tau_max, tau_max)          FR3 torque limits

with ``e = [x_d - x, e_rot(R_d, R)]`` the pose error of the probe tip, ``v = J qd`` its
twist, ``v_d`` the desired twist, ``c = 1 - alpha_h`` the compliance scale commanded by
the env's action (c = 0: gravity compensation, the paper's GC teaching mode) and
``N = I - J^T (J J^T + 1e-4 I)^-1 J`` the (kinematic, damped) nullspace projector,
refreshed at the policy rate. ``D = 2 sqrt(K)`` is the paper's damping rule (Sec. III-C):
a unit-mass design, underdamped for the arm's apparent mass of a few kg but stable at
1 kHz (tracking error of a 10 cm move at 5 cm/s: < 0.1 mm).

Energy tank (Ferraguti et al., ICRA 2013 style; see :func:`tank_gain` and
:func:`tank_update`): the tank pays for all energy the impedance and posture terms put
into the robot and stores what they take out (damping, user pushing against the
spring), up to ``TANK_MAX``. When it would fall below ``TANK_MIN`` the non-passive part
(``beta < 1``) and if need be the whole control torque is scaled down, so the controller
never releases more energy than the tank held: ``tank >= TANK_MIN > 0`` always.
Gravity/Coriolis compensation and the joint-limit potential are conservative and stay
outside the tank. The accounting is discrete-time at the 1 kHz rate.

The robot the controller acts on is a real FR3's drive train, not rigid frictionless
links (see ``docs/pipe.md``, "Joint friction and rotor inertia"):

* every joint carries its reflected rotor inertia ``ROTOR_INERTIA`` (added to the link's
  inertia about its joint axis; the controller's model, used for ``g + c``, Jacobians and
  IK, is the arm without it, as libfranka's model is);
* with ``joint_friction=True`` (the default) every joint has Stribeck friction with a
  static breakaway, ``tau_f = -sign(qd) [F_c + (F_s - F_c) exp(-(qd / v_s)^2)] - F_v qd``
  and ``|tau_f| <= F_s`` at rest (:func:`joint_friction`), in every mode: the controller
  and the user both work against it.

The wrist force-torque sensor is sampled at 1 kHz and low-pass filtered (Table I's
``f_c = 150 Hz``, 2nd-order Butterworth, :func:`wrench_filter`) before anything reads it.
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
import re
import tempfile
from itertools import chain
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pybullet
import pybullet_data
import scipy.signal

from lopal_envs.pipe.bullet import BulletClient, disconnect

__all__ = [
    "FRICTION_BREAKAWAY",
    "FRICTION_COULOMB",
    "FRICTION_VISCOUS",
    "FR3Probe",
    "ROTOR_INERTIA",
    "STRIBECK_VELOCITY",
    "WRENCH_CUTOFF",
    "JOINT_LOWER",
    "JOINT_UPPER",
    "JOINT_VELOCITY_MAX",
    "K_IMP",
    "TORQUE_MAX",
    "limit_torques",
    "quat_error",
    "quat_multiply",
    "quat_to_matrix",
    "rotvec_to_quat",
    "stiffness_damping",
    "joint_friction",
    "tank_gain",
    "tank_update",
    "wrench_filter",
]

# FR3 limits: Franka Robotics, "Control parameters", section "Limits for Franka Research 3"
JOINT_LOWER = np.array([-2.7437, -1.7837, -2.9007, -3.0421, -2.8065, 0.5445, -3.0159])
JOINT_UPPER = np.array([2.7437, 1.7837, 2.9007, -0.1518, 2.8065, 4.5169, 3.0159])
JOINT_VELOCITY_MAX = np.array([2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26])
TORQUE_MAX = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])

K_IMP = np.array([2500.0, 2500.0, 2500.0, 15.0, 15.0, 15.0])  # Table I: k_t N/m, k_r Nm/rad
POSTURE_STIFFNESS = 5.0  # kn, Nm/rad
POSTURE_DAMPING = 0.5  # dn, Nms/rad (scaled with the compliance when the joints have friction)
DLS_DAMPING = 1e-4 * np.eye(6)  # damped least squares for the nullspace projector
EYE7 = np.eye(7)
STOP_INSET = 0.005  # rad
LIMIT_MARGIN = 0.15  # rad: repulsion starts this far from a position limit
LIMIT_STIFFNESS = 60.0  # Nm/rad inside the margin
LIMIT_DAMPING = 2.0  # Nms/rad inside the margin (only against motion towards the limit)
VELOCITY_SOFT = 0.8  # braking starts at this fraction of the velocity limit
VELOCITY_DAMPING = 20.0  # Nms/rad per rad/s above it
TANK_INITIAL = 10.0  # J
TANK_MAX = 15.0  # J: upper bound, no dissipated energy is stored above it
TANK_MIN = 0.05  # J: lower bound, the tank never falls below it
TORQUE_MIN = -TORQUE_MAX
# a joint this close to a limit zone at the start of a policy step may enter it during
# the step (see FR3Probe.control)
NEAR_LOWER = JOINT_LOWER + LIMIT_MARGIN + 0.05
NEAR_UPPER = JOINT_UPPER - LIMIT_MARGIN - 0.05
NEAR_VELOCITY = VELOCITY_SOFT * JOINT_VELOCITY_MAX - 1.2

# The FR3's drive train (docs/pipe.md, "Joint friction and rotor inertia", gives the sources).
# Reflected rotor inertia (kg m^2) and viscous friction (Nms/rad): the FR3 armature and
# damping identified in torque control (MuJoCo Menagerie franka_fr3, 2025-04-25).
ROTOR_INERTIA = np.array([0.195, 0.195, 0.195, 0.195, 0.074, 0.074, 0.074])
FRICTION_VISCOUS = np.full(7, 0.21)
# Breakaway (static) friction F_s (Nm): the FR3's dry friction from the same identification.
FRICTION_BREAKAWAY = np.array([1.137, 1.137, 1.137, 1.137, 0.763, 0.44, 0.248])
# Sliding (Coulomb) level F_c and Stribeck velocity v_s: the Panda's identified sigmoid
# friction phi_1 / (1 + exp(-phi_2 (qd + phi_3))) - const (Gaz et al., RA-L 2019), whose
# level is phi_1 / 2 (mean of its two asymptotes) and whose width is 1 / phi_2; F_c is
# capped at F_s (joint 7: 0.282 > 0.248, so its friction has no Stribeck dip).
_GAZ_PHI1 = np.array([0.54615, 0.87224, 0.64068, 1.2794, 0.83904, 0.30301, 0.56489])
_GAZ_PHI2 = np.array([5.1181, 9.0657, 10.136, 5.5903, 8.3469, 17.133, 10.336])
FRICTION_COULOMB = np.minimum(0.5 * _GAZ_PHI1, FRICTION_BREAKAWAY)
STRIBECK_VELOCITY = 1.0 / _GAZ_PHI2
# for the friction the control loop adds: copysign((F_s - F_c)(1 - exp(-(qd/v_s)^2)), qd)
_DROP_NEG = FRICTION_COULOMB - FRICTION_BREAKAWAY
_INV_VS2_NEG = -1.0 / STRIBECK_VELOCITY ** 2
WRENCH_CUTOFF = 150.0  # Hz, Table I's f_c: low-pass of the force-torque sensor
WRENCH_FILTER_ORDER = 2

HOME = np.array([0.0, -0.25, 0.0, -2.3, 0.0, 2.05, 0.785])  # probe pointing down, ~45 cm ahead
URDF = Path(__file__).parent / "assets" / "fr3_probe.urdf"
ARM_JOINTS = list(range(7))
HANDLE_LINK = 8  # child of the force-torque sensor joint; the user pushes here
FT_JOINT = 8  # fr3_ft_sensor_joint
TIP_LINK = 10  # centre of the probe's tip sphere
HANDLE_MASS = 0.1
GRAVITY = 9.81  # m/s^2, as set by PipeSim
HANDLE_OFFSET = np.array([0.0, 0.0, -0.135])  # handle origin in the tip frame (URDF)


_INERTIA_RE = re.compile(
    r'(<link name="fr3_link([1-7])">\s*<inertial>)<origin rpy="0 0 0" xyz="([^"]+)"/>'
    r'(<mass value="[^"]+"/>)<inertia ixx="([^"]+)" ixy="([^"]+)" ixz="([^"]+)" '
    r'iyy="([^"]+)" iyz="([^"]+)" izz="([^"]+)"/>')


def _with_rotor_inertia(text: str, rotor_inertia: np.ndarray) -> tuple[str, list]:
    """URDF text whose links 1-7 also hold their joint's rotor inertia, and the moments.

    Link ``i``'s inertia tensor (link frame, z = joint axis) becomes ``I_i + B_i z z^T``:
    the joint's own entry of the mass matrix gains exactly ``B_i`` (the rotor's share of
    the other entries is ``B_i`` instead of ``B_i / N``, ``N`` the gear ratio: see
    docs/pipe.md). Such a tensor violates the triangle inequality, which PyBullet's URDF
    importer rejects; so the file gets the tensor's principal axes as the inertial
    frame with a valid stand-in diagonal, and the returned principal moments (one
    ``(3,)`` list a link) are set with ``changeDynamics`` after loading.
    """
    moments = [None] * 7

    def replace(match):
        link = int(match.group(2))
        xx, xy, xz, yy, yz, zz = (float(v) for v in match.groups()[4:])
        tensor = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz + rotor_inertia[link - 1]]])
        values, axes = np.linalg.eigh(tensor)
        if np.linalg.det(axes) < 0:
            axes[:, 0] = -axes[:, 0]
        # URDF rpy: R = Rz(yaw) Ry(pitch) Rx(roll)
        pitch = math.asin(max(-1.0, min(1.0, -axes[2, 0])))
        roll, yaw = math.atan2(axes[2, 1], axes[2, 2]), math.atan2(axes[1, 0], axes[0, 0])
        moments[link - 1] = values.tolist()
        top = float(values.max())
        return (f'{match.group(1)}<origin rpy="{roll!r} {pitch!r} {yaw!r}" xyz="{match.group(3)}"/>'
                f'{match.group(4)}<inertia ixx="{top!r}" ixy="0" ixz="0" iyy="{top!r}" iyz="0" '
                f'izz="{top!r}"/>')

    text, n = _INERTIA_RE.subn(replace, text)
    if n != 7:
        raise RuntimeError(f"{URDF}: expected 7 arm link inertias in the link frame, found {n}")
    return text, moments


def resolved_urdf(rotor_inertia: np.ndarray | None = None,
                  coarse_visuals: bool = False) -> str | tuple[str, list]:
    """Path of the FR3 URDF with its mesh names pointing into the installed pybullet_data.

    PyBullet does not search its data path for meshes referenced by a URDF elsewhere, so
    the shipped file is written once, with absolute mesh paths, into the temp directory.
    With ``rotor_inertia`` (shape (7,), kg m^2) the variant holding the joints' rotor
    inertia is written, and ``(path, principal_moments)`` returned (see
    :func:`_with_rotor_inertia`). With ``coarse_visuals`` the links are drawn with their
    collision meshes (~3k triangles instead of ~100k: what cheap video frames use).
    """
    mesh_dir = Path(pybullet_data.getDataPath()) / "franka_panda" / "meshes"
    text = URDF.read_text()
    if coarse_visuals:
        text = text.replace('filename="meshes/visual/', 'filename="meshes/collision/')
    text = text.replace('filename="meshes/', f'filename="{mesh_dir.as_posix()}/')
    moments = None
    if rotor_inertia is not None:
        text, moments = _with_rotor_inertia(text, np.asarray(rotor_inertia, dtype=np.float64))
    key = hashlib.sha1(text.encode()).hexdigest()[:12]
    target = Path(tempfile.gettempdir()) / f"lopal_fr3_probe_{key}.urdf"
    if not target.exists() or target.read_text() != text:
        fd, tmp = tempfile.mkstemp(dir=target.parent, suffix=".urdf")
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, target)  # atomic: parallel envs never read a torn file
    return str(target) if moments is None else (str(target), moments)


# --------------------------------------------------------------------- pure control laws
def quat_error(q_desired, q) -> tuple[float, float, float]:
    """Minimal rotation from ``q`` to ``q_desired`` as a rotation vector (world frame).

    ``e_rot`` of eq. 5 applied to the impedance controller: the rotation vector of
    ``R_d R^T``. Written with scalar math because it runs at 1 kHz on 4-tuples, where
    scipy's Rotation costs ~30x more.

    Parameters
    ----------
    q_desired, q : sequence of float, shape (4,)
        Unit quaternions ``(x, y, z, w)`` (PyBullet's order).

    Returns
    -------
    tuple of float, shape (3,)
    """
    x2, y2, z2, w2 = q_desired
    x1, y1, z1, w1 = -q[0], -q[1], -q[2], q[3]  # conjugate of q
    w = w2 * w1 - x2 * x1 - y2 * y1 - z2 * z1
    x = w2 * x1 + x2 * w1 + y2 * z1 - z2 * y1
    y = w2 * y1 - x2 * z1 + y2 * w1 + z2 * x1
    z = w2 * z1 + x2 * y1 - y2 * x1 + z2 * w1
    if w < 0.0:  # the shorter of the two rotations
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return 2.0 * x, 2.0 * y, 2.0 * z
    f = 2.0 * math.atan2(s, w) / s
    return f * x, f * y, f * z


def quat_multiply(a, b) -> tuple[float, float, float, float]:
    """Hamilton product ``a * b`` of quaternions ``(x, y, z, w)``."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


def rotvec_to_quat(rotvec) -> tuple[float, float, float, float]:
    """Quaternion ``(x, y, z, w)`` of a rotation vector, shape (3,)."""
    x, y, z = (float(r) for r in rotvec)
    angle = math.sqrt(x * x + y * y + z * z)
    f = math.sin(0.5 * angle) / angle if angle > 1e-12 else 0.5
    return f * x, f * y, f * z, math.cos(0.5 * angle)


def quat_to_matrix(q) -> np.ndarray:
    """Rotation matrix (3, 3) of a unit quaternion ``(x, y, z, w)``."""
    x, y, z, w = q
    return np.array([  # a flat list: numpy builds it faster than nested ones
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
    ]).reshape(3, 3)


def stiffness_damping(compliance: float, k_imp=K_IMP) -> tuple[np.ndarray, np.ndarray]:
    """Variable impedance of Sec. III-C: ``K = (1 - alpha_h) K_imp``, ``D = 2 sqrt(K)``.

    Parameters
    ----------
    compliance : float
        ``1 - alpha_h`` in [0, 1].
    k_imp : ndarray, shape (6,)
        Diagonal of ``K_imp`` (N/m for x, y, z; Nm/rad for the rotations).

    Returns
    -------
    k, d : ndarray, shape (6,)
        Diagonals of ``K`` and ``D``.
    """
    if not 0.0 <= compliance <= 1.0:
        raise ValueError(f"compliance must lie in [0, 1], got {compliance}")
    k = compliance * np.asarray(k_imp, dtype=np.float64)
    return k, 2.0 * np.sqrt(k)


def tank_gain(level: float, p_active: float, p_dissipated: float, dt: float,
              level_min: float = TANK_MIN) -> float:
    """Fraction ``beta`` of the non-passive control action the tank can pay for this step.

    The tank (energy ``T``) receives the dissipated power ``P_d >= 0`` and pays the
    active power ``P_a``; the step is admissible when ``T + dt (P_d - beta P_a) >=
    T_min``. ``beta = 1`` whenever that holds, else the largest ``beta`` in [0, 1] that
    keeps it (Ferraguti et al. 2013: the non-passive action is switched off at the
    lower bound).

    Parameters
    ----------
    level : float
        Current tank energy ``T`` (J).
    p_active : float
        Power (W) the non-passive terms would inject, ``tau_a . qd``.
    p_dissipated : float
        Power (W) the damping terms absorb (``>= 0``).
    dt : float
        Control period (s).

    Returns
    -------
    float
        ``beta`` in [0, 1].
    """
    if p_active <= 0.0:
        return 1.0
    budget = level - level_min + dt * max(p_dissipated, 0.0)
    if budget >= dt * p_active:
        return 1.0
    return max(0.0, budget / (dt * p_active))


def tank_update(level: float, power: float, dt: float, level_min: float = TANK_MIN,
                level_max: float = TANK_MAX) -> tuple[float, float]:
    """Advance the tank by the power actually delivered to the robot.

    ``power = tau_ctrl . qd`` (W) of the applied (clipped) control torque. Energy the
    controller takes out (``power < 0``) fills the tank up to ``level_max``; energy it
    puts in is paid from the tank. If paying would go below ``level_min``, the whole
    control torque is scaled by ``scale < 1`` so that exactly ``level_min`` remains.

    Returns
    -------
    level : float
        New tank energy, in [``min(level, level_min)``, ``level_max``].
    scale : float
        Factor in [0, 1] to apply to the control torque (1.0 unless the tank is empty).
    """
    if power <= 0.0:
        return (min(level - dt * power, level_max) if level < level_max else level), 1.0
    if level - dt * power >= level_min:
        return level - dt * power, 1.0
    scale = max(0.0, (level - level_min) / (dt * power))
    return level - scale * dt * power, scale


def limit_torques(q: np.ndarray, qd: np.ndarray, lower=JOINT_LOWER, upper=JOINT_UPPER,
                  velocity_max=JOINT_VELOCITY_MAX, margin: float = LIMIT_MARGIN,
                  stiffness: float = LIMIT_STIFFNESS, damping: float = LIMIT_DAMPING,
                  velocity_damping: float = VELOCITY_DAMPING) -> np.ndarray:
    """Torques that keep the joints inside their position and velocity limits.

    Inside ``margin`` of a position limit a joint feels ``stiffness * depth`` pushing it
    back and ``damping * qd`` against motion towards the limit; above
    ``VELOCITY_SOFT * velocity_max`` it is braked by ``velocity_damping`` times the excess
    speed. Zero elsewhere. Both parts are passive (a potential and dampers).

    Parameters
    ----------
    q, qd : ndarray, shape (7,)

    Returns
    -------
    ndarray, shape (7,)
    """
    below = np.maximum(lower + margin - q, 0.0)
    above = np.maximum(q - (upper - margin), 0.0)
    tau = stiffness * (below - above)
    towards = ((below > 0) & (qd < 0)) | ((above > 0) & (qd > 0))
    excess = np.maximum(np.abs(qd) - VELOCITY_SOFT * velocity_max, 0.0)
    return tau - damping * np.where(towards, qd, 0.0) - velocity_damping * excess * np.sign(qd)


def joint_friction(qd, breakaway=FRICTION_BREAKAWAY, coulomb=FRICTION_COULOMB,
                   stribeck_velocity=STRIBECK_VELOCITY, viscous=FRICTION_VISCOUS) -> np.ndarray:
    """Friction torque of sliding joints (Stribeck + Coulomb + viscous).

    ``tau_f = -sign(qd) [F_c + (F_s - F_c) exp(-(qd / v_s)^2)] - F_v qd``: ``F_s`` at the
    onset of motion (the breakaway), falling to the Coulomb level ``F_c`` within a few
    ``v_s``, rising with the viscous slope ``F_v`` at speed. A joint at rest sticks while
    the rest of its torques stay within ``F_s`` (in the simulation: PyBullet's velocity
    motor with target 0 and force ``F_s``, :class:`FR3Probe`).

    Parameters
    ----------
    qd : array_like, shape (7,) or (n, 7)
        Joint velocities (rad/s).
    breakaway, coulomb, stribeck_velocity, viscous : array_like, shape (7,)
        ``F_s`` (Nm), ``F_c`` (Nm), ``v_s`` (rad/s), ``F_v`` (Nms/rad).

    Returns
    -------
    ndarray, same shape as ``qd``
        Friction torque (Nm) acting on the joints.
    """
    qd = np.asarray(qd, dtype=np.float64)
    level = coulomb + (breakaway - coulomb) * np.exp(-np.square(qd / stribeck_velocity))
    return -np.sign(qd) * level - viscous * qd


def wrench_filter(cutoff: float = WRENCH_CUTOFF, dt: float = 1e-3,
                  order: int = WRENCH_FILTER_ORDER) -> tuple[np.ndarray, np.ndarray]:
    """Coefficients ``(b, a)`` of the force-torque sensor's Butterworth low-pass.

    Table I's ``f_c`` read as the cut-off of the low-pass on the measured wrench (the
    signal eq. 7 reads), sampled at the control rate ``1 / dt``.

    Returns
    -------
    b, a : ndarray, shape (order + 1,)
    """
    if not 0.0 < cutoff < 0.5 / dt:
        raise ValueError(f"wrench cut-off must lie in (0, {0.5 / dt:g}) Hz, got {cutoff!r}")
    return scipy.signal.butter(order, cutoff, fs=1.0 / dt)


# --------------------------------------------------------------------- the robot part
class FR3Probe:
    """The FR3 arm with its probe in one PyBullet client; runs the 1 kHz control loop.

    Parameters
    ----------
    client : lopal_envs.pipe.bullet.BulletClient
    physics_dt : float
        Physics and control period (s).
    joint_friction : bool
        Stribeck + viscous joint friction with static breakaway (:func:`joint_friction`,
        the FR3 values of ``FRICTION_*``). False: frictionless joints.
    wrench_cutoff : float or None
        Cut-off (Hz) of the force-torque sensor's low-pass (:func:`wrench_filter`); None:
        the unfiltered reading.

    Attributes
    ----------
    uid : int
        PyBullet body id (valid after :meth:`load`).
    tank : float
        Energy tank level (J).
    tank_released : float
        Energy the controller has put into the robot this episode (J).
    beta_min : float
        Smallest tank gain ``beta`` of the episode (1.0: the tank never had to intervene).
    friction_energy : float
        Energy the joint friction has dissipated this episode (J).
    """

    def __init__(self, client, physics_dt: float = 1e-3, joint_friction: bool = True,
                 wrench_cutoff: float | None = WRENCH_CUTOFF):
        self.client = client
        self.physics_dt = float(physics_dt)
        self.joint_friction = bool(joint_friction)
        self.uid = -1
        self._urdf, self._rotor_moments = resolved_urdf(ROTOR_INERTIA)
        if wrench_cutoff is None:
            self._ft_filter = None
        else:
            self._ft_filter = wrench_filter(float(wrench_cutoff), self.physics_dt)
            self._ft_zi_unit = scipy.signal.lfilter_zi(*self._ft_filter)[:, None]
        self.wrench_cutoff = None if wrench_cutoff is None else float(wrench_cutoff)
        self._zeros7 = [0.0] * 7
        self._n = np.eye(7)
        self._impedance_key = self._impedance = None
        # the controller's model of the arm (gravity, Coriolis, Jacobians, IK): the links
        # without the rotor inertia, in a client of its own. PyBullet's inverse dynamics
        # rejects the arm's inertias with the rotors added (not a rigid body's), and a
        # real FR3's model (libfranka) has no rotors either. Nothing steps this client.
        self.model = BulletClient(connection_mode=pybullet.DIRECT)
        self.model.setGravity(0.0, 0.0, -GRAVITY)  # inverse dynamics takes the world's
        self.model_uid = self.model.loadURDF(resolved_urdf(), useFixedBase=True,
                                             flags=pybullet.URDF_USE_INERTIA_FROM_FILE)
        # BulletClient dispatches every call through __getattr__ (~3 us); the 1 kHz loop
        # binds the module functions to this client once instead
        cid, mid = client._client, self.model._client
        bind = {name: functools.partial(getattr(pybullet, name), physicsClientId=cid)
                for name in ("getJointStates", "getLinkState", "setJointMotorControlArray",
                             "applyExternalForce", "applyExternalTorque", "stepSimulation",
                             "getJointState", "getContactPoints")}
        bind.update({name: functools.partial(getattr(pybullet, name), physicsClientId=mid)
                     for name in ("calculateJacobian", "calculateInverseDynamics")})
        self._fast = bind

    def load(self, table_uid: int, q0: np.ndarray = HOME) -> None:
        """Load the robot (after a ``resetSimulation``) at joint positions ``q0``."""
        c = self.client
        self.uid = c.loadURDF(self._urdf, useFixedBase=True,
                              flags=pybullet.URDF_USE_INERTIA_FROM_FILE)
        for link, moments in zip(ARM_JOINTS, self._rotor_moments, strict=True):
            c.changeDynamics(self.uid, link, localInertiaDiagonal=moments)
        for link in range(-1, c.getNumJoints(self.uid)):
            # PyBullet's default link damping (0.04) would be a drag nobody modelled:
            # the joint friction is the robot's whole dissipation
            c.changeDynamics(self.uid, link, linearDamping=0.0, angularDamping=0.0)
        for j, qj in zip(ARM_JOINTS, q0, strict=True):
            c.resetJointState(self.uid, j, float(qj))
        # torque control; the velocity motors (target 0) are the joints' static friction:
        # they hold a joint until its other torques exceed the breakaway F_s, then resist
        # it with F_s (the Stribeck fall to F_c and the viscous part are added in control)
        c.setJointMotorControlArray(
            self.uid, ARM_JOINTS, pybullet.VELOCITY_CONTROL, targetVelocities=self._zeros7,
            forces=FRICTION_BREAKAWAY.tolist() if self.joint_friction else self._zeros7)
        c.enableJointForceTorqueSensor(self.uid, FT_JOINT, True)
        # PyBullet's joint stops are soft (they yield ~1 mrad under a strong push): put the
        # simulated end stops STOP_INSET inside the FR3 limits so the limits hold exactly
        for j in ARM_JOINTS:
            c.changeDynamics(self.uid, j, jointLowerLimit=JOINT_LOWER[j] + STOP_INSET,
                             jointUpperLimit=JOINT_UPPER[j] - STOP_INSET)
        for link in range(-1, 4):  # base and upper arm never reach the table: skip those pairs
            c.setCollisionFilterPair(self.uid, table_uid, link, -1, 0)
        self.q_posture = np.asarray(q0, dtype=np.float64).copy()
        self._q_last, self._qd_last = self.q_posture, np.zeros(7)
        self.tank = TANK_INITIAL
        self.tank_released = 0.0
        self.beta_min = 1.0
        self.friction_energy = 0.0
        self._ft_raw = np.array(self._fast["getJointState"](self.uid, FT_JOINT)[2])
        self._ft_samples = []
        if self._ft_filter is not None:  # the filter starts settled on the first reading
            self._ft_zi = self._ft_zi_unit * self._ft_raw
            self._ft_value = self._ft_raw

    def inverse_kinematics(self, position, quat, rest=HOME, iterations: int = 30
                           ) -> np.ndarray:
        """Joint positions (7,) that put the tip at ``position`` with orientation ``quat``.

        PyBullet's damped-least-squares IK, iterated on the controller's model for
        sub-millimetre accuracy, within the FR3 joint limits, starting from ``rest``.
        """
        m, uid = self.model, self.model_uid
        for j in ARM_JOINTS:
            m.resetJointState(uid, j, float(rest[j]))
        for _ in range(iterations):
            q = m.calculateInverseKinematics(
                uid, TIP_LINK, list(position), quat, lowerLimits=JOINT_LOWER.tolist(),
                upperLimits=JOINT_UPPER.tolist(),
                jointRanges=(JOINT_UPPER - JOINT_LOWER).tolist(), restPoses=list(rest),
                maxNumIterations=200, residualThreshold=1e-6)
            for j in ARM_JOINTS:
                m.resetJointState(uid, j, q[j])
        return np.array(q[:7])

    def close(self) -> None:
        """Disconnect the controller's model client (the robot's own client is the sim's)."""
        disconnect(self.model)
        self.model = None

    # ----------------------------------------------------------------- state
    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint positions and velocities, shape (7,) each."""
        q, qd, _, _ = zip(*self._fast["getJointStates"](self.uid, ARM_JOINTS), strict=True)
        return np.array(q), np.array(qd)

    def tip_pose(self) -> tuple[np.ndarray, tuple]:
        """Tip sphere centre (3,) and orientation quaternion (x, y, z, w)."""
        ls = self._fast["getLinkState"](self.uid, TIP_LINK, computeForwardKinematics=1)
        return np.array(ls[4]), ls[5]

    def tip_state(self) -> tuple[np.ndarray, tuple, np.ndarray]:
        """Tip position (3,), orientation (x, y, z, w) and twist ``[v, omega]`` (6,)."""
        ls = self._fast["getLinkState"](self.uid, TIP_LINK, computeLinkVelocity=1,
                                        computeForwardKinematics=1)
        return np.array(ls[4]), ls[5], np.array(ls[6] + ls[7])

    def sensed_wrench(self) -> np.ndarray:
        """User wrench measured by the wrist force-torque sensor, world frame, shape (6,).

        The sensor joint reports the reaction on the handle in the handle frame at every
        1 kHz step; with a cut-off the readings pass the sensor's Butterworth low-pass
        (in the sensor frame, as a sensor's own filter does), updated by :meth:`control`.
        The (filtered) reading is rotated to the world frame and the handle's own weight
        removed (a static calibration, as on a real F/T sensor), leaving the wrench the
        user applies at the handle (plus the handle's small inertial force).
        """
        reaction = self._ft_raw if self._ft_filter is None else self._ft_value
        minus_rot = -quat_to_matrix(self._fast["getLinkState"](self.uid, HANDLE_LINK)[5])
        force = minus_rot @ reaction[:3]
        force[2] += GRAVITY * HANDLE_MASS
        return np.concatenate([force, minus_rot @ reaction[3:]])

    def touches(self, body: int) -> bool:
        """Whether the robot touched ``body`` in the last physics step."""
        return body >= 0 and len(self._fast["getContactPoints"](bodyA=self.uid, bodyB=body)) > 0

    # ----------------------------------------------------------------- control
    def control(self, n_substeps: int, target_pos: np.ndarray, target_quat: tuple,
                twist_d: np.ndarray, compliance: float, user_wrench: np.ndarray | None,
                ) -> tuple[np.ndarray, tuple, float]:
        """Run ``n_substeps`` impedance-control / physics steps.

        The desired pose moves with ``twist_d`` during the step (integrated at 1 kHz).

        Parameters
        ----------
        n_substeps : int
        target_pos : ndarray, shape (3,)
            Desired tip position at the start of the step (m).
        target_quat : tuple, shape (4,)
            Desired tip orientation (x, y, z, w).
        twist_d : ndarray, shape (6,)
            Desired tip twist (m/s, rad/s), world frame.
        compliance : float
            ``1 - alpha_h`` in [0, 1].
        user_wrench : ndarray, shape (6,), or None
            Force and torque the user applies at the handle, world frame.

        Returns
        -------
        target_pos : ndarray, shape (3,)
        target_quat : tuple, shape (4,)
            The desired pose at the end of the step.
        user_energy : float
            ``sum max(0, w . v_handle) dt`` over the substeps (J).

        Joint friction (with ``joint_friction``) acts on every substep: the velocity
        motors set in :meth:`load` supply the static part (up to ``F_s``), the rest of
        :func:`joint_friction` is added to the applied torque (outside the tank: it is
        the robot's mechanics, not the controller). The force-torque sensor is sampled
        after every physics step and, with a cut-off, filtered at that rate.
        """
        uid, dt, fast = self.uid, self.physics_dt, self._fast
        physics_step = fast["stepSimulation"]
        set_torques, torque_mode = fast["setJointMotorControlArray"], pybullet.TORQUE_CONTROL
        gains = self._gains(compliance, twist_d)
        friction, sensing = self.joint_friction, self._ft_filter is not None
        queried = ARM_JOINTS + [FT_JOINT] if sensing else ARM_JOINTS
        step = _twist_increment(twist_d, dt)
        target = (*map(float, target_pos), *map(float, target_quat))
        torque_max, torque_min = TORQUE_MAX, TORQUE_MIN
        tank, released, dissipated = self.tank, self.tank_released, 0.0
        n_proj = self._n
        # within one policy step a joint moves < 0.05 rad and gains < 1.2 rad/s (12 Nm on
        # the wrist's 0.1 kg m^2): checking the limits once per step is enough
        near_limit = _near_limits(self._q_last, self._qd_last)
        user_energy = 0.0
        if user_wrench is not None:
            force = [float(f) for f in user_wrench[:3]]
            torque = [float(t) for t in user_wrench[3:]]
        # bound once: attribute look-ups cost at 1 kHz
        measure, push_handle = self._measure, self._push_handle
        for i in range(n_substeps):
            # the F/T reading of the last physics step (the first: see _sense_wrench)
            x, motor, jac, base, ls = measure(queried, sensing and i > 0)
            qd = x[7:]
            if i == 0:  # the posture task and the handle's lever, at the policy rate
                n_proj, null_x, null_0 = _posture_terms(jac, gains.kn, gains.dn,
                                                        self.q_posture)
                if user_wrench is not None:
                    lever, tip_wrench = _handle_wrench(ls[5], force, torque)
            target, e = _track_target(target, step, ls[4], ls[5])
            v = jac @ qd
            tau = _impedance_torque(jac, e, v, gains, null_0, null_x, x)
            if near_limit:
                base = np.minimum(np.maximum(base + limit_torques(x[:7], qd), torque_min),
                                  torque_max)
            tau += base
            # clip the sum; base is within limits, so base + s * ctrl stays within them too
            np.maximum(tau, torque_min, out=tau)
            np.minimum(tau, torque_max, out=tau)
            power = float((tau - base) @ qd)
            if tank - dt * power < TANK_MIN:
                tau, power = self._passive_torque(tank, jac, base, e, v, x, n_proj, gains)
            tank, scale = tank_update(tank, power, dt)
            if scale < 1.0:
                tau = base + scale * (tau - base)
                power *= scale
            if power > 0.0:
                released += power * dt
            if friction:
                dissipated += _add_friction(tau, qd, motor)
            set_torques(uid, ARM_JOINTS, torque_mode, forces=tau.tolist())
            if user_wrench is not None:
                user_energy += push_handle(force, torque, ls[4], lever, tip_wrench, v)
            physics_step()
        self.tank, self.tank_released = tank, released
        if friction:
            self.friction_energy += dissipated * dt
        self._sense_wrench()
        self._n = n_proj
        self._q_last, self._qd_last = x[:7], qd
        return np.array(target[:3]), target[3:], user_energy

    def _gains(self, compliance: float, twist_d: np.ndarray) -> _Gains:
        """The impedance and posture gains of a step with ``compliance`` (cached)."""
        key = (compliance, math.copysign(1.0, compliance))  # -0.0 is not 0.0 here
        if key != self._impedance_key:
            self._impedance_key, self._impedance = key, stiffness_damping(compliance)
        k, d = self._impedance
        d_vd = d * twist_d
        # GC on a robot with friction: only the mechanics resist (the paper's "robot
        # remains passive"); without friction the damping stands in for it, as before
        dn = POSTURE_DAMPING * compliance if self.joint_friction else POSTURE_DAMPING
        # plain floats for the 1 kHz wrench: numpy scalars would make it several times
        # slower (same IEEE operations, same results)
        return _Gains(k, d, d_vd, POSTURE_STIFFNESS * compliance, dn,
                      tuple(k.tolist()), tuple(d.tolist()), tuple(d_vd.tolist()))

    def _measure(self, queried: list, sample: bool) -> tuple:
        """The arm's state and the model's terms at it, for one substep.

        Returns ``[q, qd]`` (14,), the velocity motors' torques (7,), the tip Jacobian
        (6, 7), the model's gravity + Coriolis torque (7,) and the tip's link state. With
        ``sample`` the force-torque reading of the last physics step goes to the sensor
        filter's samples.
        """
        fast, uid, model, zeros7 = self._fast, self.uid, self.model_uid, self._zeros7
        states = fast["getJointStates"](uid, queried)
        if sample:
            self._ft_samples.append(states[7][2])
        ql, qdl, _, motor = zip(*states[:7], strict=True)
        lin, ang = fast["calculateJacobian"](model, TIP_LINK, _ORIGIN, ql, qdl, zeros7)
        jac = np.fromiter(chain.from_iterable(lin + ang), np.float64, 42).reshape(6, 7)
        base = np.array(fast["calculateInverseDynamics"](model, ql, qdl, zeros7))
        ls = fast["getLinkState"](uid, TIP_LINK, computeForwardKinematics=1)
        return np.array(ql + qdl), motor, jac, base, ls

    def _passive_torque(self, tank: float, jac: np.ndarray, base: np.ndarray, e: tuple,
                        v: np.ndarray, x: np.ndarray, n_proj: np.ndarray, gains: _Gains,
                        ) -> tuple[np.ndarray, float]:
        """Torque and its power with the non-passive part scaled by the tank gain.

        The tank is low: the stiffness and the feed-forward damping are switched off
        first (``beta``), the damping is kept.
        """
        k, d, dn, qd, dt = gains.k, gains.d, gains.dn, x[7:], self.physics_dt
        w_active = k * np.array(e) + gains.d_vd
        tau_null = gains.kn * (n_proj @ (self.q_posture - x[:7]))
        nqd = n_proj @ qd
        p_active = float(w_active @ v + tau_null @ qd)
        p_diss = float(d @ (v * v) + dn * (qd @ nqd))
        beta = tank_gain(tank, p_active, p_diss, dt)
        self.beta_min = min(self.beta_min, beta)
        ctrl = jac.T @ (beta * w_active - d * v) + beta * tau_null - dn * nqd
        tau = np.minimum(np.maximum(base + ctrl, TORQUE_MIN), TORQUE_MAX)
        return tau, float((tau - base) @ qd)

    def _push_handle(self, force: list, torque: list, tip: tuple, lever: tuple,
                     tip_wrench: np.ndarray, v: np.ndarray) -> float:
        """Apply the user's wrench at the handle; the energy it puts in this substep (J)."""
        point = [tip[0] + lever[0], tip[1] + lever[1], tip[2] + lever[2]]
        self._fast["applyExternalForce"](self.uid, HANDLE_LINK, force, point,
                                         pybullet.WORLD_FRAME)
        self._fast["applyExternalTorque"](self.uid, HANDLE_LINK, torque, pybullet.WORLD_FRAME)
        p_user = float(tip_wrench @ v)
        return p_user * self.physics_dt if p_user > 0.0 else 0.0

    def _sense_wrench(self) -> None:
        """Read the force-torque sensor after a step and run its filter over the samples."""
        reaction = self._fast["getJointState"](self.uid, FT_JOINT)[2]
        if self._ft_filter is not None:
            samples = self._ft_samples
            samples.append(reaction)
            out, self._ft_zi = scipy.signal.lfilter(*self._ft_filter, samples, axis=0,
                                                    zi=self._ft_zi)
            self._ft_value = out[-1]
            samples.clear()
        self._ft_raw = np.array(reaction)


# ------------------------------------------------------------- the control loop's steps
_ORIGIN = [0.0, 0.0, 0.0]


class _Gains(NamedTuple):
    """Gains of one policy step: arrays for the rare paths, floats for the 1 kHz wrench."""

    k: np.ndarray
    d: np.ndarray
    d_vd: np.ndarray
    kn: float
    dn: float
    k_floats: tuple
    d_floats: tuple
    d_vd_floats: tuple


def _near_limits(q: np.ndarray, qd: np.ndarray) -> bool:
    """Whether joints at ``q``, ``qd`` may reach the limit repulsion within a step."""
    return bool((q < NEAR_LOWER).any() or (q > NEAR_UPPER).any()
                or (np.abs(qd) > NEAR_VELOCITY).any())


def _twist_increment(twist_d: np.ndarray, dt: float) -> tuple[float, ...]:
    """The desired pose's change per substep: ``(dx, dy, dz, qx, qy, qz, qw)``."""
    vx, vy, vz = [float(v) * dt for v in twist_d[:3]]
    half = 0.5 * dt * np.asarray(twist_d[3:], dtype=np.float64)
    angle = math.sqrt(float(half.dot(half)))  # what np.linalg.norm computes, less overhead
    sa = math.sin(angle) / angle if angle > 1e-12 else 1.0
    hx, hy, hz = half.tolist()
    return vx, vy, vz, hx * sa, hy * sa, hz * sa, math.cos(angle)


def _posture_terms(jac: np.ndarray, kn: float, dn: float, q_posture: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nullspace projector ``N`` and the posture torque's terms ``null_x``, ``null_0``.

    ``N (kn (q0 - q) - dn qd) = null_0 + null_x @ [q, qd]``, with the damped
    pseudo-inverse (well defined near singularities).
    """
    n_proj = EYE7 - jac.T @ np.linalg.solve(jac @ jac.T + DLS_DAMPING, jac)
    null_x = np.concatenate([-kn * n_proj, -dn * n_proj], axis=1)
    return n_proj, null_x, kn * (n_proj @ q_posture)


def _handle_wrench(tip_quat: tuple, force: list, torque: list) -> tuple[tuple, np.ndarray]:
    """The handle's position relative to the tip, and the handle wrench moved to the tip.

    The moved wrench's power is ``tip_wrench . [v, omega]``.
    """
    rx, ry, rz = (quat_to_matrix(tip_quat) @ HANDLE_OFFSET).tolist()
    fx, fy, fz = force
    return (rx, ry, rz), np.array([fx, fy, fz, torque[0] + ry * fz - rz * fy,
                                   torque[1] + rz * fx - rx * fz,
                                   torque[2] + rx * fy - ry * fx])


def _track_target(target: tuple, step: tuple, position: tuple, quat: tuple
                  ) -> tuple[tuple, tuple]:
    """Move the desired pose one substep on; its error from the tip's pose.

    ``target`` is ``(x, y, z, qx, qy, qz, qw)``, moved by ``step``
    (:func:`_twist_increment`): the position, then the orientation ``dq * q_d``. The
    error (6,) of the tip at ``position``, ``quat`` is :func:`quat_error` written out in
    floats (it runs at 1 kHz).
    """
    px, py, pz, tx, ty, tz, tw = target
    vx, vy, vz, dqx, dqy, dqz, dqw = step
    px += vx
    py += vy
    pz += vz
    tx, ty, tz, tw = (dqw * tx + dqx * tw + dqy * tz - dqz * ty,
                      dqw * ty - dqx * tz + dqy * tw + dqz * tx,
                      dqw * tz + dqx * ty - dqy * tx + dqz * tw,
                      dqw * tw - dqx * tx - dqy * ty - dqz * tz)
    x1, y1, z1, w1 = quat
    x1, y1, z1 = -x1, -y1, -z1
    ew = tw * w1 - tx * x1 - ty * y1 - tz * z1
    ex = tw * x1 + tx * w1 + ty * z1 - tz * y1
    ey = tw * y1 - tx * z1 + ty * w1 + tz * x1
    ez = tw * z1 + tx * y1 - ty * x1 + tz * w1
    if ew < 0.0:
        ew, ex, ey, ez = -ew, -ex, -ey, -ez
    s = math.sqrt(ex * ex + ey * ey + ez * ez)
    f = 2.0 if s < 1e-12 else 2.0 * math.atan2(s, ew) / s
    return ((px, py, pz, tx, ty, tz, tw),
            (px - position[0], py - position[1], pz - position[2], f * ex, f * ey, f * ez))


def _impedance_torque(jac: np.ndarray, e: tuple, v: np.ndarray, gains: _Gains,
                      null_0: np.ndarray, null_x: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Controller torque ``jac^T (k e - d v + d v_d) + null_0 + null_x [q, qd]`` (7,).

    The wrench elementwise in floats, the sums in place, all in the order of the
    formula (numpy's elementwise ops are the same IEEE operations).
    """
    k0, k1, k2, k3, k4, k5 = gains.k_floats
    d0, d1, d2, d3, d4, d5 = gains.d_floats
    b0, b1, b2, b3, b4, b5 = gains.d_vd_floats
    e0, e1, e2, e3, e4, e5 = e
    v0, v1, v2, v3, v4, v5 = v.tolist()
    wrench = [k0 * e0 - d0 * v0 + b0, k1 * e1 - d1 * v1 + b1, k2 * e2 - d2 * v2 + b2,
              k3 * e3 - d3 * v3 + b3, k4 * e4 - d4 * v4 + b4, k5 * e5 - d5 * v5 + b5]
    tau = jac.T @ np.array(wrench)
    tau += null_0
    tau += null_x @ x
    return tau


def _add_friction(tau: np.ndarray, qd: np.ndarray, motor: tuple) -> float:
    """Add the joint friction beyond the motors' static part to ``tau``, in place.

    The motors resist with ``F_s`` while sliding: give back ``F_s - F_c`` faded in over
    the Stribeck velocity (zero at rest), take the viscous part; the command stays within
    the FR3's limits (the friction rarely meets them). Returns the power the friction
    dissipates: this step's ``tau_f`` and the motors' torque at the last step's end speed.
    """
    tau_f = np.copysign(_DROP_NEG * np.expm1(qd * qd * _INV_VS2_NEG), qd)
    tau_f -= FRICTION_VISCOUS * qd
    tau += tau_f
    np.maximum(tau, TORQUE_MIN, out=tau)
    np.minimum(tau, TORQUE_MAX, out=tau)
    return -float((tau_f + motor) @ qd)
