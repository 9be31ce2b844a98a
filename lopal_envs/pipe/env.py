"""``lopal/PipeTrace-v0``: a Franka Research 3 traces an inclined copper pipe with a probe.

The paper's real-world task (Sec. V): trace the pipe from start to end keeping the probe
in contact, avoiding the pipe's supports; loss of contact is the penalty.

==================  ==========================================================================
Action              ``Box(-1, 1, (7,), float32)``: ``a[0:3] * max_speed`` desired linear tip
                    velocity (m/s), ``a[3:6] * max_angular_speed`` desired angular velocity
                    (rad/s), world frame (the desired twist of eq. 5); ``a[6]`` compliance
                    scale ``1 - alpha_h = (a[6] + 1) / 2`` of the impedance (-1: gravity
                    compensation, 1: full stiffness ``K_imp``). Out-of-range values are
                    clipped; NaN/inf or a wrong shape raise ``ValueError``.
Observation         ``Box(low, high, (34,), float32)``: tip pose (6: position, rotation
                    vector), tip twist (6), joint positions (7), joint velocities (7), sensed
                    user wrench (6; the wrist F/T sensor, low-pass ``wrench_cutoff``), gap
                    between tip and pipe surface (1, m), progress (1);
                    clipped to the bounds (``OBS_LOW``/``OBS_HIGH``: +-2 m, +-pi, +-5 m/s,
                    +-20 rad/s, joint limits, 2x velocity limits, +-200 N, +-20 Nm).
Reward              ``100 * delta_progress - 0.1 * penalty - 1.0 * support_collision``.
Penalty             ``info["penalty"]`` = 1.0 when the probe tip is not in contact with the
                    pipe (gap > ``contact_tolerance``, 2 mm by default), else 0.0.
Quality             ``info["quality"]`` in [0, 1] (1 = perfect): the distance from the pipe
                    surface rated continuously, 1 while touching, 0.5 at the penalty's
                    gap, 0 from twice it (:meth:`~lopal_envs.pipe.task.PipeGeometry.gap_quality`
                    has the formula; :meth:`PipeTraceEnv.pose_quality` computes it from poses).
Termination         the probe reaches the pipe's end (arc length within 1 cm of the end and
                    tip within 3 cm of the axis); stepping on raises ``ResetNeeded`` (so
                    does ``step()`` before ``reset()``). Truncation: ``max_episode_steps``
                    (2000).
Policy period       ``dt = n_substeps * 1 ms`` (default 10 ms, 100 Hz); physics and the
                    impedance controller run at 1 kHz.
Robot               the FR3's link inertias and rotor inertia; joint friction (Stribeck +
                    viscous, static breakaway) in every mode unless ``joint_friction=False``.
==================  ==========================================================================

See ``docs/pipe.md`` for the controller, the simulated user and every ``info`` key.
"""

from __future__ import annotations

import math
import time

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded

from lopal_envs._checks import (
    check_bool,
    check_choice,
    check_int,
    check_number,
    reject_unknown,
)
from lopal_envs._quiet import quiet_native_output
from lopal_envs.pipe.render import MirrorScene, PipePainter
from lopal_envs.pipe.robot import (
    ARM_JOINTS,
    HOME,
    JOINT_LOWER,
    JOINT_UPPER,
    JOINT_VELOCITY_MAX,
    WRENCH_CUTOFF,
    FR3Probe,
    quat_error,
    quat_multiply,
    quat_to_matrix,
    rotvec_to_quat,
)
from lopal_envs.pipe.sim import PipeSim
from lopal_envs.pipe.task import (
    CONTACT_TOLERANCE,
    PIPE_RADIUS,
    TIP_RADIUS,
    PipeGeometry,
    make_centerline,
)
from lopal_envs.pipe.user import SimulatedUser, UserParams
from lopal_envs.pipe.viewer import PipeViewer, require_display

__all__ = ["PipeTraceEnv"]

