"""``lopal/CarTrackPixels-v0``: the car track seen from above the car, as CarRacing."""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

from lopal_envs.car.env import CarTrackEnv

__all__ = ["EGO_AHEAD", "EGO_SIZE", "PIXELS_PER_METRE", "CarTrackPixelsEnv"]

EGO_SIZE = 96  # side of the square observation, pixels (CarRacing's)
PIXELS_PER_METRE = 2.5  # 38 m across the view: the road (10 m) is 25 px wide
EGO_AHEAD = 72  # pixel rows of the view ahead of the car's centre (24 behind it)
# Side of the square cut around the car before the rotation: it holds the view's
# farthest corner from the car at every heading.
_CUT = 2 * math.ceil(math.hypot(EGO_SIZE / 2, EGO_AHEAD)) + 2


class CarTrackPixelsEnv(CarTrackEnv):
    """:class:`~lopal_envs.car.env.CarTrackEnv` observed as a 96x96 RGB ego view.

    The view is drawn by the car's renderer (:class:`lopal_envs.car.render.TrackRenderer`:
    grass, road, its edges and the start line, the episode's penalised positions in
    red, the car in blue), centred on the car and rotated with it: the car points up,
    at 3/4 of the way down the view, as in Gymnasium's ``CarRacing-v3``.

    ============== ===============================================================
    Action         as :class:`~lopal_envs.car.env.CarTrackEnv`: ``action_mode="raw"``
                   (default) ``Box([-1, 0, 0], [1, 1, 1])`` float32 steer, throttle,
                   brake, as CarRacing; ``"velocity"`` ``Box(-1, 1, (2,))``.
    Observation    ``Box(0, 255, (96, 96, 3), uint8)``: the ego view, 2.5 px/m
                   (38.4 m across, 28.8 m ahead of the car's centre, 9.6 m behind);
                   beyond the drawn area (15 m around the track) grass. No state
                   vector: speed and progress only in ``info``.
    Reward         as the state variant (``reward=``, default ``"timeout"``): ``100 *
                   df / L`` for on-road progress ``df`` along the lap of length
                   ``L``, ``-0.1`` per step off the road, ``-100`` on leaving the map.
    Penalty        ``info["penalty"]`` = 1.0 while the car's centre is off the road.
    Termination    lap complete, the map left, 250 consecutive off-road steps (the
                   default reward), or the first penalty with
                   ``terminate_on_penalty=True``.
    Truncation     ``max_episode_steps`` of the registration (5000).
    info           the state variant's (``penalty``, ``pose``, ``progress``,
                   ``is_success``, ``lap_time``, ``speed``, ...).
    ============== ===============================================================

    Every keyword argument is :class:`~lopal_envs.car.env.CarTrackEnv`'s (``track``,
    ``reward``, ``render_mode``...). Needs pygame (``pip install "lopal[video]"``).
    The shipped demonstrations (``lopal_envs.default_demos``) hold the state
    variant's observations; their poses, actions and penalties are this env's.
    """

    def __init__(self, **kwargs):
        self._ego = None  # the view's renderer and surfaces, made at the first observation
        super().__init__(**kwargs)
        self.observation_space = spaces.Box(0, 255, (EGO_SIZE, EGO_SIZE, 3), dtype=np.uint8)
        self.observation_names = ()

    def __getstate__(self):
        state = super().__getstate__()
        state["_ego"] = None  # pygame surfaces do not pickle; a copy draws its own
        return state

    def _set_track(self, track) -> None:
        super()._set_track(track)
        self._ego = None  # another track: another background (and scale)

    def _observe(self, x: float, y: float):
        _, info = super()._observe(x, y)
        return self.ego_view(), info

    def ego_view(self) -> np.ndarray:
        """The current (96, 96, 3) uint8 observation."""
        from lopal_envs.car.render import TrackRenderer, surface_to_array

        if self._ego is None:
            lo, hi = self.track.bounds
            # the renderer frames the track in `size` pixels: size them to the scale
            span = float(np.max(hi - lo)) + 2 * (self.track.half_width + 10.0)
            renderer = TrackRenderer(self.track, self.car.params, "rgb_array",
                                     self.metadata["render_fps"],
                                     size=max(_CUT, round(span * PIXELS_PER_METRE)))
            # (renderer, the cut's surface, grass: the background's corner)
            self._ego = (renderer, renderer.pygame.Surface((_CUT, _CUT)),
                         renderer.background.get_at((0, 0)))
        ego, cut, grass = self._ego
        body = self.car.body
        pose = (*body.position, body.angle)
        canvas = ego.car_canvas(pose, self.car.steer_angle, self.penalty_points)
        cx, cy = ego.to_screen(pose[:2]).tolist()
        cut.fill(grass)
        cut.blit(canvas, (_CUT // 2 - cx, _CUT // 2 - cy))
        # the car's heading turned to "up"; rotate() keeps the centre (the car) centred
        turned = ego.pygame.transform.rotate(cut, 90.0 - math.degrees(pose[2]))
        w, h = turned.get_size()
        view = turned.subsurface((w // 2 - EGO_SIZE // 2, h // 2 - EGO_AHEAD,
                                  EGO_SIZE, EGO_SIZE))
        return surface_to_array(view)
