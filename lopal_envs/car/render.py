"""Top-down pygame drawing of the car env: road, car, and this episode's penalties in red.

pygame is imported here only, when a render mode is used, so the env itself runs
without it. Headless machines render ``rgb_array`` with ``SDL_VIDEODRIVER=dummy``.
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium.error import DependencyNotInstalled

__all__ = ["TrackRenderer"]

GRASS = (96, 160, 80)
ROAD = (110, 110, 110)
EDGE = (235, 235, 235)
CAR = (30, 60, 200)
PENALTY = (220, 30, 30)


def _import_pygame():
    try:
        import pygame
    except ImportError as exc:
        raise DependencyNotInstalled(
            'pygame is needed to render lopal/CarTrack-v0: pip install "lopal[teleop]"'
        ) from exc
    return pygame


class TrackRenderer:
    """Draws frames of one track.

    Parameters
    ----------
    track : Track
    car_params : CarParams
    mode : {"human", "rgb_array"}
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

    def draw(self, car_pose, steer_angle: float, penalty_points):
        """Draw one frame; returns an (H, W, 3) uint8 array in ``rgb_array`` mode."""
        pygame = self.pygame
        canvas = self.background.copy()
        if penalty_points:
            radius = max(1, int(round(0.4 * self.scale)))
            for p in self.to_screen(np.asarray(penalty_points)):
                pygame.draw.circle(canvas, PENALTY, tuple(p), radius)
        x, y, angle = car_pose
        half_l, half_w = 0.5 * self.car_params.length, 0.5 * self.car_params.width
        c, s = math.cos(angle), math.sin(angle)
        corners = [(x + c * dx - s * dy, y + s * dx + c * dy)
                   for dx, dy in ((half_l, half_w), (half_l, -half_w),
                                  (-half_l, -half_w), (-half_l, half_w))]
        pygame.draw.polygon(canvas, CAR, [tuple(p) for p in self.to_screen(corners)])
        front = self.car_params.front_axle
        wheel = angle + steer_angle
        tip = (x + c * front + math.cos(wheel) * 1.2, y + s * front + math.sin(wheel) * 1.2)
        base = (x + c * front, y + s * front)
        pygame.draw.line(canvas, EDGE, *[tuple(p) for p in self.to_screen([base, tip])], 2)
        if self.mode == "human":
            pygame.event.pump()
            self.window.blit(canvas, (0, 0))
            pygame.display.flip()
            self.clock.tick(self.fps)
            return None
        return np.transpose(pygame.surfarray.array3d(canvas), (1, 0, 2)).copy()

    def close(self) -> None:
        if self.window is not None:
            self.pygame.display.quit()
            self.window = None
