"""``lopal/CarTrack-v0``: a top-down car on a closed 2D track, penalised off the road."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lopal_envs.car.car import Car, CarParams, track_velocity
from lopal_envs.car.sim import Simulation
from lopal_envs.car.track import LOOKAHEAD, make_track

__all__ = ["DEFAULT_TRACK", "CarTrackEnv"]

# Seed of the default track (the one the shipped demonstrations drive).
DEFAULT_TRACK = 7

_OBS_NAMES = (
    "x", "y", "cos_heading", "sin_heading", "forward_speed", "lateral_speed", "yaw_rate",
    "steer_angle", "lateral_offset", "heading_error",
    *(f"curvature_{int(d)}m" for d in LOOKAHEAD), "progress",
)


class CarTrackEnv(gym.Env):
    """Drive one lap of a closed track; every step off the road is penalised.

    Physics: a pymunk rigid body with a bicycle tyre model (saturating lateral grip,
    shared friction circle at the driven rear axle, rolling resistance, drag,
    rate-limited steering; :mod:`lopal_envs.car.car`), ``substeps`` physics steps per
    control step of ``dt = 0.02`` s (50 Hz). Off the road (grass) grip and rolling
    resistance change, so mistakes also cost time.

    ============== ===============================================================
    Action (raw)   ``Box([-1, 0, 0], [1, 1, 1])`` float32: steer (-1 full left, +1
                   full right: the wheel angle follows at a limited rate), throttle,
                   brake, as CarRacing. Finite values outside the box are clipped.
    Action         ``Box(-1, 1, (2,))`` float32: desired planar velocity in the world
    (velocity)     frame, ``action * max_speed`` m/s; a built-in controller
                   (:func:`~lopal_envs.car.car.track_velocity`) turns it into steer /
                   throttle / brake. Use :meth:`twist_to_action` to build it.
    Observation    ``Box`` float32 (16,), finite bounds: ``x, y`` (m), ``cos, sin`` of
                   the heading, forward and lateral speed (m/s), yaw rate (rad/s),
                   wheel angle / max angle, signed lateral offset from the centerline
                   (m, left > 0), heading error to the road direction (rad), road
                   curvature (1/m, left > 0) at 0, 10, 20, 35, 50 m ahead, progress.
    Reward         ``100 * ds / L - penalty_weight * penalty - time_cost`` per step,
                   ``ds``: arc length gained along the centerline (negative when
                   driving backwards), ``L``: lap length; ``- exit_penalty`` once when
                   leaving the playfield. A lap is worth 100, so the best return is a
                   fast lap without penalties.
    Penalty        ``info["penalty"]`` = 1.0 while the car's centre is more than
                   ``track_width / 2`` from the centerline, else 0.0.
    Termination    the lap is complete (``progress`` reaches 1), or the car is more
                   than ``playfield_margin`` m outside the track's bounding box, or
                   (only with ``terminate_on_penalty=True``, for RL training) the first
                   penalised step.
    Truncation     ``max_episode_steps`` of the registration (TimeLimit).
    info           same keys at reset and every step: ``penalty``, ``pose``
                   (ndarray [x, y] float64), ``progress`` (fraction of the lap by arc
                   length, tracked continuously: shortcuts and reversing do not
                   advance it), ``lap_time`` (s), ``speed`` (m/s),
                   ``lateral_offset`` (m).
    ============== ===============================================================

    Parameters
    ----------
    track : int or array_like of shape (K, 2)
        Seed of a generated track (default :data:`DEFAULT_TRACK`), or a closed
        centerline (validated: >= 4 distinct finite points, not self-intersecting).
    track_width : float
        Road width, metres (default 10).
    action_mode : {"raw", "velocity"}
    render_mode : {None, "human", "rgb_array"}
    max_speed : float
        Speed (m/s) of a velocity-mode action component of 1 (default 20).
    substeps : int
        Physics steps per control step (default 3).
    start_offset_noise, start_heading_noise : float
        Half-widths (m, rad) of the uniform noise on the start pose, drawn from
        ``self.np_random`` at reset.
    penalty_weight, time_cost, exit_penalty : float
        Reward terms (see the table).
    playfield_margin : float
        Metres around the track's bounding box before the episode terminates.
    terminate_on_penalty : bool
        End the episode at the first step off the road (default False). For RL: an
        attempt that has failed stops there instead of wandering on the grass until the
        time limit, so episodes are attempts at a penalty-free lap.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 50}
    # DS gains (eq. 5) for trajectory policies driving this car: Table I's 47/s suits a
    # stiff robot arm; the car accelerates at ~2 m/s^2, so that gain makes the commanded
    # speed chatter and laps take ~2x longer. 10/s tracks the reference smoothly.
    ds_policy_defaults = {"k_ds_translation": 10.0}
    # gym.make kwargs of the action space that twist_to_action serves (the studies' contract)
    twist_action_kwargs = {"action_mode": "velocity"}

    def __init__(self, track=DEFAULT_TRACK, track_width: float = 10.0,
                 action_mode: str = "raw", render_mode: str | None = None,
                 max_speed: float = 20.0, substeps: int = 3,
                 start_offset_noise: float = 0.5, start_heading_noise: float = 0.05,
                 penalty_weight: float = 1.0, time_cost: float = 0.02,
                 exit_penalty: float = 100.0, playfield_margin: float = 30.0,
                 terminate_on_penalty: bool = False):
        if action_mode not in ("raw", "velocity"):
            raise ValueError(f"action_mode must be 'raw' or 'velocity', got {action_mode!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, "
                f"got {render_mode!r}"
            )
        if not (math.isfinite(max_speed) and max_speed > 0):
            raise ValueError(f"max_speed must be a positive number, got {max_speed}")
        self.track = make_track(track, track_width)
        # what `track` was, JSON-friendly (recorded in demonstrations' meta)
        is_seed = isinstance(track, (int, np.integer)) and not isinstance(track, bool)
        self.track_spec = int(track) if is_seed else "custom"
        self.action_mode = action_mode
        self.last_speed_scale = 1.0
        self._raw = action_mode == "raw"
        self.render_mode = render_mode
        self.max_speed = float(max_speed)
        self.start_offset_noise = float(start_offset_noise)
        self.start_heading_noise = float(start_heading_noise)
        self.penalty_weight = float(penalty_weight)
        self.time_cost = float(time_cost)
        self.exit_penalty = float(exit_penalty)
        self.terminate_on_penalty = bool(terminate_on_penalty)

        self._lap_length = self.track.length
        self._progress_reward = 100.0 / self.track.length  # per metre of arc length
        self.sim = Simulation(dt=0.02, substeps=substeps)
        self.dt = self.sim.dt
        self.car = Car(self.sim, CarParams())
        self._inv_max_steer = 1.0 / self.car.params.max_steer
        self._half_width = self.track.half_width

        lo, hi = self.track.bounds
        self._play_box = (*(lo - playfield_margin).tolist(), *(hi + playfield_margin).tolist())
        # observation bounds: a car may overshoot the playfield by one step of travel;
        # the lateral offset is a distance to a centerline point, so within the diagonal
        pad = playfield_margin + 10.0
        diag = float(np.hypot(*(hi - lo + 2 * pad)))
        k_max = max(1.0, float(np.max(np.abs(self.track.curvature))))
        n_look = len(LOOKAHEAD)
        low = np.array([lo[0] - pad, lo[1] - pad, -1, -1, -60, -60, -20, -1, -diag, -np.pi]
                       + [-k_max] * n_look + [0.0], dtype=np.float32)
        high = np.array([hi[0] + pad, hi[1] + pad, 1, 1, 60, 60, 20, 1, diag, np.pi]
                        + [k_max] * n_look + [1.0], dtype=np.float32)
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self._clip_box = (float(low[0]), float(low[1]), float(high[0]), float(high[1]),
                          float(high[4]), float(high[6]))
        if action_mode == "raw":
            self.action_space = spaces.Box(np.array([-1, 0, 0], dtype=np.float32),
                                           np.array([1, 1, 1], dtype=np.float32),
                                           dtype=np.float32)
        else:
            self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._action_shape = self.action_space.shape
        self._action_low = self.action_space.low.tolist()
        self._action_high = self.action_space.high.tolist()

        self._renderer = None
        self._segment = 0
        self._s = 0.0
        self._offset = 0.0
        self._off_road = False
        self._steps = 0
        self.penalty_points: list[tuple[float, float]] = []

    observation_names = _OBS_NAMES

    # ------------------------------------------------------------------ API
    def reset(self, *, seed=None, options=None):
        """Start a lap at the start line (with the start-pose noise).

        ``options`` may hold ``"pose": (x, y, heading)`` to start elsewhere (no noise;
        progress then starts at that point's arc length) and ``"speed"`` (m/s, along
        the heading; default 0).
        """
        super().reset(seed=seed)
        track = self.track
        offset = self.np_random.uniform(-1.0, 1.0) * self.start_offset_noise
        heading_noise = self.np_random.uniform(-1.0, 1.0) * self.start_heading_noise
        options = options or {}
        unknown = set(options) - {"pose", "speed"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; known: pose, speed")
        speed = float(options.get("speed", 0.0))
        if "pose" in options:
            pose = np.asarray(options["pose"], dtype=np.float64)
            if pose.shape != (3,) or not np.all(np.isfinite(pose)):
                raise ValueError("reset option 'pose' must be finite (x, y, heading), "
                                 f"got {options['pose']!r}")
            x, y, heading = pose.tolist()
            start_segment = track.nearest_segment(x, y)
        else:
            heading = float(track.heading[0]) + heading_noise
            x0, y0 = track.centerline[0]
            x = x0 - math.sin(heading - heading_noise) * offset
            y = y0 + math.cos(heading - heading_noise) * offset
            start_segment = 0
        if not math.isfinite(speed):
            raise ValueError(f"reset option 'speed' must be finite, got {speed}")
        self.car.reset(x, y, heading, speed)
        self._segment, self._s, self._offset = track.project(start_segment, x, y)
        self._off_road = self._check_off_road(x, y)
        self._steps = 0
        self.penalty_points = []
        if self._off_road:
            self.penalty_points.append((x, y))
        obs, info = self._observe(x, y)
        if self.render_mode == "human":
            self.render()
        return obs, info

    def step(self, action):
        values = self._parse_action(action)
        car = self.car
        body = car.body
        if self._raw:
            steer, throttle, brake = values
        else:
            a0, a1 = values
            vx, vy = body.velocity
            angle = body.angle
            forward = math.cos(angle) * vx + math.sin(angle) * vy
            params = car.params
            steer, throttle, brake = track_velocity(
                a0 * self.max_speed, a1 * self.max_speed, angle, forward,
                params.wheelbase, params.max_steer)
        car.step(steer, throttle, brake, not self._off_road)
        self._steps += 1

        x, y = body.position
        s_prev = self._s
        self._segment, s, self._offset = self.track.project(self._segment, x, y)
        self._s = s
        off_road = self._check_off_road(x, y)
        self._off_road = off_road
        if off_road:
            self.penalty_points.append((x, y))
            reward = self._progress_reward * (s - s_prev) - self.penalty_weight - self.time_cost
        else:
            reward = self._progress_reward * (s - s_prev) - self.time_cost
        x_lo, y_lo, x_hi, y_hi = self._play_box
        outside = not (x_lo <= x <= x_hi and y_lo <= y <= y_hi)
        if outside:
            reward -= self.exit_penalty
        terminated = (outside or s >= self._lap_length
                      or (off_road and self.terminate_on_penalty))
        obs, info = self._observe(x, y)
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, False, info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn(
                "You are calling render method without specifying any render mode. "
                "Pass render_mode='rgb_array' or 'human' at construction."
            )
            return None
        if self._renderer is None:
            from lopal_envs.car.render import TrackRenderer

            self._renderer = TrackRenderer(self.track, self.car.params, self.render_mode,
                                           self.metadata["render_fps"])
        body = self.car.body
        x, y = body.position
        return self._renderer.draw((x, y, body.angle), self.car.steer_angle,
                                   self.penalty_points)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ------------------------------------------------------------- helpers
    def twist_to_action(self, twist, speed_scale: float = 1.0) -> np.ndarray:
        """Velocity-mode action for a desired world-frame velocity.

        Parameters
        ----------
        twist : array_like, shape (2,)
            Desired planar velocity, m/s.
        speed_scale : float
            The policy's current speed scale s (eq. 6). It is already part of a DS
            policy's twist (eq. 5), so it is not applied again; the car has no feedback
            display, so it is only checked and recorded as ``last_speed_scale``.

        Returns
        -------
        ndarray, shape (2,), float32
            ``twist / max_speed``, scaled down as a whole (keeping its
            direction) where a component would leave [-1, 1].
        """
        if self.action_mode != "velocity":
            raise ValueError("twist_to_action needs action_mode='velocity' "
                             f"(this env has action_mode={self.action_mode!r})")
        twist = np.asarray(twist, dtype=np.float64)
        if twist.shape != (2,):
            raise ValueError(f"twist must have shape (2,) [vx, vy] in m/s, got {twist.shape}")
        if not np.all(np.isfinite(twist)) or not math.isfinite(speed_scale):
            raise ValueError(f"twist and speed_scale must be finite, got {twist}, {speed_scale}")
        self.last_speed_scale = float(speed_scale)
        action = twist / self.max_speed
        peak = float(np.max(np.abs(action)))
        if peak > 1.0:
            action = action / peak
        return action.astype(np.float32)

    def pose_penalties(self, poses) -> np.ndarray:
        """Penalty each pose would get (1.0 off the road, else 0.0), vectorized.

        Parameters
        ----------
        poses : array_like, shape (M, 2)

        Returns
        -------
        ndarray, shape (M,), float64
        """
        poses = np.asarray(poses, dtype=np.float64)
        if poses.ndim != 2 or poses.shape[1] != 2:
            raise ValueError(f"poses must have shape (M, 2), got {poses.shape}")
        if not np.all(np.isfinite(poses)):
            raise ValueError("poses contain NaN or inf")
        return self.track.off_road(poses).astype(np.float64)

    def _check_off_road(self, x: float, y: float) -> bool:
        # The local projection's distance bounds the true one from above: only when it
        # says "off" can another part of the road be nearer (a shortcut): ask the tree.
        if -self._half_width <= self._offset <= self._half_width:
            return False
        return self.track.is_off_road(x, y)

    def _parse_action(self, action) -> list:
        if type(action) is np.ndarray and action.shape == self._action_shape:
            values = action.tolist()
        else:
            array = np.asarray(action, dtype=np.float64) if not isinstance(action, str) else None
            if array is None or array.shape != self._action_shape:
                shape = None if array is None else array.shape
                raise ValueError(
                    f"action must have shape {self._action_shape} "
                    f"({'steer, throttle, brake' if self.action_mode == 'raw' else 'vx, vy'}), "
                    f"got {shape if shape is not None else repr(action)}"
                )
            values = array.tolist()
        lo, hi = self._action_low, self._action_high
        for k, value in enumerate(values):
            if not lo[k] <= value <= hi[k]:  # also true for NaN
                if not math.isfinite(value):
                    raise ValueError(
                        f"action[{k}] is {value} (actions must be finite): {values}")
                values[k] = lo[k] if value < lo[k] else hi[k]
        return values

    def _observe(self, x: float, y: float):
        body = self.car.body
        angle = body.angle
        c, s = math.cos(angle), math.sin(angle)
        vx, vy = body.velocity
        track = self.track
        i = self._segment % track.n
        heading_error = (angle - track._heading[i] + math.pi) % (2.0 * math.pi) - math.pi
        progress = self._s / self._lap_length
        progress = 0.0 if progress < 0.0 else 1.0 if progress > 1.0 else progress
        forward, lateral = c * vx + s * vy, c * vy - s * vx
        yaw_rate = body.angular_velocity
        # Only these components can leave their bounds (everything else is bounded by
        # construction); clipping floats is cheaper than np.clip on the array.
        x_lo, y_lo, x_hi, y_hi, v_max, r_max = self._clip_box
        obs = np.array((
            x_lo if x < x_lo else x_hi if x > x_hi else x,
            y_lo if y < y_lo else y_hi if y > y_hi else y,
            c, s,
            -v_max if forward < -v_max else v_max if forward > v_max else forward,
            -v_max if lateral < -v_max else v_max if lateral > v_max else lateral,
            -r_max if yaw_rate < -r_max else r_max if yaw_rate > r_max else yaw_rate,
            self.car.steer_angle * self._inv_max_steer, self._offset,
            heading_error, *track._curv_ahead[i], progress), dtype=np.float32)
        info = {
            "penalty": 1.0 if self._off_road else 0.0,
            "pose": np.array((x, y)),
            "progress": progress,
            "lap_time": self._steps * self.dt,
            "speed": math.hypot(vx, vy),
            "lateral_offset": self._offset,
        }
        return obs, info
