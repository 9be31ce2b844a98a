"""The robot part of the car env: a rigid body on four tyres, and its speed controller.

The body is a pymunk rigid body; every physics substep :meth:`Car.step` applies the
tyre forces of a bicycle model (front and rear axle):

- lateral grip: ``F_y = -C * alpha`` with the slip angle ``alpha = atan2(v_lat, |v_long|)``,
  saturated at the friction limit ``mu * N`` of the axle, and never more than the force
  that would cancel the axle's lateral velocity within one substep (this keeps the
  explicit integration stable at walking speed, where ``alpha`` is ill-conditioned);
- the rear axle shares its friction circle between drive and grip (the drive may use
  at most ``traction`` of it), so full throttle in a bend loosens the rear;
- engine force ``throttle * min(F_max, P / |v|)`` at the rear axle, braking on both
  axles, rolling resistance and aerodynamic drag, the resistive forces capped so that
  they stop the car but never push it backwards;
- steering: the front wheel angle follows the command at a limited rate.

Off the road the grip ``mu`` drops and rolling resistance grows (grass), so mistakes
cost time as well as penalties.

These are plain formulas evaluated in Python floats: pymunk has no tyre model, and numpy
calls on 2-vectors would cost more than the arithmetic itself at these step rates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymunk._chipmunk import lib as _chipmunk

__all__ = ["Car", "CarParams", "track_velocity"]

GRAVITY = 9.81
# The substep loop calls Chipmunk's body accessors (pymunk's own C binding, the calls
# pymunk's Body properties make) directly: the properties add a __setattr__ hook and a
# Vec2d per read, two thirds of the env's Python time per substep. Same calls, same
# results, bit for bit.
_GET_VELOCITY = _chipmunk.cpBodyGetVelocity
_GET_ANGLE = _chipmunk.cpBodyGetAngle
_GET_ANGULAR_VELOCITY = _chipmunk.cpBodyGetAngularVelocity
_SET_FORCE = _chipmunk.cpBodySetForce
_SET_TORQUE = _chipmunk.cpBodySetTorque


@dataclass(frozen=True)
class CarParams:
    """Physical parameters of the car (SI units)."""

    mass: float = 1200.0
    length: float = 4.4
    width: float = 1.9
    front_axle: float = 1.3  # CoG to front axle
    rear_axle: float = 1.4  # CoG to rear axle
    max_steer: float = 0.6  # front wheel angle at full lock, rad
    steer_rate: float = 2.5  # rad/s
    cornering_stiffness: float = 80000.0  # N/rad per axle
    engine_force: float = 5000.0  # N
    engine_power: float = 80000.0  # W
    traction: float = 0.45  # share of the rear friction limit the drive can use
    brake_force: float = 10000.0  # N
    drag: float = 2.5  # N / (m/s)^2
    grip_road: float = 1.0
    grip_grass: float = 0.9
    rolling_road: float = 0.015
    rolling_grass: float = 0.08
    front_grip: float = 0.85  # front axle friction relative to mu: understeer at the limit

    @property
    def wheelbase(self) -> float:
        return self.front_axle + self.rear_axle


class Car:
    """The car: a pymunk body plus tyre forces, stepped by :meth:`step`.

    Parameters
    ----------
    sim : Simulation
    params : CarParams
    """

    def __init__(self, sim, params: CarParams = CarParams()):
        self.sim = sim
        self.params = params
        self.body = sim.add_body(params.mass, (params.length, params.width))
        self.steer_angle = 0.0
        p = params
        wheelbase = p.wheelbase
        self._normal_front = p.mass * GRAVITY * p.rear_axle / wheelbase
        self._normal_rear = p.mass * GRAVITY * p.front_axle / wheelbase
        inertia = self.body.moment
        # Mass seen by a lateral impulse at each axle (translation + rotation), halved
        # because both axles act in the same substep.
        self._lat_mass_front = 0.5 / (1.0 / p.mass + p.front_axle**2 / inertia)
        self._lat_mass_rear = 0.5 / (1.0 / p.mass + p.rear_axle**2 / inertia)
        self._max_steer = p.max_steer
        self._max_steer_change = p.steer_rate * sim.dt
        h = sim.timestep

        def constants(mu, rolling):
            return (p.front_grip * mu * self._normal_front, (mu * self._normal_rear) ** 2,
                    p.traction * mu * self._normal_rear, rolling * p.mass * GRAVITY,
                    p.cornering_stiffness, p.front_axle, p.rear_axle,
                    self._lat_mass_front / h, self._lat_mass_rear / h, p.mass / h,
                    p.engine_force, p.engine_power, p.brake_force, p.drag, h)

        # per-step constants, unpacked at once (attribute look-ups cost per step)
        self._constants_road = constants(p.grip_road, p.rolling_road)
        self._constants_grass = constants(p.grip_grass, p.rolling_grass)

    def reset(self, x: float, y: float, heading: float, speed: float = 0.0) -> None:
        """Place the car at rest (or at ``speed`` along ``heading``) with wheels straight."""
        body = self.body
        body.position = (x, y)
        body.angle = heading
        body.velocity = (speed * math.cos(heading), speed * math.sin(heading))
        body.angular_velocity = 0.0
        body.force = (0.0, 0.0)
        body.torque = 0.0
        self.steer_angle = 0.0

    def step(self, steer: float, throttle: float, brake: float, on_road: bool) -> None:
        """Advance one control step (all substeps).

        Parameters
        ----------
        steer : float
            Steering command in [-1, 1]; -1 is full left, +1 full right (as CarRacing).
        throttle, brake : float
            In [0, 1].
        on_road : bool
            Road or grass grip and rolling resistance for this step.
        """
        sim = self.sim
        # steering actuator: rate-limited towards the commanded wheel angle (left > 0)
        change = -steer * self._max_steer - self.steer_angle
        max_change = self._max_steer_change
        if change > max_change:
            change = max_change
        elif change < -max_change:
            change = -max_change
        delta = self.steer_angle + change
        self.steer_angle = delta
        cos_d, sin_d = math.cos(delta), math.sin(delta)
        (limit_f, limit_r2, traction, rolling, stiffness, a, b, m_f_h, m_r_h, mass_h,
         engine_force, engine_power, brake_force, drag, h) = (
            self._constants_road if on_road else self._constants_grass)
        drive_max = throttle * engine_force
        if drive_max > traction:
            drive_max = traction
        power = throttle * engine_power
        resist_base = brake * brake_force + rolling
        body = self.body._body  # Chipmunk's cpBody
        space_step = sim.space.step
        set_force, set_torque = _SET_FORCE, _SET_TORQUE
        get_velocity, get_angle, get_yaw_rate = (_GET_VELOCITY, _GET_ANGLE,
                                                 _GET_ANGULAR_VELOCITY)
        atan2, sqrt, cos, sin = math.atan2, math.sqrt, math.cos, math.sin
        grip_f = cos_d * a  # lever arm of the front lateral force
        for _ in range(sim.substeps):
            angle = get_angle(body)
            c, s = cos(angle), sin(angle)
            velocity = get_velocity(body)
            vx, vy = velocity.x, velocity.y
            yaw_rate = get_yaw_rate(body)
            u = c * vx + s * vy  # forward speed
            v = c * vy - s * vx  # lateral speed (left > 0)
            abs_u = u if u >= 0.0 else -u
            # front axle, in the wheel frame
            v_front = v + yaw_rate * a
            f_long = cos_d * u + sin_d * v_front
            f_lat = cos_d * v_front - sin_d * u
            force_f = -stiffness * atan2(f_lat, (f_long if f_long >= 0.0 else -f_long) + 1e-3)
            cap = m_f_h * (f_lat if f_lat >= 0.0 else -f_lat)
            if cap > limit_f:
                cap = limit_f
            if force_f > cap:
                force_f = cap
            elif force_f < -cap:
                force_f = -cap
            # rear axle: drive and grip share the friction circle
            r_lat = v - yaw_rate * b
            drive = power / abs_u if abs_u > 1.0 else power
            if drive > drive_max:
                drive = drive_max
            force_r = -stiffness * atan2(r_lat, abs_u + 1e-3)
            cap = m_r_h * (r_lat if r_lat >= 0.0 else -r_lat)
            grip_left = sqrt(limit_r2 - drive * drive)
            if cap > grip_left:
                cap = grip_left
            if force_r > cap:
                force_r = cap
            elif force_r < -cap:
                force_r = -cap
            # resistive forces oppose the motion but cannot reverse it within a substep
            resist = resist_base + drag * u * u
            stop = mass_h * abs_u
            if resist > stop:
                resist = stop
            fx = (drive - resist if u >= 0.0 else drive + resist) - sin_d * force_f
            fy = cos_d * force_f + force_r
            set_force(body, (c * fx - s * fy, s * fx + c * fy))
            set_torque(body, grip_f * force_f - b * force_r)
            space_step(h)


def track_velocity(desired_vx: float, desired_vy: float, heading: float, forward_speed: float,
                   wheelbase: float, max_steer: float):
    """Low-level controller: steering, throttle and brake that track a planar velocity.

    The car turns its heading towards the desired direction (a yaw-rate demand
    proportional to the heading error, turned into a wheel angle by the kinematic
    bicycle relation ``delta = atan(L r / u)``) and tracks the desired speed's component
    along its heading with a proportional throttle / brake. Below 0.3 m/s desired it
    brakes to a stop.

    Returns
    -------
    tuple of float
        ``(steer in [-1, 1], throttle in [0, 1], brake in [0, 1])``.
    """
    speed = math.hypot(desired_vx, desired_vy)
    if speed < 0.3:
        return 0.0, 0.0, 1.0 if forward_speed > 0.05 else 0.0
    error = math.atan2(desired_vy, desired_vx) - heading
    error = (error + math.pi) % (2.0 * math.pi) - math.pi
    yaw_rate = 3.0 * error
    delta = math.atan(wheelbase * yaw_rate / max(forward_speed, 2.0))
    steer = max(-1.0, min(1.0, -delta / max_steer))
    # slow down for a large heading error but keep rolling so that the car can turn
    target = max(speed * math.cos(error), min(speed, 2.0))
    speed_error = target - forward_speed
    throttle = max(0.0, min(1.0, 0.4 * speed_error))
    brake = max(0.0, min(1.0, -0.3 * speed_error))
    return steer, throttle, brake
