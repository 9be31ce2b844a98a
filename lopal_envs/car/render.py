"""Top-down pygame drawing of the car env: road, car, and this episode's penalties in red.

pygame is imported here only, when a render mode is used, so the env itself runs
without it. Headless machines render ``rgb_array`` with ``SDL_VIDEODRIVER=dummy``.

Besides the env's own frames (:meth:`TrackRenderer.draw`), the pieces are public for
the keyboard collector's window and for videos: :meth:`~TrackRenderer.car_canvas`
(one frame as a surface), :meth:`~TrackRenderer.draw_path` (a polyline, red where
penalised), :meth:`~TrackRenderer.draw_text` and :func:`surface_to_array`.
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium.error import DependencyNotInstalled

__all__ = ["CAR", "PATH", "PENALTY", "REFERENCE", "CarPainter", "TrackRenderer", "surface_to_array"]

GRASS = (96, 160, 80)
ROAD = (110, 110, 110)
EDGE = (235, 235, 235)
CAR = (30, 60, 200)
PENALTY = (220, 30, 30)
PATH = (40, 200, 255)  # a driven path, where it was not penalised
REFERENCE = (250, 215, 40)  # a method's reference motion
TEXT = (255, 255, 255)
PANEL = (25, 25, 30)


def _import_pygame():
    try:
        import pygame
    except ImportError as exc:
        raise DependencyNotInstalled(
            'pygame is needed to render lopal/CarTrack-v0: pip install "lopal[teleop]"'
        ) from exc
    return pygame


def surface_to_array(surface, rgbx: bool = False) -> np.ndarray:
    """An (H, W, 3) uint8 copy of a pygame surface; with ``rgbx``, (H, W, 4) RGBX (the
    4th byte is padding).

    ``pygame.image.tobytes`` writes rows in order, ~5x faster than ``surfarray.array3d``
    followed by the transpose to (H, W); its RGBX layout is a plain copy of a 32-bit
    surface, another ~10x faster than the RGB repacking (what videos take).
    """
    pygame = _import_pygame()
    width, height = surface.get_size()
    if rgbx:  # a new bytes object: the array needs no copy of its own
        return np.frombuffer(pygame.image.tobytes(surface, "RGBX"),
                             dtype=np.uint8).reshape(height, width, 4)
    data = pygame.image.tobytes(surface, "RGB")
    return np.frombuffer(data, dtype=np.uint8).reshape(height, width, 3).copy()


class TrackRenderer:
    """Draws frames of one track.

    Parameters
    ----------
    track : Track
    car_params : CarParams
    mode : {"human", "rgb_array"}
        ``"human"`` opens the env's window; ``"rgb_array"`` draws off screen.
    fps : int
        Frame rate of the ``human`` window.
    size : int
        Side of the square frame, pixels.
    """

    def __init__(self, track, car_params, mode: str, fps: int, size: int = 600):
        self.pygame = pygame = _import_pygame()
        self.mode = mode
        self.fps = fps
        self.size = size
        self.car_params = car_params
        if mode == "human":
            pygame.display.init()
            self.window = pygame.display.set_mode((size, size))
            pygame.display.set_caption("lopal/CarTrack-v0")
            self.clock = pygame.time.Clock()
        else:
            self.window = None
            self.clock = None
        self.set_track(track)

    def set_track(self, track) -> None:
        """Frame ``track`` (a new one after a reset of a random-track env) and draw it."""
        lo, hi = track.bounds
        margin = track.half_width + 10.0
        span = float(np.max(hi - lo)) + 2 * margin
        self.scale = self.size / span
        centre = 0.5 * (lo + hi)
        self.origin = centre - 0.5 * span
        self.track = track
        self.background = self._draw_background(track)
        self._fonts = {}
        # penalty marks are drawn once each onto a kept surface (a lap has hundreds)
        self._marks = None
        self._marks_of = None
        self._marked = 0

    def to_screen(self, points) -> np.ndarray:
        """World metres (..., 2) to integer pixels (y up in the world, down on screen)."""
        points = np.asarray(points, dtype=np.float64)
        px = (points[..., 0] - self.origin[0]) * self.scale
        py = self.size - (points[..., 1] - self.origin[1]) * self.scale
        return np.stack([px, py], axis=-1).round().astype(int)

    def _draw_background(self, track):
        pygame = self.pygame
        surface = pygame.Surface((self.size, self.size))
        surface.fill(GRASS)
        normal = np.stack([-np.sin(track.heading), np.cos(track.heading)], axis=1)
        # vertex normals: mean of the adjacent segment normals, so the quads join
        vertex_normal = normal + np.roll(normal, 1, axis=0)
        vertex_normal /= np.linalg.norm(vertex_normal, axis=1, keepdims=True)
        left = self.to_screen(track.centerline + track.half_width * vertex_normal)
        right = self.to_screen(track.centerline - track.half_width * vertex_normal)
        n = track.n
        for i in range(n):
            j = (i + 1) % n
            quad = [left[i], left[j], right[j], right[i]]
            pygame.draw.polygon(surface, ROAD, [tuple(p) for p in quad])
        pygame.draw.lines(surface, EDGE, True, [tuple(p) for p in left], 1)
        pygame.draw.lines(surface, EDGE, True, [tuple(p) for p in right], 1)
        pygame.draw.line(surface, EDGE, tuple(left[0]), tuple(right[0]), 3)  # start line
        return surface

    # ------------------------------------------------------------------ pieces
    def font(self, size: int):
        """pygame's bundled default font at ``size`` pixels (cached)."""
        if size not in self._fonts:
            self.pygame.font.init()
            self._fonts[size] = self.pygame.font.Font(None, size)
        return self._fonts[size]

    def draw_text(self, surface, lines, topleft=(8, 8), size: int = 22, color=TEXT,
                  background=PANEL):
        """Draw lines of text (a str, or ``(str, colour)``) on a dark box at ``topleft``.

        Returns the rectangle drawn into (None without lines).
        """
        font = self.font(size)
        rendered = [font.render(*((line, True, color) if isinstance(line, str)
                                  else (line[0], True, line[1]))) for line in lines]
        if not rendered:
            return None
        width = max(r.get_width() for r in rendered) + 10
        height = sum(r.get_height() for r in rendered) + 8
        if background is not None:
            box = self.pygame.Surface((width, height))
            box.set_alpha(190)
            box.fill(background)
            surface.blit(box, topleft)
        x, y = topleft[0] + 5, topleft[1] + 4
        for r in rendered:
            surface.blit(r, (x, y))
            y += r.get_height()
        return self.pygame.Rect(topleft[0], topleft[1], width, height)

    def draw_path(self, surface, points, penalties=None, color=PATH, width: int = 2) -> None:
        """Draw a polyline of world points (M, 2); segments ending penalised in red.

        Parameters
        ----------
        surface : pygame.Surface
        points : array_like, shape (M, 2)
        penalties : array_like, shape (M,), optional
            A segment ``i -> i + 1`` is red where ``penalties[i + 1] > 0``.
        """
        pygame = self.pygame
        points = np.asarray(points, dtype=np.float64)
        if len(points) < 2:
            return
        pixels = [tuple(p) for p in self.to_screen(points)]
        if penalties is None:
            pygame.draw.lines(surface, color, False, pixels, width)
            return
        red = np.asarray(penalties, dtype=np.float64)[1:] > 0  # colour of segment k
        # one draw call per run of segments of one colour
        changes = np.flatnonzero(np.diff(red.astype(np.int8))) + 1
        for a, b in zip(np.r_[0, changes], np.r_[changes, len(red)], strict=True):
            pygame.draw.lines(surface, PENALTY if red[a] else color, False,
                              pixels[a:b + 1], width + 1 if red[a] else width)

    def draw_car(self, surface, car_pose, steer_angle: float, offset=(0, 0)):
        """The car body at ``(x, y, heading)`` and a line along its front wheels.

        ``offset``: pixel position of ``surface``'s top-left corner in the full frame
        (for a crop of it). Returns the rectangle drawn into.
        """
        pygame = self.pygame
        shift = np.asarray(offset)
        x, y, angle = car_pose
        half_l, half_w = 0.5 * self.car_params.length, 0.5 * self.car_params.width
        c, s = math.cos(angle), math.sin(angle)
        corners = [(x + c * dx - s * dy, y + s * dx + c * dy)
                   for dx, dy in ((half_l, half_w), (half_l, -half_w),
                                  (-half_l, -half_w), (-half_l, half_w))]
        body = pygame.draw.polygon(surface, CAR,
                                   [tuple(p) for p in self.to_screen(corners) - shift])
        front = self.car_params.front_axle
        wheel = angle + steer_angle
        tip = (x + c * front + math.cos(wheel) * 1.2, y + s * front + math.sin(wheel) * 1.2)
        base = (x + c * front, y + s * front)
        wheels = pygame.draw.line(surface, EDGE,
                                  *[tuple(p) for p in self.to_screen([base, tip]) - shift], 2)
        return body.union(wheels).inflate(4, 4)

    def _penalty_marks(self, penalty_points):
        """The background with every penalised position marked, kept between frames."""
        if (self._marks is None or penalty_points is not self._marks_of
                or len(penalty_points) < self._marked):
            self._marks = self.background.copy()  # a new episode: start over
            self._marks_of = penalty_points
            self._marked = 0
        if len(penalty_points) > self._marked:
            radius = max(1, int(round(0.4 * self.scale)))
            for p in self.to_screen(np.asarray(penalty_points[self._marked:])):
                self.pygame.draw.circle(self._marks, PENALTY, tuple(p), radius)
            self._marked = len(penalty_points)
        return self._marks

    def car_canvas(self, car_pose, steer_angle: float, penalty_points):
        """One frame as a new pygame surface: road, penalty marks and the car."""
        canvas = self._penalty_marks(penalty_points).copy()
        self.draw_car(canvas, car_pose, steer_angle)
        return canvas

    def close_up(self, car_pose, steer_angle: float, penalty_points, side: int):
        """A ``side`` x ``side`` crop of the frame centred on the car (a new surface)."""
        crop = self.pygame.Rect(0, 0, side, side)
        crop.center = tuple(self.to_screen(car_pose[:2]))
        crop.clamp_ip(self.background.get_rect())
        canvas = self._penalty_marks(penalty_points).subsurface(crop).copy()
        self.draw_car(canvas, car_pose, steer_angle, offset=crop.topleft)
        return canvas

    def draw(self, car_pose, steer_angle: float, penalty_points):
        """Draw one frame; returns an (H, W, 3) uint8 array in ``rgb_array`` mode."""
        pygame = self.pygame
        canvas = self.car_canvas(car_pose, steer_angle, penalty_points)
        if self.mode == "human":
            pygame.event.pump()
            self.window.blit(canvas, (0, 0))
            pygame.display.flip()
            self.clock.tick(self.fps)
            return None
        return surface_to_array(canvas)

    def close(self) -> None:
        if self.window is not None:
            self.pygame.display.quit()
            self.window = None


