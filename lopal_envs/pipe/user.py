"""Simulated user who guides the robot at its wrist handle (kinesthetic teaching).

The user wants the probe on the pipe and moving along it. It is modelled as an
equilibrium-point hand: a *voluntary* part, planned from what the user perceives with a
reaction delay, picks the target -- a point on the pipe's top surface a little ahead of
the perceived probe -- and how stiff to make the hand; the hand's *intrinsic* impedance
(muscle stiffness and viscosity) then pulls the handle towards the target, acting on the
handle's current state without delay, because the hand holds it. A spring perpendicular
to the pipe (the user drives progress with velocity, not position), a damper towards the
intended speed along the pipe, a *voluntary push* along the pipe that the user raises
while the probe (as perceived) moves slower than intended and lowers while it is faster,
a *voluntary steering* force towards the pipe's top line that grows while the probe (as
perceived) is off it (integral actions: what carries a robot with joint friction along
the pipe), a rotational spring/damper towards an upright probe, tremor, force
saturation (strength, serving the damper first) and fatigue that lowers gains and
strength and makes lapses more frequent over time. During a *lapse* the target
drifts off the pipe by a few millimetres, so contact is lost there; lapses come as a
Poisson process drawn from the env's ``np_random``, so different seeds and participants
lose contact in different places.

Modes
-----
``"kinesthetic"``
    Performs the whole task (the paper's gravity-compensation teaching, compliance 0),
    stiffening the hand (co-contraction, as below) while the probe is off the pipe and
    relaxing it (``relax_time``) while it is on.
``"corrective"``
    Shared autonomy: hands off until it judges the robot is going wrong (perceived gap
    to the pipe above ``correction_gap``) or is told to (speed scale below
    ``led_threshold``, the red LED); then guides as above, stiffening the hand
    (co-contraction) while the robot does not yield (``escalation``), until the probe has been back in contact for
    ``release_time``.
``"auto"`` (default)
    Kinesthetic while every commanded compliance of the episode has been 0, corrective
    from the first step with compliance > 0.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass, replace

import numpy as np

from lopal_envs.pipe.task import PIPE_RADIUS, TIP_RADIUS, PipeGeometry

__all__ = ["PARTICIPANTS", "SimulatedUser", "UserParams"]

MODES = ("auto", "kinesthetic", "corrective")


@dataclass(frozen=True)
class UserParams:
    """Parameters of a simulated participant (SI units).

    Attributes
    ----------
    name : str
    speed : float
        Intended tracing speed along the pipe (m/s).
    stiffness, damping : float
        Arm impedance: N/m towards the intended point, Ns/m about the intended velocity.
    rot_stiffness, rot_damping : float
        Nm/rad towards the intended probe orientation, Nms/rad.
    max_force, max_torque : float
        Strength: saturation of the applied force (N) and torque (Nm).
    reaction_delay : float
        Perception delay (s) of the probe's position (for the target and the decisions
        to correct; the hand's impedance acts on the current state).
    press_depth : float
        How far inside the pipe surface the user aims (m), i.e. how hard it presses.
    tremor, tremor_hz : float
        Standard deviation (N) and bandwidth (Hz) of the tremor force.
    fatigue : float
        Rate (1/s): gains and strength scale by ``1 / (1 + fatigue t)``, lapses become
        up to 3x more frequent.
    lapse_rate, lapse_duration, lapse_lift : float
        Attention lapses per second, their length (s) and how far (m) the intended
        point drifts off the pipe during one.
    lookahead : float
        Arc length (m) ahead of the probe at which the user aims (cuts corners in bends).
    tilt : float
        Preferred tilt (rad) of the probe about the pipe tangent (towards a support
        post it can cause a support collision).
    push_gain : float
        Voluntary push along the pipe, N per (m/s) of perceived speed shortfall per s:
        ``push <- clip(push + dt push_gain (speed - v_seen), 0, strength max_force)``.
        The push acts while the user drives the robot (kinesthetic, or correcting a
        robot that has yielded: compliance below ``drive_compliance``) and is dropped
        when the user lets go.
    steer_gain, steer_leak : float
        Voluntary steering across the pipe (N per m of perceived error per s; leak time
        constant, s): ``steer <- steer + dt (steer_gain e_seen - steer / steer_leak)``,
        ``|steer| <= strength max_force``, with ``e_seen`` the perceived probe's offset
        from the pipe's top line, perpendicular to the pipe (towards the pipe only: it
        never lifts the probe). Acts and drops like the push.
    drive_compliance : float
        Corrective mode: the user pushes along the pipe only while the commanded
        compliance is below this (the robot follows the hand); a stiff robot is left to
        drive itself.
    correction_gap, release_time, led_threshold : float
        Corrective mode: see the module docstring.
    escalation, escalation_time : float
        Corrective mode: a robot that does not yield is pushed harder by co-contraction:
        while the probe is off the pipe the hand's stiffness rises linearly, up to
        ``escalation`` times its value after ``escalation_time`` (s) off the pipe, and its
        damping with the square root (constant damping ratio); it holds while the probe
        is back in contact and resets when the user lets go.
    relax_time : float
        Kinesthetic mode: time constant (s) of the co-contraction's decay while the
        probe is on the pipe (it rises as in corrective mode while it is off).
    mode : {"auto", "kinesthetic", "corrective"}
    """

    name: str = "custom"
    speed: float = 0.05
    stiffness: float = 250.0
    damping: float = 35.0
    rot_stiffness: float = 3.0
    rot_damping: float = 0.4
    max_force: float = 25.0
    max_torque: float = 2.0
    reaction_delay: float = 0.12
    press_depth: float = 0.004
    tremor: float = 0.5
    tremor_hz: float = 8.0
    fatigue: float = 0.02
    lapse_rate: float = 0.3
    lapse_duration: float = 0.5
    lapse_lift: float = 0.015
    lookahead: float = 0.03
    tilt: float = 0.0
    push_gain: float = 100.0
    steer_gain: float = 300.0
    steer_leak: float = 1.0
    drive_compliance: float = 0.5
    correction_gap: float = 0.004
    release_time: float = 0.4
    led_threshold: float = 0.7
    escalation: float = 8.0
    escalation_time: float = 1.0
    relax_time: float = 1.0
    mode: str = "auto"

    def __post_init__(self):
        for name, value in asdict(self).items():
            if name in ("name", "mode"):
                continue
            if not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise ValueError(f"UserParams.{name} must be a finite number, got {value!r}")
            if name != "tilt" and value < 0:
                raise ValueError(f"UserParams.{name} must be >= 0, got {value}")
        if self.mode not in MODES:
            raise ValueError(f"UserParams.mode must be one of {MODES}, got {self.mode!r}")
        if self.speed <= 0 or self.max_force <= 0:
            raise ValueError("UserParams.speed and max_force must be positive")
        if self.steer_leak <= 0:
            raise ValueError("UserParams.steer_leak must be positive")
        if self.escalation < 1:
            raise ValueError("UserParams.escalation must be >= 1")


# Eight "participants" (the paper's study had 8): skill (gains, delay, lapses), strength
# (max force), fatigue, tracing speed and style (tilt, lookahead) vary.
PARTICIPANTS = {
    p.name: p for p in (
        UserParams("P1", speed=0.050, stiffness=300, damping=40, reaction_delay=0.10,
                   lapse_rate=0.20, fatigue=0.01, tremor=0.4),
        UserParams("P2", speed=0.060, stiffness=220, damping=30, reaction_delay=0.14,
                   lapse_rate=0.35, fatigue=0.03, tremor=0.6, lookahead=0.04),
        UserParams("P3", speed=0.045, stiffness=260, damping=38, reaction_delay=0.12,
                   lapse_rate=0.25, fatigue=0.05, max_force=15, tilt=0.15),
        UserParams("P4", speed=0.070, stiffness=200, damping=28, reaction_delay=0.16,
                   lapse_rate=0.45, fatigue=0.02, tremor=0.8, lookahead=0.05),
        UserParams("P5", speed=0.040, stiffness=320, damping=45, reaction_delay=0.09,
                   lapse_rate=0.15, fatigue=0.015, press_depth=0.005),
        UserParams("P6", speed=0.055, stiffness=240, damping=34, reaction_delay=0.13,
                   lapse_rate=0.30, fatigue=0.04, lapse_lift=0.02, tilt=-0.12),
        UserParams("P7", speed=0.065, stiffness=280, damping=36, reaction_delay=0.11,
                   lapse_rate=0.30, fatigue=0.025, max_force=18, tremor=0.7),
        UserParams("P8", speed=0.050, stiffness=210, damping=32, reaction_delay=0.15,
                   lapse_rate=0.40, fatigue=0.035, lapse_duration=0.7, lookahead=0.035),
    )
}


class SimulatedUser:
    """A simulated participant applying a wrench at the robot's wrist handle.

    Parameters
    ----------
    params : UserParams or str, optional
        Parameters, or the name of a preset in :data:`PARTICIPANTS` ("P1" ... "P8").
    **overrides
        Fields of :class:`UserParams` to replace (e.g. ``mode="corrective"``).

    Attributes
    ----------
    correcting : bool
        Whether the user applied a guiding wrench at the last call.
    cocontraction : float
        Factor (>= 1) by which co-contraction raised the hand's stiffness at the last
        call (1.0: relaxed, or not guiding).
    """

    def __init__(self, params: UserParams | str | None = None, **overrides):
        if params is None:
            params = PARTICIPANTS["P1"]
        elif isinstance(params, str):
            if params not in PARTICIPANTS:
                raise ValueError(
                    f"unknown participant preset {params!r}; known: {', '.join(PARTICIPANTS)}")
            params = PARTICIPANTS[params]
        elif not isinstance(params, UserParams):
            raise TypeError(f"params must be UserParams or a preset name, got {type(params)}")
        self.params = replace(params, **overrides) if overrides else params
        self.correcting = False

    def reset(self, rng: np.random.Generator, pipe: PipeGeometry, dt: float,
              upright: np.ndarray) -> None:
        """Start an episode.

        Parameters
        ----------
        rng : numpy.random.Generator
            The env's ``np_random`` (every random draw of the user comes from it).
        pipe : PipeGeometry
        dt : float
            Period (s) at which :meth:`wrench` will be called.
        upright : ndarray, shape (3, 3)
            The probe orientation the user considers upright (world frame).
        """
        p = self.params
        self.rng, self.pipe, self.dt = rng, pipe, float(dt)
        self.upright = np.asarray(upright, dtype=np.float64)
        self.time = 0.0
        self.arc = 0.0
        self.kinesthetic = p.mode != "corrective"
        self.correcting = False
        self.cocontraction = 1.0
        self.in_contact_for = 0.0
        self.correcting_for = 0.0
        self.lapse_left = 0.0
        self.lapse_offset = np.zeros(3)
        self.tremor_state = np.zeros(6)
        self.tremor_keep = math.exp(-2.0 * math.pi * p.tremor_hz * self.dt)
        self._tremor_gain = math.sqrt(1.0 - self.tremor_keep * self.tremor_keep)
        self._tremor_scale = np.array([p.tremor] * 3 + [0.05 * p.tremor] * 3)
        self.push = 0.0
        self.steer = np.zeros(3)
        self.history = deque(maxlen=int(round(p.reaction_delay / self.dt)) + 1)

    # ------------------------------------------------------------------ helpers
    def _intended_orientation(self, arc: float) -> np.ndarray:
        if self.params.tilt == 0.0:
            return self.upright
        t = self.pipe.tangent(arc)
        x, y, z = t * math.sin(0.5 * self.params.tilt)
        w = math.cos(0.5 * self.params.tilt)
        rot = np.array([
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ])
        return rot @ self.upright

    @staticmethod
    def _rotation_error(target: np.ndarray, current: np.ndarray) -> np.ndarray:
        """Rotation vector of ``target current^T`` (small-to-moderate angles)."""
        r = target @ current.T
        angle = math.acos(max(-1.0, min(1.0, 0.5 * (r[0, 0] + r[1, 1] + r[2, 2] - 1.0))))
        axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
        s = math.sin(angle)
        return 0.5 * axis if s < 1e-9 else axis * (angle / (2.0 * s))

    # ------------------------------------------------------------------ policy
    def wrench(self, position: np.ndarray, rotation: np.ndarray, twist: np.ndarray,
               compliance: float, speed_scale: float) -> np.ndarray:
        """The wrench the user applies at the handle during the next policy step.

        Parameters
        ----------
        position : ndarray, shape (3,)
            Probe tip position (m).
        rotation : ndarray, shape (3, 3)
            Probe orientation.
        twist : ndarray, shape (6,)
            Probe tip twist (m/s, rad/s).
        compliance : float
            Compliance scale ``1 - alpha_h`` the controller is commanded to use now.
        speed_scale : float
            The policy's speed scale (red LED below ``led_threshold``).

        Returns
        -------
        ndarray, shape (6,)
            Force (N) and torque (Nm) in the world frame.
        """
        p, dt = self.params, self.dt
        self.time += dt
        if p.mode == "auto" and compliance > 0.0:
            self.kinesthetic = False
        seen_pos, seen_twist, gap = self._perceive(position, twist)
        strength = 1.0 / (1.0 + p.fatigue * self.time)
        self._update_lapse(strength)
        self._update_tremor()
        in_contact = gap <= self.pipe.contact_tolerance
        if self.kinesthetic:
            cocontraction = self._kinesthetic_cocontraction(in_contact)
        else:
            cocontraction = self._corrective_cocontraction(gap, in_contact, speed_scale)
        self.cocontraction = cocontraction if self.correcting else 1.0
        if not self.correcting:
            self.push, self.steer = 0.0, np.zeros(3)
            return np.zeros(6)
        target_arc, target, tangent, speed = self._hand_target()
        if self.kinesthetic or compliance < p.drive_compliance:
            self._update_voluntary(seen_pos, seen_twist, target_arc, target, tangent, speed,
                                   strength)
        else:
            self.push, self.steer = 0.0, np.zeros(3)
        return self._hand_wrench(position, rotation, twist, target, tangent, speed, strength,
                                 cocontraction)

    def _perceive(self, position: np.ndarray, twist: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, float]:
        """The probe's pose as the user perceives it (reaction delay) and its gap (m).

        Also moves the user's arc along the pipe: it only advances while the perceived
        probe is near the pipe.
        """
        self.history.append((position, twist))  # the env hands over fresh arrays
        seen_pos, seen_twist = self.history[0]
        gap_dist, arc = self.pipe.project_point(seen_pos)
        gap = gap_dist - (PIPE_RADIUS + TIP_RADIUS)
        self.arc = max(self.arc, arc) if gap < 0.03 else arc
        return seen_pos, seen_twist, gap

    def _kinesthetic_cocontraction(self, in_contact: bool) -> float:
        """Stiffness factor while teaching kinesthetically (the user always corrects).

        The hand stiffens while the probe is off the pipe and relaxes while it is on.
        """
        p, dt = self.params, self.dt
        self.correcting = True
        if in_contact:
            self.correcting_for *= math.exp(-dt / p.relax_time) if p.relax_time > 0 else 0.0
        else:
            self.correcting_for = min(self.correcting_for + dt, p.escalation_time)
        if p.escalation_time > 0:
            ramp = min(self.correcting_for / p.escalation_time, 1.0)
        else:
            ramp = 0.0 if in_contact else 1.0
        return 1.0 + (p.escalation - 1.0) * ramp

    def _corrective_cocontraction(self, gap: float, in_contact: bool, speed_scale: float
                               ) -> float:
        """Stiffness factor in corrective mode: whether and how hard the user corrects.

        The user takes over when the probe is ``correction_gap`` off the pipe or the LED
        turns red (``speed_scale`` below ``led_threshold``) and lets go after
        ``release_time`` back in contact.
        """
        p, dt = self.params, self.dt
        self.in_contact_for = self.in_contact_for + dt if in_contact else 0.0
        told = speed_scale < p.led_threshold
        if gap > p.correction_gap or told:
            self.correcting = True
        elif self.correcting and self.in_contact_for >= p.release_time:
            self.correcting = False
        # effort builds up while the probe stays off the pipe, holds once it is back
        # on, and is gone when the user lets go
        if not self.correcting:
            self.correcting_for = 0.0
        elif not in_contact:
            self.correcting_for += dt
        if p.escalation_time > 0:
            ramp = min(self.correcting_for / p.escalation_time, 1.0)
        else:
            ramp = 1.0
        return 1.0 + (p.escalation - 1.0) * ramp

    def _hand_target(self) -> tuple[float, np.ndarray, np.ndarray, float]:
        """Where the hand should go: its arc, point, the pipe's tangent and the speed.

        A point on the pipe's top surface ahead of the perceived probe (so the target is
        bounded by the pipe geometry), plus the lapse's offset; the speed drops to 0 at
        the pipe's end.
        """
        p, pipe = self.params, self.pipe
        target_arc = min(self.arc + p.lookahead, pipe.length)
        tangent = pipe.tangent(self.arc)
        target = (pipe.at(target_arc)
                  + pipe.top_normal(target_arc) * (PIPE_RADIUS + TIP_RADIUS - p.press_depth)
                  + self.lapse_offset)
        speed = p.speed if self.arc < self.pipe.length - 1e-3 else 0.0
        return target_arc, target, tangent, speed

    def _update_voluntary(self, seen_pos: np.ndarray, seen_twist: np.ndarray,
                          target_arc: float, target: np.ndarray, tangent: np.ndarray,
                          speed: float, strength: float) -> None:
        """Adapt the voluntary push along the pipe and the steering across it.

        Both follow what the user perceives: the speed shortfall, the offset from the
        pipe's top line; both within the user's strength.
        """
        p, dt = self.params, self.dt
        shortfall = speed - float(seen_twist[:3] @ tangent)
        limit = strength * p.max_force
        self.push = min(max(self.push + dt * p.push_gain * shortfall, 0.0), limit)
        normal = self.pipe.top_normal(target_arc)
        offset = target - seen_pos + p.press_depth * normal  # to the surface, not into it
        offset -= (offset @ tangent) * tangent
        down = float(offset @ normal)
        if down > 0.0:  # the probe is on (or in) the surface: never lift it
            offset -= down * normal
        self.steer += dt * (p.steer_gain * offset - self.steer / p.steer_leak)
        size = math.sqrt(float(self.steer @ self.steer))
        if size > limit:
            self.steer *= limit / size

    def _hand_wrench(self, position: np.ndarray, rotation: np.ndarray, twist: np.ndarray,
                     target: np.ndarray, tangent: np.ndarray, speed: float, strength: float,
                     cocontraction: float) -> np.ndarray:
        """The hand's wrench (6,): the voluntary push and steer on its intrinsic impedance.

        The hand holds the handle, so its muscle stiffness and viscosity act on the
        handle's *current* state without neural delay (a delayed spring on a compliant
        arm oscillates); co-contraction raises the damping with the stiffness (constant
        damping ratio).
        """
        p = self.params
        error = target - position
        error -= (error @ tangent) * tangent  # progress is driven by velocity, not position
        gain = strength * p.stiffness * cocontraction
        damping = p.damping * math.sqrt(cocontraction)
        spring = gain * error + self.push * tangent + self.steer + self.tremor_state[:3]
        damper = damping * (speed * tangent - twist[:3])
        rot_err = self._rotation_error(self._intended_orientation(self.arc), rotation)
        rot_spring = strength * p.rot_stiffness * rot_err + self.tremor_state[3:]
        rot_damper = -p.rot_damping * twist[3:]
        force = self._saturate(spring, damper, strength * p.max_force)
        torque = self._saturate(rot_spring, rot_damper, strength * p.max_torque)
        return np.concatenate([force, torque])

    @staticmethod
    def _saturate(active: np.ndarray, damper: np.ndarray, limit: float) -> np.ndarray:
        """``|active + damper| <= limit`` with the damper served first.

        Strength limits what the muscles can push; scaling the sum would scale the
        damping down with it exactly when the hand is pushing hardest (and undamped, a
        saturated hand drives a compliant arm into a growing oscillation). So the damper
        gets up to the whole limit and the active part the rest.
        """
        dn = math.sqrt(float(damper @ damper))
        if dn >= limit:
            return damper * (limit / dn)
        total = active + damper
        if math.sqrt(float(total @ total)) <= limit:
            return total
        # largest scale in [0, 1] with |damper + scale * active| = limit
        aa, ad = float(active @ active), float(active @ damper)
        scale = (-ad + math.sqrt(ad * ad + aa * (limit * limit - dn * dn))) / aa
        return damper + scale * active

    def _update_lapse(self, strength: float) -> None:
        p = self.params
        if self.lapse_left > 0.0:
            self.lapse_left -= self.dt
            if self.lapse_left <= 0.0:
                self.lapse_offset = np.zeros(3)
            return
        rate = p.lapse_rate * (1.0 + 2.0 * (1.0 - strength))
        if self.rng.random() < rate * self.dt:
            self.lapse_left = p.lapse_duration * self.rng.uniform(0.5, 1.5)
            # drift up and to a random side of the pipe
            normal = self.pipe.top_normal(self.arc)
            side = np.cross(self.pipe.tangent(self.arc), normal)
            angle = self.rng.uniform(-0.3 * math.pi, 0.3 * math.pi)
            direction = math.cos(angle) * normal + math.sin(angle) * side
            self.lapse_offset = p.lapse_lift * self.rng.uniform(0.7, 1.3) * direction

    def _update_tremor(self) -> None:
        noise = self.rng.standard_normal(6) * self._tremor_scale
        self.tremor_state = self.tremor_keep * self.tremor_state + self._tremor_gain * noise
