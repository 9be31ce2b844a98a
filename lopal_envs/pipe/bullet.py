"""PyBullet details every part of the pipe env shares: the bottom of the pipe package.

The client class (:class:`BulletClient`), disconnecting a client, the status LED's colours, the camera maths (world points to
pixels and back) and the one TinyRenderer call. Nothing here imports another part of
the env, so the simulation, the robot, the window and the painter all build on it.
"""

from __future__ import annotations

import numpy as np
import pybullet
from pybullet_utils import bullet_client

__all__ = ["LED_COLORS", "BulletClient", "disconnect", "pixel_ray", "project", "tiny_render",
           "world_to_pixel"]

LED_COLORS = {
    "off": (0.25, 0.25, 0.25, 1.0),
    "green": (0.1, 0.9, 0.1, 1.0),
    "red": (0.95, 0.1, 0.1, 1.0),
}


class BulletClient(bullet_client.BulletClient):
    """PyBullet's ``BulletClient``, safe to drop half-made.

    A Ctrl-C or SIGTERM (which the CLIs turn into ``KeyboardInterrupt``) landing inside
    ``pybullet.connect`` leaves the object without its client id; the original
    ``__del__`` then prints an ignored ``AttributeError`` traceback at exit.
    """

    def __del__(self):
        if "_client" in self.__dict__:  # not self._client: __getattr__ would run
            super().__del__()


def disconnect(client) -> None:
    """Disconnect a ``BulletClient`` (one already gone, or None, is fine)."""
    if client is not None:
        try:
            client.disconnect()
        except pybullet.error:
            pass


def _matrices(camera: dict) -> np.ndarray:
    """``projection @ view`` (4, 4) of a camera dict (OpenGL column-major lists)."""
    view = np.asarray(camera["view"], dtype=np.float64).reshape(4, 4, order="F")
    proj = np.asarray(camera["projection"], dtype=np.float64).reshape(4, 4, order="F")
    return proj @ view


def project(points, camera: dict) -> np.ndarray:
    """Image pixels (N, 2) (origin top left, x right, y down) of world points (N, 3).

    ``camera``: ``{"width", "height", "view", "projection"}``, the matrices as PyBullet
    gives them (``computeViewMatrix...``, ``getDebugVisualizerCamera``).
    """
    points = np.atleast_2d(np.asarray(points, dtype=np.float64))
    clip = np.c_[points, np.ones(len(points))] @ _matrices(camera).T
    ndc = clip[:, :2] / clip[:, 3:4]
    return np.c_[0.5 * (ndc[:, 0] + 1.0) * camera["width"],
                 0.5 * (1.0 - ndc[:, 1]) * camera["height"]]


def world_to_pixel(point, camera: dict) -> tuple[float, float]:
    """Pixel ``(x, y)`` of one world point (see :func:`project`)."""
    x, y = project(point, camera)[0]
    return float(x), float(y)


def pixel_ray(x: float, y: float, camera: dict) -> tuple[np.ndarray, np.ndarray]:
    """The world ray under pixel ``(x, y)``: origin on the near plane, unit direction.

    The inverse of :func:`project`: the pixel is unprojected at the near and far clip
    planes through ``inv(projection @ view)``.
    """
    ndc_x = 2.0 * x / camera["width"] - 1.0
    ndc_y = 1.0 - 2.0 * y / camera["height"]
    inverse = np.linalg.inv(_matrices(camera))
    near, far = (inverse @ [ndc_x, ndc_y, z, 1.0] for z in (-1.0, 1.0))
    near, far = near[:3] / near[3], far[:3] / far[3]
    direction = far - near
    return near, direction / np.linalg.norm(direction)


def tiny_render(client, camera: dict, width: int, height: int):
    """TinyRenderer image (height, width, 4) uint8 and depth buffer (height, width) of
    ``camera`` (``{"view", "projection"}``, PyBullet's matrices); no segmentation mask."""
    _, _, rgba, depth, _ = client.getCameraImage(
        width, height, viewMatrix=camera["view"], projectionMatrix=camera["projection"],
        renderer=pybullet.ER_TINY_RENDERER, flags=pybullet.ER_NO_SEGMENTATION_MASK)
    return (np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4),
            np.asarray(depth, dtype=np.float32).reshape(height, width))