class CarPainter:
    """Frames of one car episode for videos: the track, a reference drawn over it, the
    driven path (red where penalised) and the car, with a caption.

    Parameters
    ----------
    env : CarTrackEnv
        The (unwrapped) env whose track and car are drawn.
    reference : array_like, shape (M, 2), optional
        A method's reference positions, drawn in :data:`REFERENCE` colour, its
        penalised stretches (``env.pose_penalties``) in red.
    size : int
        Frame side, pixels (a multiple of 16 suits video codecs).
    """

    def __init__(self, env, reference=None, size: int = 480):
        self.env = env
        self.view = TrackRenderer(env.track, env.car.params, "rgb_array",
                                  env.metadata["render_fps"], size=size)
        self.pygame = self.view.pygame
        self.frame_shape = (size, size, 4)  # what frame() returns
        self.base = self.view.background.copy()
        if reference is not None:
            reference = np.asarray(reference, dtype=np.float64)[:, :2]
            self.view.draw_path(self.base, reference, env.pose_penalties(reference),
                                color=REFERENCE, width=2)
        self._legend(reference is not None)
        self.reset()

    def _legend(self, reference: bool) -> None:
        """Colour key at the bottom left of every frame."""
        font = self.view.font(18)
        items = ([("reference", REFERENCE)] if reference else []) + [
            ("driven", PATH), ("penalised", PENALTY)]
        x, y = 8, self.view.size - 20
        for name, colour in items:
            self.pygame.draw.line(self.base, colour, (x, y + 6), (x + 18, y + 6), 3)
            label = font.render(name, True, TEXT)
            self.base.blit(label, (x + 22, y))
            x += 32 + label.get_width()

    def reset(self) -> None:
        """A new episode: the driven path starts again."""
        self.trail = self.base.copy()  # the paths, without the car and the caption
        self.canvas = self.base.copy()  # the last frame
        self._dirty = []  # where the last frame differs from ``trail``
        self._points, self._penalties = [], []  # not drawn yet (the last one is)

    def add(self, position, penalty: float) -> None:
        """Extend the driven path to ``position`` (x, y) reached with ``penalty``.

        Only remembered here: the new stretch is drawn with the next frame, in one call.
        """
        self._points.append((float(position[0]), float(position[1])))
        self._penalties.append(float(penalty))

    def recorded_states(self, demo) -> list[tuple[tuple, float]]:
        """What :meth:`frame` draws for each recorded step of ``demo``: the car pose
        ``(x, y, heading)`` and wheel angle, from the observations if any, else with the
        heading of the path and straight wheels."""
        n = len(demo)
        obs = demo.observations
        if obs is not None and obs.shape[1] >= 8:
            heading = np.arctan2(obs[1:, 3], obs[1:, 2])
            steer = obs[1:, 7] * self.env.car.params.max_steer  # recorded: angle / lock
        else:
            step = np.gradient(demo.poses, axis=0) if n > 1 else np.zeros((n, 2))
            heading, steer = np.arctan2(step[:, 1], step[:, 0]), np.zeros(n)
        return [((x, y, heading[i]), steer[i])
                for i, (x, y) in enumerate(p[:2] for p in demo.poses)]

    def frame(self, caption=(), state=None) -> np.ndarray:
        """One (H, W, 4) RGBX uint8 frame with the car as it stands in the env, or at
        ``state``: ``((x, y, heading), wheel angle)`` (see :meth:`recorded_states`).

        RGBX (the 4th byte is padding), not RGB: the surface's own layout, copied as it
        is, which :class:`~lopal_envs.video.VideoWriter` takes.
        """
        car_pose, steer_angle = self._env_state() if state is None else state
        if len(self._points) >= 2:
            for surface in (self.trail, self.canvas):
                self.view.draw_path(surface, self._points, self._penalties)
            self._points, self._penalties = self._points[-1:], self._penalties[-1:]
        # repaint only what the last car and caption covered (a full copy of the
        # trail per frame costs more than drawing the frame)
        for rect in self._dirty:
            self.canvas.blit(self.trail, rect, rect)
        self._dirty = [self.view.draw_car(self.canvas, car_pose, steer_angle),
                       self.view.draw_text(self.canvas, list(caption), size=18)]
        self._dirty = [r for r in self._dirty if r is not None]
        return surface_to_array(self.canvas, rgbx=True)

    def _env_state(self) -> tuple[tuple, float]:
        """The env's car pose ``(x, y, heading)`` and wheel angle now."""
        body = self.env.car.body
        x, y = body.position
        return (x, y, body.angle), self.env.car.steer_angle
