"""``lopal/CarTrack-v0``: a top-down car on a closed 2D track, penalised off the road."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded

from lopal_envs._checks import check_bool, check_choice, check_int, check_number, reject_unknown
from lopal_envs.car.car import Car, CarParams, track_velocity
from lopal_envs.car.sim import Simulation
from lopal_envs.car.track import LOOKAHEAD, TrackError, make_track
from lopal_envs.quality import edge_quality

__all__ = ["DEFAULT_REWARD", "DEFAULT_TRACK", "LAP_REWARD", "OFF_ROAD_LIMIT", "PROGRESS_WINDOW",
           "QUALITY_BAND", "RANDOM_TRACK", "REWARDS", "CarTrackEnv"]

# Seed of the default track (the one the shipped demonstrations drive).
DEFAULT_TRACK = 7
# ``track=RANDOM_TRACK``: a new generated track at every reset, its seed drawn from the
# env's generator in [RANDOM_SEED_MIN, 2**31): seeds below (the default track's among
# them) are never drawn, so they stay held-out tracks for whatever was trained this way.
RANDOM_TRACK = "random"
RANDOM_SEED_MIN = 1000
# Random tracks are redrawn until the whole road lies in this square (half side, m), so
# that one observation space holds all of them (generated tracks span about +-92 m).
RANDOM_HALF_SPAN = 100.0
# Reward of one whole lap of progress (both reward schemes).
LAP_REWARD = 100.0
# The progress frontier follows the car's projection only while it moves forward by at
# most this much (m) in one step: a car re-entering the margin further along (after a
# corner cut beyond it) is credited with at most this much skipped centerline, so a lap
# completes only when the whole centerline has been driven in order. One step covers
# <= 0.7 m (top speed ~31 m/s); the shipped demos skip <= 13.5 m with the 3 m margin.
PROGRESS_WINDOW = 15.0
# Consecutive off-road steps (5 s) after which reward="timeout" ends the episode: a lost
# car stops there instead of paying 0.1 a step until the time limit (up to -500, five
# times what leaving the map costs, so quitting paid). The shipped demos' longest
# excursion is 194 steps, so they are recorded the same under "timeout" and "road".
OFF_ROAD_LIMIT = 250
# reward scheme -> default (penalty_weight, time_cost, exit_penalty, off_road_limit);
# 0 as off_road_limit: no limit. exit_penalty > penalty_weight * off_road_limit keeps
# leaving the map worse than staying on the grass until the off-road limit.
REWARDS = {
    "timeout": (0.1, 0.0, LAP_REWARD, OFF_ROAD_LIMIT),
    "road": (0.1, 0.0, LAP_REWARD, 0),
    "legacy": (1.0, 0.02, 100.0, 0),
}
DEFAULT_REWARD = "timeout"
# Half-width w (m) of info["quality"]'s transition across the road edge: 1 within
# half_width - w of the centerline, 0 beyond half_width + w (w is at most half_width,
# so the centerline is always 1). 2.5 m, a quarter of the default road: the band where
# the shipped demos' excursions start and end.
QUALITY_BAND = 2.5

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
    Progress       ``f / L``: ``f`` is the progress frontier (m of centerline driven in
                   order, ``L`` the lap length). It follows the car's projection on the
                   centerline only forward, only while the car is within
                   ``progress_margin`` of the road, and by at most
                   :data:`PROGRESS_WINDOW` m a step: reversing, shortcuts and far
                   excursions do not advance it. (``reward="legacy"``: the raw
                   projection ``s / L`` clipped to [0, 1], as before.)
    Reward         ``reward="timeout"`` (default) and ``"road"``: ``LAP_REWARD * df /
                   L`` for the frontier's advance ``df`` on steps on the road (off it:
                   0) ``- penalty_weight * penalty - time_cost``; a lap of progress is
                   worth 100 whatever the path. ``"timeout"`` also ends the episode
                   after ``off_road_limit`` consecutive penalised steps (250, 5 s; as
                   CarRacing ends it out of bounds): a lost car costs at most 25, less
                   than leaving the map. ``reward="legacy"``: the env before
                   progress was restricted to the road, ``100 * ds / L - penalty_weight
                   * penalty - time_cost`` with ``ds`` the raw projection's advance
                   (negative backwards, paying shortcuts), bit-identical to it. Both:
                   ``- exit_penalty`` once when leaving the playfield.
    Penalty        ``info["penalty"]`` = 1.0 while the car's centre is more than
                   ``track_width / 2`` from the centerline, else 0.0.
    Quality        ``info["quality"]`` in [0, 1] (1 = perfect): the continuous rating
                   of Sec. II-A, :func:`lopal_envs.quality.edge_quality` of ``e = d -
                   track_width / 2`` (``d``: exact distance from the car's centre to
                   the centerline) with ``w = min(QUALITY_BAND, track_width / 2)``:
                   ``s = clip(e / w, -1, 1)``, ``quality = 1/2 - 3/4 s + 1/4 s^3``;
                   1 within ``w`` of the edge on the road side, 0.5 on the edge, 0
                   ``w`` (2.5 m) past it. Penalty 1 implies quality <= 0.5, penalty 0
                   quality >= 0.5. :meth:`pose_quality` computes it from poses.
    Termination    the lap is complete (the frontier reaches ``L``;
                   ``info["is_success"]``), or the car is more than
                   ``playfield_margin`` m outside the track's bounding box, or the
                   ``off_road_limit``-th consecutive penalised step (default reward
                   only), or (only with ``terminate_on_penalty=True``) the first
                   penalised step.
                   Stepping on after termination raises ``ResetNeeded``.
    Truncation     ``max_episode_steps`` of the registration (TimeLimit).
    info           same keys at reset and every step: ``penalty``, ``quality``, ``pose``
                   (ndarray [x, y] float64), ``progress``, ``is_success`` (bool: the
                   lap is complete), ``lap_time`` (s), ``speed`` (m/s),
                   ``lateral_offset`` (m).
    ============== ===============================================================

    Parameters
    ----------
    track : int, array_like of shape (K, 2), or "random"
        Seed of a generated track (default :data:`DEFAULT_TRACK`), a closed
        centerline (validated: >= 4 distinct finite points, not self-intersecting), or
        ``"random"``: a new generated track at every reset (seeds >=
        ``RANDOM_SEED_MIN`` from the env's generator; ``self.track_seed`` says which).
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
    penalty_weight, time_cost, exit_penalty : float or None
        Reward terms (see the table); None: the reward scheme's default,
        :data:`REWARDS` (timeout and road: 0.1, 0, 100; legacy: 1, 0.02, 100).
    off_road_limit : int or None
        Consecutive penalised steps that end the episode (0: never); None: the reward
        scheme's default (timeout: :data:`OFF_ROAD_LIMIT` = 250; road, legacy: 0).
    playfield_margin : float
        Metres around the track's bounding box before the episode terminates.
    terminate_on_penalty : bool
        End the episode at the first step off the road (default False). For RL: an
        attempt that has failed stops there instead of wandering on the grass until the
        time limit, so episodes are attempts at a penalty-free lap.
    reward : {"timeout", "road", "legacy"}
        Reward scheme (see the table; default :data:`DEFAULT_REWARD`, ``"timeout"``):
        ``"road"`` is the previous default, ``"timeout"`` without the off-road limit
        (a car lost on the grass pays until the time limit). ``"legacy"`` also
        restores the previous progress
        and lap completion (the RLPD baseline's documented runs used it, with
        ``terminate_on_penalty=True``).
    progress_margin : float
        Metres beyond the road's edge within which the car still drives "along" the
        road for the progress frontier (default 3: half the smallest gap between two
        parts of a generated track's road, so the part is unambiguous).
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 50}
    # DS gains (eq. 5) for trajectory policies driving this car: Table I's 47/s suits a
    # stiff robot arm; the car accelerates at ~2 m/s^2, so that gain makes the commanded
    # speed chatter and laps take ~2x longer. 10/s tracks the reference smoothly.
    ds_policy_defaults = {"k_ds_translation": 10.0}
    # gym.make kwargs of the action space that twist_to_action serves (the studies' contract)
    twist_action_kwargs = {"action_mode": "velocity"}
    observation_names = _OBS_NAMES

    def __init__(self, track=DEFAULT_TRACK, track_width: float = 10.0,
                 action_mode: str = "raw", render_mode: str | None = None,
                 max_speed: float = 20.0, substeps: int = 3,
                 start_offset_noise: float = 0.5, start_heading_noise: float = 0.05,
                 penalty_weight: float | None = None, time_cost: float | None = None,
                 exit_penalty: float | None = None, playfield_margin: float = 30.0,
                 terminate_on_penalty: bool = False, reward: str = DEFAULT_REWARD,
                 progress_margin: float = 3.0, off_road_limit: int | None = None):
        check_choice("action_mode", action_mode, ("raw", "velocity"))
        check_choice("render_mode", render_mode, (*self.metadata["render_modes"], None))
        self.reward_scheme = check_choice("reward", reward, tuple(REWARDS))
        self.max_speed = check_number("max_speed", max_speed, low=0.0, low_open=True)
        substeps = check_int("substeps", substeps, low=1, high=1000)
        # at most 100 m: wider roads overlap themselves on every generated track, and a
        # later bound (playfield_margin >= track_width / 2) would be named instead
        track_width = check_number("track_width", track_width, low=0.0, high=100.0,
                                   low_open=True)
        half_width = 0.5 * track_width
        self.start_offset_noise = check_number("start_offset_noise", start_offset_noise,
                                               low=0.0, high=half_width)
        self.start_heading_noise = check_number("start_heading_noise", start_heading_noise,
                                                low=0.0, high=math.pi)
        *defaults, default_limit = REWARDS[reward]
        self.penalty_weight, self.time_cost, self.exit_penalty = (
            default if value is None else check_number(name, value, low=0.0)
            for name, value, default in zip(("penalty_weight", "time_cost", "exit_penalty"),
                                            (penalty_weight, time_cost, exit_penalty),
                                            defaults, strict=True))
        self.off_road_limit = (default_limit if off_road_limit is None
                               else check_int("off_road_limit", off_road_limit, low=0))
        self.playfield_margin = check_number("playfield_margin", playfield_margin,
                                             low=half_width, high=1000.0)
        self.progress_margin = check_number("progress_margin", progress_margin,
                                            low=0.0, high=20.0)
        self.terminate_on_penalty = check_bool("terminate_on_penalty", terminate_on_penalty)
        self._legacy = reward == "legacy"

        self.track_width = track_width
        self._random_track = isinstance(track, str) and track == RANDOM_TRACK
        if self._random_track:
            # the first reset draws the first track; until then (spaces, rendering) the
            # env holds the lowest seed that gives a valid track
            self.track_seed, first = self._first_valid_track(RANDOM_SEED_MIN)
            self.track_spec = RANDOM_TRACK
            frame = (np.full(2, -RANDOM_HALF_SPAN), np.full(2, RANDOM_HALF_SPAN))
        else:
            first = make_track(track, track_width)
            # what `track` was, JSON-friendly (recorded in demonstrations' meta)
            is_seed = isinstance(track, (int, np.integer)) and not isinstance(track, bool)
            self.track_spec = int(track) if is_seed else "custom"
            self.track_seed = self.track_spec if is_seed else None
            frame = first.bounds
        self.action_mode = action_mode
        self.last_speed_scale = 1.0
        self._raw = action_mode == "raw"
        self.render_mode = render_mode
        self._renderer = None

        self.sim = Simulation(dt=0.02, substeps=substeps)
        self.dt = self.sim.dt
        self.car = Car(self.sim, CarParams())
        self._inv_max_steer = 1.0 / self.car.params.max_steer
        self._set_track(first)

        lo, hi = frame
        # observation bounds: a car may overshoot the playfield by one step of travel;
        # the lateral offset is a distance to a centerline point, so within the diagonal
        pad = self.playfield_margin + 10.0
        diag = float(np.hypot(*(hi - lo + 2 * pad)))
        k_max = 1.0 if self._random_track else max(1.0, float(np.max(np.abs(first.curvature))))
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

        self._segment = 0
        self._s = 0.0
        self._frontier = 0.0
        self._was_near = True
        self._offset = 0.0
        self._off_road = False
        self._off_road_run = 0
        self._steps = 0
        self._needs_reset = True
        self.penalty_points: list[tuple[float, float]] = []

    def _set_track(self, track) -> None:
        self.track = track
        self._lap_length = track.length
        self._progress_reward = LAP_REWARD / track.length  # per metre of arc length
        self._half_width = track.half_width
        self._quality_band = min(QUALITY_BAND, track.half_width)
        self._progress_limit = track.half_width + self.progress_margin
        lo, hi = track.bounds
        margin = self.playfield_margin
        self._play_box = (*(lo - margin).tolist(), *(hi + margin).tolist())
        if self._renderer is not None:
            self._renderer.set_track(track)

    def _first_valid_track(self, seed: int):
        """The first seed from ``seed`` on whose track lies in the random-track square."""
        while True:
            try:
                track = make_track(seed, self.track_width)
            except TrackError:
                seed += 1
                continue
            lo, hi = track.bounds
            if max(-lo.min(), hi.max()) + track.half_width <= RANDOM_HALF_SPAN:
                return seed, track
            seed += 1

    def __getstate__(self):
        # copies (copy.deepcopy, pickle) get the whole simulation (pymunk spaces pickle)
        # but no window or pygame surface: the copy opens its own when it renders
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state

    # ------------------------------------------------------------------ API
    def reset(self, *, seed=None, options=None):
        """Start a lap at the start line (with the start-pose noise).

        ``options`` may hold ``"pose": (x, y, heading)`` to start elsewhere inside the
        playfield (no noise; progress then starts at that point's arc length) and
        ``"speed"`` (m/s along the heading, in [-60, 60]; default 0). Other keys raise
        ``ValueError``. With ``track="random"`` every reset first draws a new track.
        """
        super().reset(seed=seed)
        options = reject_unknown(options, ("pose", "speed"))
        if self._random_track:
            self.track_seed, track = self._first_valid_track(
                int(self.np_random.integers(RANDOM_SEED_MIN, 2**31 - 1)))
            self._set_track(track)
        track = self.track
        offset = self.np_random.uniform(-1.0, 1.0) * self.start_offset_noise
        heading_noise = self.np_random.uniform(-1.0, 1.0) * self.start_heading_noise
        speed = options.get("speed")
        speed = 0.0 if speed is None else check_number("reset option 'speed'", speed,
                                                       low=-60.0, high=60.0)
        if options.get("pose") is not None:
            x, y, heading = self._check_pose(options["pose"])
            start_segment = track.nearest_segment(x, y)
        else:
            heading = float(track.heading[0]) + heading_noise
            x0, y0 = track.centerline[0].tolist()
            x = x0 - math.sin(heading - heading_noise) * offset
            y = y0 + math.cos(heading - heading_noise) * offset
            start_segment = 0
        self.car.reset(x, y, heading, speed)
        self._segment, self._s, self._offset = track.project(start_segment, x, y)
        self._frontier = min(max(self._s, 0.0), self._lap_length)
        self._was_near = abs(self._offset) <= self._progress_limit
        self._off_road = self._check_off_road(x, y)
        self._off_road_run = 0
        self._steps = 0
        self._needs_reset = False
        self.penalty_points = []
        if self._off_road:
            self.penalty_points.append((x, y))
        obs, info = self._observe(x, y)
        if self.render_mode == "human":
            self.render()
        return obs, info

    def _check_pose(self, pose):
        try:
            values = np.asarray(pose, dtype=np.float64)
        except (TypeError, ValueError):
            values = None
        if values is None or values.shape != (3,) or not np.all(np.isfinite(values)):
            raise ValueError(f"reset option 'pose' must be finite (x, y, heading), got {pose!r}")
        x, y, heading = values.tolist()
        x_lo, y_lo, x_hi, y_hi = self._play_box
        if not (x_lo <= x <= x_hi and y_lo <= y <= y_hi):
            raise ValueError(
                f"reset option 'pose' must lie inside the playfield x in [{x_lo:.1f}, "
                f"{x_hi:.1f}], y in [{y_lo:.1f}, {y_hi:.1f}] m, got ({x:g}, {y:g})")
        return x, y, heading

    def step(self, action):
        if self._needs_reset:
            raise ResetNeeded("CarTrackEnv: call reset() before step() (and again after "
                              "an episode has terminated)")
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
        track = self.track
        s_prev = self._s
        segment, s, offset = track.project(self._segment, x, y)
        limit = self._progress_limit
        near = -limit <= offset <= limit
        if not near and not self._legacy and track.may_be_within(x, y, limit):
            # the local walk can lose the road after a far excursion (it follows the
            # nearest part continuously): find it again, on the lap of the frontier
            i = track.nearest_segment(x, y)
            laps = round((self._frontier - track.s_vertex[i]) / self._lap_length)
            found = track.project(i + laps * track.n, x, y)
            if abs(found[2]) < abs(offset):
                segment, s, offset = found
                near = -limit <= offset <= limit
        self._segment, self._s, self._offset = segment, s, offset
        off_road = self._check_off_road(x, y)
        self._off_road = off_road
        gained = 0.0
        if near and s > s_prev:  # driving forward along the road (or near it)
            frontier = self._frontier
            ahead = s - frontier
            target = s
            if not 0.0 < ahead <= PROGRESS_WINDOW:  # maybe on another lap than the frontier
                ahead %= self._lap_length
                target = frontier + ahead
            if 0.0 < ahead <= PROGRESS_WINDOW:
                target = target if target < self._lap_length else self._lap_length
                gained = target - frontier
                self._frontier = target
        if self._legacy:
            paid = self._progress_reward * (s - s_prev)
        else:
            # paid only on the road, and not for a step that re-enters the margin (it
            # may skip up to PROGRESS_WINDOW of centerline: a cut corner)
            paid = (self._progress_reward * gained
                    if self._was_near and not off_road else 0.0)
        self._was_near = near
        if off_road:  # (the legacy reward's order of operations, bit for bit)
            self.penalty_points.append((x, y))
            reward = paid - self.penalty_weight - self.time_cost
            self._off_road_run += 1
        else:
            reward = paid - self.time_cost
            self._off_road_run = 0
        x_lo, y_lo, x_hi, y_hi = self._play_box
        outside = not (x_lo <= x <= x_hi and y_lo <= y <= y_hi)
        if outside:
            reward -= self.exit_penalty
        lap = self._s if self._legacy else self._frontier
        run_limit = self.off_road_limit
        terminated = (outside or lap >= self._lap_length
                      or (off_road and (self.terminate_on_penalty
                                        or 0 < run_limit <= self._off_road_run)))
        self._needs_reset = terminated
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

    def painter(self, reference=None, detail: str = "fast"):
        """The frame painter of this env's videos (:class:`lopal_envs.car.render.CarPainter`).

        ``reference``: positions (M, 2) to draw; the car has one ``detail``.
        """
        from lopal_envs.car.render import CarPainter

        return CarPainter(self, reference)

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

    def pose_quality(self, poses) -> np.ndarray:
        """``info["quality"]`` each pose would get (the table's formula), vectorized.

        Parameters
        ----------
        poses : array_like, shape (M, 2)

        Returns
        -------
        ndarray, shape (M,), float64
            In [0, 1]; <= 0.5 exactly where :meth:`pose_penalties` is 1.
        """
        poses = np.asarray(poses, dtype=np.float64)
        if poses.ndim != 2 or poses.shape[1] != 2:
            raise ValueError(f"poses must have shape (M, 2), got {poses.shape}")
        if not np.all(np.isfinite(poses)):
            raise ValueError("poses contain NaN or inf")
        return edge_quality(self.track.distance(poses) - self._half_width, self._quality_band)

    def _step_quality(self, x: float, y: float) -> float:
        """:meth:`pose_quality` of the car's position, cheap where it is 0 or 1."""
        half_width, band = self._half_width, self._quality_band
        # the local projection's distance bounds the true one from above
        if -(half_width - band) <= self._offset <= half_width - band:
            return 1.0
        track = self.track
        if not track.may_be_within(x, y, half_width + band):
            return 0.0
        # Track.distance for one point (its k-d tree search, then the nearest segment
        # and its neighbours), in floats: ~10x cheaper than the array call
        i, n = track.nearest_segment(x, y), track.n
        distance = math.inf
        for k in ((i - 1) % n, i, (i + 1) % n):
            sx, sy, dx, dy = track._sx[k], track._sy[k], track._dx[k], track._dy[k]
            t = ((x - sx) * dx + (y - sy) * dy) / (dx * dx + dy * dy)
            t = 0.0 if t < 0.0 else 1.0 if t > 1.0 else t
            distance = min(distance, math.hypot(x - (sx + t * dx), y - (sy + t * dy)))
        return edge_quality(distance - half_width, band)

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
        # legacy: the raw projection, clipped (shortcuts and all), as before
        lap = self._s if self._legacy else self._frontier
        progress = lap / self._lap_length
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
            "quality": self._step_quality(x, y),
            "pose": np.array((x, y)),
            "progress": progress,
            "is_success": lap >= self._lap_length,
            "lap_time": self._steps * self.dt,
            "speed": math.hypot(vx, vy),
            "lateral_offset": self._offset,
        }
        return obs, info