# observation bounds; observations are clipped to them (see the table above)
OBS_HIGH = np.concatenate([
    [2.0, 2.0, 2.0], [np.pi] * 3,  # tip position (m), rotation vector (rad)
    [5.0] * 3, [20.0] * 3,  # tip twist (m/s, rad/s)
    JOINT_UPPER, 2.0 * JOINT_VELOCITY_MAX,  # joint positions (rad), velocities (rad/s)
    [200.0] * 3, [20.0] * 3,  # sensed user wrench (N, Nm)
    [2.0, 1.0],  # gap (m), progress
]).astype(np.float32)
OBS_LOW = -OBS_HIGH
OBS_LOW[32:34] = [-0.05, 0.0]
OBS_LOW[12:19] = JOINT_LOWER
OBS_LOW[19:26] = -2.0 * JOINT_VELOCITY_MAX
OBS_NAMES = (
    "tip_x", "tip_y", "tip_z", "tip_rx", "tip_ry", "tip_rz",
    "tip_vx", "tip_vy", "tip_vz", "tip_wx", "tip_wy", "tip_wz",
    *(f"q{j}" for j in range(1, 8)), *(f"qd{j}" for j in range(1, 8)),
    "force_x", "force_y", "force_z", "torque_x", "torque_y", "torque_z",
    "gap", "progress",
)
PROGRESS_RADIUS = 0.03  # progress only counts while the tip is this close to the axis
END_TOLERANCE = 0.01
START_GAP = 0.001  # the probe starts 1 mm above the pipe's start (in contact)
#: 1 kHz steps per env step by default; the registered episode limit counts these env steps
DEFAULT_N_SUBSTEPS = 10


def episode_steps(n_substeps: int = DEFAULT_N_SUBSTEPS) -> int:
    """``max_episode_steps`` that keeps the registered episode's duration (2000 steps of
    10 ms: 20 s) at ``n_substeps`` ms a step (at ``n_substeps=1``, 2000 steps are 2 s)."""
    import gymnasium as gym

    return gym.spec("lopal/PipeTrace-v0").max_episode_steps * DEFAULT_N_SUBSTEPS // n_substeps


def _display_available() -> bool:
    """Whether ``render_mode="human"``'s window can open here."""
    try:
        require_display()
    except RuntimeError:
        return False
    return True


