"""A scripted, human-like keyboard driver for ``lopal/CarTrack-v0`` (raw action mode).

The driver presses keys, as a person on a keyboard does: steering left / right / none
(steer -1 / +1 / 0, the wheels follow at the car's steering rate and return to straight
when no key is held), gas (throttle 1) and brake (0.8, as CarRacing's keyboard mapping).
What it aims for is sensible: a pure-pursuit point on its own wandering line ahead on the
road, and a speed profile planned from the curvature ahead. How it gets there is human:

- it acts on what it perceived ``reaction_delay`` seconds ago;
- it misjudges sharp bends: curvature is perceived through a saturation
  ``kappa_sat * tanh(|kappa| / kappa_sat)``, so the sharpest corners look wider than they
  are and every driver enters them too fast (the places where all demos err);
- its line wanders (an Ornstein-Uhlenbeck lateral offset) and it makes spurious taps;
- it has lapses (Poisson events: keys frozen or released for a moment);
- fatigue grows along the lap, scaling delay, noise and lapse rate by
  ``1 + fatigue * progress``.

Everything random comes from the driver's own ``numpy.random.Generator`` seeded at
:meth:`HumanLikeDriver.reset`, so a (driver, seed) pair always drives the same lap.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass, replace

import numpy as np

__all__ = ["DEFAULT_DEMOS", "DRIVERS", "DriverProfile", "HumanLikeDriver", "centerline_controller",
           "make_default_demo",
           "planned_speeds", "record_demo", "with_changes"]

STEER_KEYS = (-1.0, 0.0, 1.0)
BRAKE_KEY = 0.8


@dataclass(frozen=True)
class DriverProfile:
    """How a simulated person drives. Times in seconds, distances in metres.

    Parameters
    ----------
    name : str
    reaction_delay : float
        Delay between perceiving the car's state and acting on it.
    preview_time, preview_min : float
        The pure-pursuit target lies ``preview_min + preview_time * speed`` ahead.
    lateral_accel : float
        Lateral acceleration (m/s^2) the driver plans bends with.
    curvature_saturation : float
        ``kappa_sat`` (1/m) of the perceived curvature; smaller means sharp bends look
        wider still.
    braking_decel : float
        Deceleration (m/s^2) the driver plans braking with.
    cruise_speed : float
        Speed (m/s) on straights.
    steer_band, speed_band : float
        Dead bands (rad of wheel angle, m/s) before a key is pressed.
    line_noise, line_time : float
        Standard deviation (m) and correlation time (s) of the wandering line.
    edge_margin : float
        Closer than this to the road's edge, the driver aims for the middle.
    tap_rate : float
        Spurious steering taps per second.
    lapse_rate : float
        Lapses per second.
    lapse_duration : tuple of float
        Range (s) of a lapse's length.
    fatigue : float
        Growth of delay, noise and lapse rate over the lap.
    """

    name: str = "average"
    reaction_delay: float = 0.18
    preview_time: float = 0.5
    preview_min: float = 6.0
    lateral_accel: float = 6.5
    curvature_saturation: float = 0.045
    braking_decel: float = 6.0
    cruise_speed: float = 20.0
    steer_band: float = 0.04
    speed_band: float = 0.8
    line_noise: float = 0.7
    line_time: float = 3.0
    edge_margin: float = 1.5
    tap_rate: float = 0.1
    lapse_rate: float = 1.0 / 40.0
    lapse_duration: tuple = (0.3, 0.8)
    fatigue: float = 0.6


DRIVERS = {
    "average": DriverProfile(),
    "cautious": DriverProfile(name="cautious", reaction_delay=0.22, lateral_accel=5.5,
                              braking_decel=5.0, cruise_speed=16.0, line_noise=0.9,
                              curvature_saturation=0.035,
                              lapse_rate=1.0 / 30.0),
    "aggressive": DriverProfile(name="aggressive", reaction_delay=0.15, lateral_accel=7.2,
                                braking_decel=6.5, cruise_speed=24.0, line_noise=0.9,
                                tap_rate=0.15),
    "sloppy": DriverProfile(name="sloppy", reaction_delay=0.2, line_noise=1.1,
                            line_time=2.0, tap_rate=0.25, steer_band=0.06),
    "tired": DriverProfile(name="tired", reaction_delay=0.2, lapse_rate=1.0 / 25.0,
                           lapse_duration=(0.4, 1.0), fatigue=1.2),
}

# The shipped set: (driver, seed) of demo_000 ... demo_014 on the default track; every
# demo has its own seed (the same seed would give different drivers the same lapses).
DEFAULT_DEMOS = tuple((name, index)
                      for index, name in enumerate(list(DRIVERS) * 3))


class HumanLikeDriver:
    """Controller ``driver(observation, info) -> action`` for :func:`lopal_envs.rollout.rollout`.

    Parameters
    ----------
    env : gymnasium.Env
        A ``lopal/CarTrack-v0`` env in ``action_mode="raw"`` (wrappers allowed).
    profile : DriverProfile or str
        A profile or the name of one in :data:`DRIVERS`.
    seed : int
        Seeds the driver's own randomness (noise, taps, lapses).
    """

    def __init__(self, env, profile: DriverProfile | str = "average", seed: int = 0):
        unwrapped = env.unwrapped
        if getattr(unwrapped, "action_mode", None) != "raw":
            raise ValueError("HumanLikeDriver drives the car env in action_mode='raw'")
        if isinstance(profile, str):
            if profile not in DRIVERS:
                raise KeyError(f"unknown driver '{profile}'; known: {', '.join(DRIVERS)}")
            profile = DRIVERS[profile]
        self.profile = profile
        self.seed = int(seed)
        self.track = unwrapped.track
        self.dt = unwrapped.dt
        params = unwrapped.car.params
        self.wheelbase = params.wheelbase
        self.max_steer = params.max_steer
        self.speed_profile = planned_speeds(self.track, profile)
        self.reset()

    def reset(self) -> None:
        """Start a new lap: reseed the randomness, forget perceptions and held keys."""
        self.rng = np.random.default_rng(self.seed)
        self._memory: deque = deque()
        self._line = 0.0
        self._lapse_left = 0
        self._lapse_keys = None
        self._tap_left = 0
        self._tap_key = 0.0
        self._keys = (0.0, 0.0, 0.0)
        self._cornering_hard = False
        self._segment = None

    def _lap_fraction(self, x: float, y: float, info) -> float:
        """Where the driver sees itself along the lap: its own continuous projection on
        the centerline (not the env's progress, which stops during excursions), as a
        fraction of the lap clipped to [0, 1]."""
        track = self.track
        if self._segment is None:  # first call: the segment on the lap the env starts on
            i = track.nearest_segment(x, y)
            start = float(info["progress"]) * track.length
            self._segment = i + track.n * round((start - track.s_vertex[i]) / track.length)
        self._segment, s, _ = track.project(self._segment, x, y)
        fraction = s / track.length
        return 0.0 if fraction < 0.0 else 1.0 if fraction > 1.0 else fraction

    def __call__(self, observation, info) -> np.ndarray:
        p = self.profile
        dt = self.dt
        pose = np.asarray(info["pose"], dtype=np.float64).copy()
        progress = self._lap_fraction(float(pose[0]), float(pose[1]), info)
        tiredness = 1.0 + p.fatigue * progress
        # what the driver perceives now is what happened reaction_delay ago
        self._memory.append((pose, math.atan2(float(observation[3]), float(observation[2])),
                             float(observation[4]), progress * self.track.length,
                             float(observation[8])))
        delay_steps = int(round(p.reaction_delay * tiredness / dt))
        while len(self._memory) > delay_steps + 1:
            self._memory.popleft()
        pose, heading, speed, s, offset = self._memory[0]
        off_road = abs(offset) > self.track.half_width
        # the held keys (and so the wheel angle) are felt at once, the road is seen late
        wheel = float(observation[7]) * self.max_steer

        rng = self.rng
        # wandering line: Ornstein-Uhlenbeck offset from the centerline
        decay = math.exp(-dt / p.line_time)
        sigma = p.line_noise * tiredness
        self._line = decay * self._line + sigma * math.sqrt(1 - decay * decay) * rng.normal()

        if self._lapse_left > 0:
            self._lapse_left -= 1
            return np.array(self._lapse_keys, dtype=np.float32)
        if rng.random() < p.lapse_rate * tiredness * dt:
            self._lapse_left = int(rng.uniform(*p.lapse_duration) / dt)
            # a lapse either freezes the keys held now or lets go of everything
            self._lapse_keys = self._keys if rng.random() < 0.5 else (0.0, 0.0, 0.0)
            return np.array(self._lapse_keys, dtype=np.float32)

        # near the edge, the driver gives up its own line and heads for the middle
        near_edge = abs(offset) > self.track.half_width - p.edge_margin
        steer = self._steer_key(pose, heading, speed, s, wheel, off_road, near_edge, tiredness)
        target_speed = float(self.speed_profile[self._vertex(s)])
        if off_road:  # back to the road carefully
            target_speed *= 0.5
        if speed < target_speed - p.speed_band and not self._cornering_hard:
            throttle, brake = 1.0, 0.0
        elif speed > target_speed + p.speed_band:
            throttle, brake = 0.0, BRAKE_KEY
        else:
            throttle, brake = 0.0, 0.0
        self._keys = (steer, throttle, brake)
        return np.array(self._keys, dtype=np.float32)

    def _vertex(self, s: float) -> int:
        track = self.track
        return int(np.searchsorted(track.s_vertex, s % track.length, side="right") - 1)

    def _steer_key(self, pose, heading, speed, s, wheel, off_road, near_edge,
                   tiredness) -> float:
        p = self.profile
        if self._tap_left > 0:
            self._tap_left -= 1
            return self._tap_key
        if self.rng.random() < p.tap_rate * tiredness * self.dt:
            self._tap_left = int(self.rng.integers(2, 7))
            self._tap_key = float(self.rng.choice((-1.0, 1.0)))
            return self._tap_key
        track = self.track
        # off the road, the driver heads straight back to the middle of it
        preview = (0.7 * p.preview_min if off_road
                   else p.preview_min + p.preview_time * max(speed, 0.0))
        s_target = s + preview
        target = track.point_at(s_target)
        if not near_edge:
            road_heading = float(track.heading_at(s_target))
            target = target + self._line * np.array(
                [-math.sin(road_heading), math.cos(road_heading)])
        dx, dy = target - pose
        alpha = math.atan2(dy, dx) - heading
        alpha = (alpha + math.pi) % (2 * math.pi) - math.pi
        distance = max(math.hypot(dx, dy), 1.0)
        # pure pursuit wheel angle (left > 0) for the arc through the target
        wanted = math.atan(2.0 * self.wheelbase * math.sin(alpha) / distance)
        wanted = max(-self.max_steer, min(self.max_steer, wanted))
        # nobody floors it at speed while winding the wheel to near full lock
        self._cornering_hard = abs(wanted) > 0.5 * self.max_steer and speed > 6.0
        if wanted > wheel + p.steer_band:
            return -1.0  # left key
        if wanted < wheel - p.steer_band:
            return 1.0  # right key
        return 0.0


def planned_speeds(track, profile: DriverProfile) -> np.ndarray:
    """The speed (m/s) the driver intends at each track vertex, shape (K,).

    The corner speed ``sqrt(a_lat / kappa_perceived)`` from the perceived curvature
    (averaged over +-5 m, then saturated), capped at the cruise speed, then lowered so
    that braking at ``braking_decel`` reaches every corner speed in time (a backward
    pass around the closed lap, twice to wrap).
    """
    n = track.n
    window = max(1, int(round(5.0 / float(np.mean(track.seg_len)))))
    kernel = np.ones(2 * window + 1) / (2 * window + 1)
    padded = np.concatenate([track.curvature[-window:], track.curvature, track.curvature[:window]])
    kappa = np.abs(np.convolve(padded, kernel, mode="valid"))
    k_sat = profile.curvature_saturation
    perceived = k_sat * np.tanh(kappa / k_sat)
    speeds = np.minimum(np.sqrt(profile.lateral_accel / np.maximum(perceived, 1e-9)),
                        profile.cruise_speed)
    for _ in range(2):
        for i in range(n - 1, -1, -1):
            nxt = speeds[(i + 1) % n]
            reachable = math.sqrt(nxt * nxt + 2.0 * profile.braking_decel * track.seg_len[i])
            if reachable < speeds[i]:
                speeds[i] = reachable
    return speeds


def record_demo(env, driver: DriverProfile | str = "average", seed: int = 0, *,
                on_step=None):
    """Drive one lap of ``env`` with a :class:`HumanLikeDriver` and record it.

    The env is reset with the same ``seed`` (its start-pose noise); ``meta`` records
    the driver profile, the seed, the track and ``env_kwargs`` (the ``gym.make`` kwargs
    of the env, None where they are not JSON, e.g. a custom centerline array).

    Returns
    -------
    lopal.Demonstration
    """
    from lopal_envs.env_kwargs import json_env_kwargs
    from lopal_envs.rollout import rollout

    controller = HumanLikeDriver(env, driver, seed)
    track_kw = getattr(env.unwrapped, "track_spec", None)
    meta = {"demonstrator": controller.profile.name, "seed": int(seed),
            "track": track_kw, "driver": _profile_dict(controller.profile),
            "env_kwargs": json_env_kwargs(env)}
    return rollout(env, controller, seed=int(seed), meta=meta, on_step=on_step)


def make_default_demo(index: int, env=None):
    """Demo ``index`` (0-based) of the shipped set, :data:`DEFAULT_DEMOS`, recorded afresh.

    ``env`` defaults to ``gym.make("lopal/CarTrack-v0")`` (the default track); the result
    is bit-identical to ``lopal_envs/data/car_default/demo_{index:03d}.npz``.
    """
    if not 0 <= index < len(DEFAULT_DEMOS):
        raise IndexError(f"default demo index must be in [0, {len(DEFAULT_DEMOS)}), got {index}")
    if env is None:
        import gymnasium as gym

        import lopal_envs  # noqa: F401  (registers the env ids)

        env = gym.make("lopal/CarTrack-v0")
    name, seed = DEFAULT_DEMOS[index]
    return record_demo(env, name, seed)


def _profile_dict(profile: DriverProfile) -> dict:
    out = asdict(profile)
    out["lapse_duration"] = list(profile.lapse_duration)
    return out


def with_changes(profile: DriverProfile | str, **changes) -> DriverProfile:
    """A copy of a profile (or of ``DRIVERS[name]``) with some parameters changed."""
    base = DRIVERS[profile] if isinstance(profile, str) else profile
    return replace(base, **changes)


def centerline_controller(env, speed: float = 14.0, preview: float = 8.0,
                          lateral_accel: float = 7.0):
    """A clean driver for ``action_mode="velocity"``: heads for the centerline point
    ``preview`` m ahead at ``speed`` m/s, slower where the bend ahead would need more
    than ``lateral_accel`` m/s^2. No human-like errors: a reference lap for tests and
    reward tables. Returns ``controller(obs, info) -> action``.
    """
    track = env.unwrapped.track

    def controller(obs, info):
        s = info["progress"] * track.length
        direction = track.point_at(s + preview) - info["pose"]
        direction /= np.linalg.norm(direction)
        i = np.searchsorted(track.s_vertex, s % track.length, side="right") - 1
        bend = np.max(np.abs(track.curvature_ahead[i]))
        return env.unwrapped.twist_to_action(
            direction * min(speed, math.sqrt(lateral_accel / max(bend, 1e-6))))

    return controller
