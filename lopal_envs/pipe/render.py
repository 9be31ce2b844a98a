"""Frames of the pipe env for videos, and the camera maths shared with its window.

:class:`PipePainter` renders the scene with PyBullet's TinyRenderer (the env's
``rgb_array`` camera) and draws over it, with Pillow, a reference's probe path (red
where :meth:`~lopal_envs.pipe.env.PipeTraceEnv.pose_penalties` penalises it), the
probe's driven path (red where the step was penalised) and a caption.
"""

from __future__ import annotations

import numpy as np
import pybullet

__all__ = ["PATH", "PENALTY", "PipePainter", "REFERENCE", "pixel_ray", "project",
           "world_to_pixel"]

PATH = (40, 200, 255)
PENALTY = (230, 25, 25)
REFERENCE = (250, 215, 40)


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


def _polyline(draw, pixels: np.ndarray, red: np.ndarray, colour, width: int) -> None:
    """Draw a path, segment ``k`` in red where ``red[k]``; one call per run of a colour."""
    if len(pixels) < 2:
        return
    changes = np.flatnonzero(np.diff(red.astype(np.int8))) + 1
    points = [tuple(p) for p in pixels]
    for a, b in zip(np.r_[0, changes], np.r_[changes, len(red)], strict=True):
        draw.line(points[a:b + 1], fill=PENALTY if red[a] else colour,
                  width=width + 1 if red[a] else width)


def _legend(draw, font, height: int, reference: bool) -> None:
    """Colour key at the bottom left."""
    items = ([("reference", REFERENCE)] if reference else []) + [
        ("driven", PATH), ("penalised", PENALTY)]
    x, y = 8, height - 20
    for name, colour in items:
        draw.line([(x, y + 8), (x + 18, y + 8)], fill=colour, width=3)
        draw.text((x + 22, y), name, fill=(20, 20, 20), font=font)
        x += 30 + int(draw.textlength(name, font=font))


class PipePainter:
    """Frames of one pipe episode: the scene, a reference, the driven probe path.

    Parameters
    ----------
    env : PipeTraceEnv
        The (unwrapped) env: its scene is rendered as it stands.
    reference : array_like, shape (M, 6), optional
        A method's reference poses; drawn in :data:`REFERENCE` colour, red where
        ``env.pose_penalties`` penalises them.
    size : tuple of int
        Frame width and height, pixels (multiples of 16 suit video codecs).
    camera : dict, optional
        ``computeViewMatrixFromYawPitchRoll`` keyword arguments; default: closer to
        the pipe than the env's ``rgb_array`` camera.
    """

    def __init__(self, env, reference=None, size=(384, 288), camera=None):
        from PIL import ImageFont

        self.env = env
        self.size = (int(size[0]), int(size[1]))
        client = env.sim.client
        pose = camera or {
            "cameraTargetPosition": (env.pipe.points.mean(axis=0) + [0.0, 0.0, 0.06]).tolist(),
            "distance": 0.8, "yaw": 50.0, "pitch": -32.0, "roll": 0.0, "upAxisIndex": 2}
        self.camera = {
            "width": self.size[0], "height": self.size[1],
            "view": list(client.computeViewMatrixFromYawPitchRoll(**pose)),
            "projection": list(client.computeProjectionMatrixFOV(
                fov=45.0, aspect=self.size[0] / self.size[1], nearVal=0.05, farVal=5.0))}
        self.font = ImageFont.load_default(size=14)
        self.reference = None
        if reference is not None:
            reference = np.asarray(reference, dtype=np.float64)
            self.reference = (project(reference[:, :3], self.camera),
                              env.pose_penalties(reference)[1:] > 0)
        self.reset()

    def reset(self) -> None:
        """A new episode: the driven path starts again."""
        self._pixels = np.zeros((0, 2))
        self._red = []
        self._new = []  # positions not projected yet

    def add(self, position, penalty: float) -> None:
        """Extend the driven path to the tip position (a pose's first 3 values).

        Only remembered here: the new positions are projected with the next frame.
        """
        self._new.append(np.asarray(position, dtype=np.float64)[:3])
        self._red.append(penalty > 0)

    def set_joints(self, q) -> None:
        """Put the robot at joint positions ``q`` (7,) to draw a recorded state.

        This moves the env's simulated robot: only for replaying, never mid-episode.
        """
        from lopal_envs.pipe.robot import ARM_JOINTS

        client, uid = self.env.sim.client, self.env.robot.uid
        for j, value in zip(ARM_JOINTS, q, strict=True):
            client.resetJointState(uid, j, float(value))

    def frame(self, caption=()) -> np.ndarray:
        """One (H, W, 3) uint8 frame of the scene as it stands, with the paths drawn."""
        from PIL import Image, ImageDraw

        width, height = self.size
        rgba = self.env.sim.client.getCameraImage(
            width, height, viewMatrix=self.camera["view"],
            projectionMatrix=self.camera["projection"],
            renderer=pybullet.ER_TINY_RENDERER)[2]
        image = Image.fromarray(np.asarray(rgba, dtype=np.uint8).reshape(
            height, width, 4)[:, :, :3])
        draw = ImageDraw.Draw(image)
        if self._new:
            self._pixels = np.concatenate([self._pixels, project(self._new, self.camera)])
            self._new = []
        if len(self._pixels) >= 2:
            _polyline(draw, self._pixels, np.asarray(self._red[1:]), PATH, 3)
        if self.reference is not None:  # thin, over the driven path: both stay visible
            _polyline(draw, self.reference[0], self.reference[1], REFERENCE, 1)
        _legend(draw, self.font, height, self.reference is not None)
        y = 4
        for line in caption:
            box = draw.textbbox((6, y), line, font=self.font)
            draw.rectangle((box[0] - 3, box[1] - 2, box[2] + 3, box[3] + 2), fill=(25, 25, 30))
            draw.text((6, y), line, fill=(255, 255, 255), font=self.font)
            y = box[3] + 5
        return np.asarray(image)