class PipeTraceEnv(gym.Env):
    """FR3 pipe tracing with a Cartesian variable impedance controller and an energy tank.

    Parameters
    ----------
    pipe : int or array_like of shape (K, 3)
        Seed of a procedurally generated pipe, or the pipe's centerline (m, world frame).
    user : None, SimulatedUser, UserParams or str
        Simulated user applying a wrench at the wrist handle (a preset name such as
        ``"P3"`` is accepted). None: nobody touches the robot. Any object with
        SimulatedUser's ``reset``, ``wrench`` and ``correcting`` works too.
    render_mode : {None, "rgb_array", "human"}
    n_substeps : int
        1 kHz control/physics steps per env step.
    max_speed, max_angular_speed : float
        Twist for a unit action (m/s, rad/s).
    supports : sequence of float
        Arc-length fractions of the support posts.
    support_sides : sequence of float or None
        One +1 (post on the robot's side of the pipe) or -1 (far side) per support; None:
        alternating, starting on the robot's side (the default: (1, -1)).
    contact_tolerance : float
        Gap (m) still counted as contact, in (0, 5 cm].
    led_threshold : float in [0, 1]
        The status LED turns red while the speed scale is below this value.
    leash : float
        The desired position stays within this distance (m) of the tip (the desired
        orientation within ``4 * leash`` rad): no wind-up while blocked or in GC mode.
    joint_friction : bool
        The FR3's joint friction (Stribeck + viscous, static breakaway; ``docs/pipe.md``)
        in every mode, so that moving the arm costs what it costs on the real robot.
        False: frictionless joints (the rotor inertia stays: it is the robot's mass).
    wrench_cutoff : float or None
        Cut-off (Hz) of the 2nd-order Butterworth low-pass on the force-torque sensor,
        run at 1 kHz (Table I's ``f_c = 150``). None: the unfiltered reading.

    Notes
    -----
    Every argument is validated (``ValueError`` naming it). ``copy.deepcopy`` and
    ``pickle`` raise ``TypeError``: the env owns a PyBullet world, which a copy would
    share; make a second env instead (seeded resets are bit-exact).

    Attributes
    ----------
    sim : PipeSim
    robot : FR3Probe
    viewer : PipeViewer or None
        The window of ``render_mode="human"``.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 100}  # 1 / dt
    observation_names = OBS_NAMES
    # the studies' contract: the one action space is twist-driven, Table I's DS gains fit
    twist_action_kwargs: dict = {}
    ds_policy_defaults: dict = {}

    def __init__(self, pipe=0, user=None, render_mode: str | None = None,
                 n_substeps: int = DEFAULT_N_SUBSTEPS, max_speed: float = 0.1,
                 max_angular_speed: float = 0.5, supports=(1 / 3, 2 / 3),
                 support_sides=None, contact_tolerance: float = CONTACT_TOLERANCE,
                 led_threshold: float = 0.7, leash: float = 0.02,
                 joint_friction: bool = True, wrench_cutoff: float | None = WRENCH_CUTOFF):
        check_choice("render_mode", render_mode, (*self.metadata["render_modes"], None))
        joint_friction = check_bool("joint_friction", joint_friction)
        if wrench_cutoff is not None:
            wrench_cutoff = check_number("wrench_cutoff", wrench_cutoff, low=0.0, high=500.0,
                                         low_open=True, high_open=True)
        self.render_mode = render_mode
        if not _display_available():
            # gymnasium's check_env builds every advertised mode: headless, advertise only
            # rgb_array (the class keeps both, so asking for "human" says what is missing)
            self.metadata = {**self.metadata, "render_modes": ["rgb_array"]}
        self.n_substeps = check_int("n_substeps", n_substeps, low=1, high=1000)
        self.physics_dt = 1e-3
        self.dt = self.n_substeps * self.physics_dt
        self.max_speed = check_number("max_speed", max_speed, low=0.0, low_open=True)
        self.max_angular_speed = check_number("max_angular_speed", max_angular_speed,
                                              low=0.0, low_open=True)
        self._twist_scale = np.array([self.max_speed] * 3 + [self.max_angular_speed] * 3)
        self.led_threshold = check_number("led_threshold", led_threshold, low=0.0, high=1.0)
        self.leash = check_number("leash", leash, low=0.0, high=1.0, low_open=True)
        contact_tolerance = check_number("contact_tolerance", contact_tolerance, low=0.0,
                                         high=0.05, low_open=True)
        if isinstance(pipe, (int, np.integer)) and not isinstance(pipe, (bool, np.bool_)):
            self.pipe_seed = check_int("pipe", pipe, low=0)
            centerline = make_centerline(self.pipe_seed)
        elif isinstance(pipe, (bool, np.bool_, str, bytes, float, np.floating)) or pipe is None:
            raise ValueError(f"pipe must be an int seed >= 0 or a (K, 3) centerline array, "
                             f"got {pipe!r}")
        else:
            self.pipe_seed, centerline = None, pipe
        supports, sides = self._check_supports(supports, support_sides)
        self.pipe = PipeGeometry(centerline, supports, sides, contact_tolerance)
        self.user = self._make_user(user)

        self.action_space = spaces.Box(-1.0, 1.0, shape=(7,), dtype=np.float32)
        self.observation_space = spaces.Box(OBS_LOW, OBS_HIGH, dtype=np.float32)
        self.speed_scale = 1.0
        self._needs_reset = True
        self._before = None
        self.viewer = None
        self._mirror = None  # (camera key, MirrorScene) of mirror_scene

        if render_mode == "human":
            require_display()
        with quiet_native_output():  # PyBullet's connect prints "argv[0]=" on stdout
            self.sim = PipeSim(self.physics_dt)
            self.robot = FR3Probe(self.sim.client, self.physics_dt, joint_friction,
                                  wrench_cutoff)
        self._q_start, self._reference_quat = self._start_configuration()
        if render_mode == "human":
            self.viewer = PipeViewer(self.pipe, np.zeros(7))

    @staticmethod
    def _check_supports(supports, support_sides):
        try:
            fractions = [float(f) for f in supports]
        except (TypeError, ValueError):
            raise ValueError(f"supports must be a sequence of arc-length fractions, got "
                             f"{supports!r}") from None
        for f in fractions:
            check_number("supports", f, low=0.05, high=0.95, low_open=True, high_open=True)
        if len(fractions) > 8:
            raise ValueError(f"supports: at most 8 support posts, got {len(fractions)}")
        if support_sides is None:
            return fractions, [1.0 if k % 2 == 0 else -1.0 for k in range(len(fractions))]
        try:
            sides = [float(v) for v in support_sides]
        except (TypeError, ValueError):
            sides = None
        if sides is None or len(sides) != len(fractions) or any(v not in (1.0, -1.0)
                                                                for v in sides):
            raise ValueError(f"support_sides must hold one +1 or -1 per support "
                             f"({len(fractions)}), got {support_sides!r}")
        return fractions, sides

    @staticmethod
    def _make_user(user):
        if isinstance(user, (UserParams, str)):
            return SimulatedUser(user)
        if user is None or all(hasattr(user, a) for a in ("reset", "wrench", "correcting")):
            return user  # a SimulatedUser or any object with its reset/wrench/correcting
        raise ValueError(
            "user must be None, a preset name, UserParams, or an object with SimulatedUser's "
            f"reset(), wrench() and correcting (got {type(user).__name__})")

    def __reduce_ex__(self, protocol):
        # copy.copy, copy.deepcopy and pickle all come here
        raise TypeError(
            "PipeTraceEnv cannot be copied or pickled: it owns a PyBullet world that a copy "
            "would share (stepping one would move the other). Make another env with the "
            "same kwargs instead; reset(seed=...) replays episodes bit-exactly.")

    # ------------------------------------------------------------------ setup
    def _start_configuration(self):
        """Joint positions that put the tip 1 mm above the pipe's start, probe down."""
        self.sim.build(self.pipe)
        self.robot.load(self.sim.table_uid, HOME)
        home_quat = tuple(self.robot.tip_pose()[1])
        start = self.pipe.at(0.0) + self.pipe.top_normal(0.0) * (
            PIPE_RADIUS + TIP_RADIUS + START_GAP)
        return self._inverse_kinematics(start, home_quat, "the pipe's start"), home_quat

    def _inverse_kinematics(self, position, quat, what: str) -> np.ndarray:
        """Joint positions (7,) putting the tip at ``position`` with orientation ``quat``."""
        c, uid = self.sim.client, self.robot.uid
        q = np.clip(self.robot.inverse_kinematics(position, quat, HOME),
                    JOINT_LOWER + 0.05, JOINT_UPPER - 0.05)
        for j in ARM_JOINTS:
            c.resetJointState(uid, j, q[j])
        err = float(np.linalg.norm(self.robot.tip_pose()[0] - np.asarray(position)))
        if err > 2e-3:
            raise ValueError(
                f"{what} {np.round(position, 3).tolist()} is not reachable with the probe "
                f"pointing down (IK error {1000 * err:.1f} mm)")
        return q

    # ------------------------------------------------------------------ helpers
    def twist_to_action(self, twist, speed_scale: float = 1.0, compliance: float = 1.0
                        ) -> np.ndarray:
        """Action for a desired tip twist (m/s, rad/s) and compliance ``1 - alpha_h``.

        ``speed_scale`` (eq. 6) is recorded for the status LED and the simulated user
        (red LED below ``led_threshold``); the twist is used as given (a policy applies
        ``s`` inside eq. 5). The result is clipped to the action space.

        Parameters
        ----------
        twist : array_like, shape (6,)
        speed_scale : float in [0, 1]
        compliance : float in [0, 1]

        Returns
        -------
        ndarray, shape (7,), float32
        """
        twist = np.asarray(twist, dtype=np.float64)
        if twist.shape != (6,):
            raise ValueError(f"twist must have shape (6,), got {twist.shape}")
        if not np.all(np.isfinite(twist)):
            raise ValueError(f"twist contains NaN or inf: {twist}")
        if not 0.0 <= speed_scale <= 1.0:
            raise ValueError(f"speed_scale must lie in [0, 1], got {speed_scale}")
        if not 0.0 <= compliance <= 1.0:
            raise ValueError(f"compliance must lie in [0, 1], got {compliance}")
        self.speed_scale = float(speed_scale)
        action = np.concatenate([twist[:3] / self.max_speed, twist[3:] / self.max_angular_speed,
                                 [2.0 * compliance - 1.0]])
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    @staticmethod
    def episode_steps_for(env_kwargs) -> int:
        """The ``max_episode_steps`` the studies give an env made with ``env_kwargs``
        (:func:`lopal_envs.experiments.contract.make_study_env`): 20 s at any
        ``n_substeps``."""
        return episode_steps(env_kwargs.get("n_substeps", DEFAULT_N_SUBSTEPS))

    def pose_penalties(self, poses) -> np.ndarray:
        """Penalty (1.0: no probe-pipe contact) of arbitrary tip poses, shape (M,) from (M, 6)."""
        return self.pipe.penalties(poses)

    def pose_quality(self, poses) -> np.ndarray:
        """``info["quality"]`` of arbitrary tip poses, shape (M,) from (M, 6), in [0, 1]."""
        return self.pipe.quality(poses)

    def pose_joints(self, pose) -> np.ndarray:
        """Joint positions (7,) putting the tip at a pose (6,) of ``info["pose"]``.

        Inverse kinematics, which moves the simulated robot there: for replays of
        recorded poses, never mid-episode. ``ValueError`` if it is out of reach.
        """
        quat = quat_multiply(rotvec_to_quat(pose[3:]), self._reference_quat)
        return self._inverse_kinematics(pose[:3], quat, "a recorded pose")

    # ------------------------------------------------------------------ videos
    def painter(self, reference=None, detail: str = "fast") -> PipePainter:
        """The frame painter of this env's videos (:class:`~lopal_envs.pipe.render.PipePainter`).

        ``reference``: poses (M, 6) to draw; ``detail``: one of
        :data:`lopal_envs.pipe.render.DETAILS`.
        """
        return PipePainter(self, reference, detail=detail)

    def mirror_scene(self, camera: dict) -> MirrorScene:
        """A render-only copy of the scene for cheap video frames, kept for the next one.

        See :class:`lopal_envs.pipe.render.MirrorScene`; building one costs ~60 ms, so
        every video of this env with this camera shares it (closed with the env).
        """
        key = (camera["width"], camera["height"], tuple(camera["view"]),
               tuple(camera["projection"]))
        if self._mirror is None or self._mirror[0] != key:
            if self._mirror is not None:
                self._mirror[1].close()
            self._mirror = (key, MirrorScene(self.pipe, camera))
        return self._mirror[1]

    def _show(self) -> None:
        """Draw the robot and the LED in the window (``render_mode="human"`` only)."""
        if self.viewer is not None:
            self.viewer.show_robot(self._state[5], self.sim.led)

    def _pose(self, pos: np.ndarray, quat) -> np.ndarray:
        # rotation vector of R R_ref^T, relative to the fixed upright orientation R_ref:
        # continuous (no jump at pi) as long as the probe stays within pi of upright
        return np.concatenate([pos, quat_error(quat, self._reference_quat)])

    def _observe(self, track_progress: bool = True):
        pos, quat, twist = self.robot.tip_state()
        pose = self._pose(pos, quat)
        rot = None if self.user is None else quat_to_matrix(quat)  # only the user needs it
        q, qd = self.robot.joint_state()
        wrench = self.robot.sensed_wrench()
        distance, arc = self.pipe.project_point(pos)
        gap = distance - (PIPE_RADIUS + TIP_RADIUS)
        if track_progress and distance <= PROGRESS_RADIUS:
            self._progress = max(self._progress, arc / self.pipe.length)
            self._at_end = arc >= self.pipe.length - END_TOLERANCE
            if self._at_end:
                self._progress = 1.0
        else:
            self._at_end = False
        self._state = (pos, quat, pose, rot, twist, q, qd, wrench, gap)
        obs = np.concatenate([pose, twist, q, qd, wrench, [gap, self._progress]])
        # np.clip's Python wrapper costs more than the two ufuncs it amounts to
        return np.minimum(np.maximum(obs.astype(np.float32), OBS_LOW), OBS_HIGH)

    def _info(self, support_collision: float) -> dict:
        pose, wrench, gap = self._state[2], self._state[7], self._state[8]
        contact = gap <= self.pipe.contact_tolerance
        return {
            "penalty": 0.0 if contact else 1.0,
            "quality": self.pipe.gap_quality(gap),
            "progress": self._progress,
            "pose": pose.copy(),
            "wrench": wrench.copy(),
            "contact": float(contact),
            "gap": gap,
            "support_collision": support_collision,
            "support_collision_steps": self._support_steps,
            "tank_energy": self.robot.tank,
            "tank_released": self.robot.tank_released,
            "user_energy": self._user_energy,
            "user_impulse": self._user_impulse,
            "user_force_sq_integral": self._user_force_sq,
            "user_peak_force": self._user_peak_force,
            "user_correction_time": self._user_correction_time,
            "user_corrections": self._corrections,
            "user_cocontraction_time": self._user_cocontraction_time,
            "led_red_unattended_time": self._red_unattended_time,
            "friction_energy": self.robot.friction_energy,
            "user_correcting": float(self.user is not None and self.user.correcting),
            "compliance": self._compliance,
            "speed_scale": self.speed_scale,
            "led": self.sim.led,
        }

    def _update_led(self, contact: bool) -> None:
        if self.speed_scale < self.led_threshold:
            self.sim.set_led("red")
        else:
            self.sim.set_led("green" if contact else "off")

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed=None, options=None):
        """Start an episode; ``options={"tip_position": (3,)}`` starts the probe (pointing
        down) at that position instead of 1 mm above the pipe's start (it must be
        reachable: ``ValueError`` otherwise). Other option keys raise ``ValueError``."""
        self._check_open("reset")
        super().reset(seed=seed)
        options = reject_unknown(options, ("tip_position",))
        q_start = self._q_start
        if options.get("tip_position") is not None:
            try:
                tip = np.asarray(options["tip_position"], dtype=np.float64)
            except (TypeError, ValueError):
                tip = np.zeros(0)
            if tip.shape != (3,) or not np.all(np.isfinite(tip)):
                raise ValueError("reset option 'tip_position' must be 3 finite numbers (m), "
                                 f"got {options['tip_position']!r}")
            self.sim.build(self.pipe)
            self.robot.load(self.sim.table_uid, HOME)
            q_start = self._inverse_kinematics(tip, self._reference_quat, "tip_position")
        self.sim.build(self.pipe)  # resetSimulation + reload: bit-exact episodes
        self.robot.load(self.sim.table_uid, q_start)
        self._progress, self._at_end = 0.0, False
        self._support_steps = 0
        self._user_energy = self._user_peak_force = self._user_correction_time = 0.0
        self._user_impulse = self._user_force_sq = self._user_cocontraction_time = 0.0
        self._red_unattended_time = 0.0
        self._corrections, self._was_correcting = 0, False
        self._compliance = 1.0
        self.speed_scale = 1.0
        self._needs_reset = False
        self._before = None
        obs = self._observe(track_progress=False)  # nothing traced yet
        self._target_pos, self._target_quat = self._state[0].copy(), self._state[1]
        if self.user is not None:
            self.user.reset(self.np_random, self.pipe, self.dt,
                            quat_to_matrix(self._reference_quat))
        self._update_led(self._state[8] <= self.pipe.contact_tolerance)
        if self.render_mode == "human":
            self._show()
            self._last_frame = time.perf_counter()
        return obs, self._info(0.0)

    def _check_action(self, action) -> np.ndarray:
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"action must be a numeric array of shape (7,) ({exc})") from exc
        if a.shape != (7,):
            raise ValueError(f"action must have shape (7,), got {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError(f"action contains NaN or inf: {a}")
        return np.minimum(np.maximum(a, -1.0), 1.0)

    def _leash_target(self) -> None:
        pos, quat = self._state[0], self._state[1]
        offset = self._target_pos - pos
        dist = math.sqrt(float(offset @ offset))
        if dist > self.leash:
            self._target_pos = pos + offset * (self.leash / dist)
        delta = np.array(quat_error(self._target_quat, quat))
        angle = math.sqrt(float(delta @ delta))
        limit = 4.0 * self.leash
        if angle > limit:
            self._target_quat = quat_multiply(rotvec_to_quat(delta * (limit / angle)), quat)

    def _check_open(self, call: str) -> None:
        if getattr(self, "sim", None) is None:  # close() dropped the physics server
            raise gym.error.ClosedEnvironmentError(
                f"PipeTraceEnv: {call}() after close(); make a new env")

    def step(self, action):
        self._check_open("step")
        if self._needs_reset:
            raise ResetNeeded("PipeTraceEnv: call reset() before step() (and again after "
                              "an episode has terminated)")
        a = self._check_action(action)
        self._before = self._state[0].copy(), self._state[1]  # for realised_action()
        twist = a[:6] * self._twist_scale
        self._compliance = float(0.5 * (a[6] + 1.0))
        self._leash_target()
        wrench = None
        if self.user is not None:
            s = self._state
            wrench = self.user.wrench(s[0], s[3], s[4], self._compliance, self.speed_scale)
            correcting, dt = bool(self.user.correcting), self.dt
            if correcting:
                self._user_correction_time += dt
                self._corrections += not self._was_correcting
            self._was_correcting = correcting
            force = wrench[:3]
            # the wrench is held for the whole step: the integrals are exact sums
            squared = float(force @ force)
            magnitude = math.sqrt(squared)
            self._user_peak_force = max(self._user_peak_force, magnitude)
            self._user_impulse += magnitude * dt
            self._user_force_sq += squared * dt
            if getattr(self.user, "cocontraction", 1.0) > 1.0:
                self._user_cocontraction_time += dt
            if self.speed_scale < self.led_threshold and not correcting:
                self._red_unattended_time += dt
        self._target_pos, self._target_quat, user_energy = self.robot.control(
            self.n_substeps, self._target_pos, self._target_quat, twist, self._compliance,
            wrench)
        self._user_energy += user_energy
        progress_before = self._progress
        obs = self._observe()
        support = float(self.robot.touches(self.sim.supports_uid))
        self._support_steps += int(support)
        info = self._info(support)
        self._update_led(info["contact"] > 0)
        info["led"] = self.sim.led
        reward = 100.0 * (self._progress - progress_before) - 0.1 * info["penalty"] - support
        if self.render_mode == "human":
            self._show()
            self._sync_real_time()
        self._needs_reset = bool(self._at_end)
        return obs, float(reward), bool(self._at_end), False, info

    def realised_action(self, compliance: float = 1.0) -> np.ndarray:
        """The action whose twist is the motion the last step realised.

        The tip's mean twist over the step, ``(p_1 - p_0) / dt`` and the rotation vector
        of ``R_1 R_0^T`` over ``dt`` (world frame, eq. 5's convention), scaled by
        ``max_speed`` / ``max_angular_speed`` and clipped to the action space, with
        ``a[6] = 2 compliance - 1``. For a kinesthetic (GC) demonstration, where the
        user moved the robot and the commanded action was the constant GC action, it
        is what the robot must command to make that motion by itself (``compliance=1``:
        full stiffness), i.e. an informative action for behaviour cloning / offline RL.

        Returns
        -------
        ndarray, shape (7,), float32
        """
        if self._before is None:
            raise ResetNeeded("realised_action() needs a step() after reset()")
        compliance = check_number("compliance", compliance, low=0.0, high=1.0)
        (p0, q0), (p1, q1) = self._before, self._state[:2]
        linear = (p1 - p0) / self.dt
        angular = np.asarray(quat_error(q1, q0)) / self.dt
        action = np.concatenate([linear / self.max_speed, angular / self.max_angular_speed,
                                 [2.0 * compliance - 1.0]])
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    def _sync_real_time(self) -> None:
        wait = self.dt - (time.perf_counter() - self._last_frame)
        if wait > 0:
            time.sleep(wait)
        self._last_frame = time.perf_counter()

    def render(self):
        if self.render_mode == "rgb_array":
            return self.sim.render()
        return None

    def close(self):
        if getattr(self, "_mirror", None) is not None:
            self._mirror[1].close()
            self._mirror = None
        if getattr(self, "viewer", None) is not None:
            self.viewer.close()
            self.viewer = None
        if getattr(self, "robot", None) is not None:
            self.robot.close()
        if getattr(self, "sim", None) is not None:
            self.sim.close()
            self.sim = None
