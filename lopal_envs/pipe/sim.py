"""The PyBullet simulation wrapper of the pipe env: one client, scene building, rendering.

One :class:`PipeSim` owns one ``BulletClient`` in DIRECT mode, whatever the render mode
(the env's window, :class:`~lopal_envs.pipe.viewer.PipeViewer`, mirrors it from a
process of its own: see there why). Every episode rebuilds the whole scene after
``resetSimulation`` so that resets are bit-exact (``resetJointState`` on a used world is
not). The window and the video painter build their scenes with this class too: it
imports neither.
"""

from __future__ import annotations

import numpy as np
import pybullet

from lopal_envs.pipe.bullet import LED_COLORS, BulletClient, disconnect, tiny_render
from lopal_envs.pipe.task import PIPE_RADIUS, SUPPORT_RADIUS, PipeGeometry

__all__ = ["PipeSim"]
COPPER = (0.72, 0.45, 0.20, 1.0)
SUPPORT_GREY = (0.55, 0.57, 0.6, 1.0)
MAX_SHAPES = 16
PIPE_SEGMENT = 0.02  # capsule length (m); chord error on a 0.3 m bend radius: 0.2 mm


def _z_to(direction: np.ndarray) -> tuple:
    """Quaternion (x, y, z, w) turning the local z axis onto ``direction``."""
    u = direction / np.linalg.norm(direction)
    axis = np.cross([0.0, 0.0, 1.0], u)
    s, cos = np.linalg.norm(axis), u[2]
    if s < 1e-12:
        return (0.0, 0.0, 0.0, 1.0) if cos > 0 else (1.0, 0.0, 0.0, 0.0)
    half = 0.5 * np.arctan2(s, cos)
    ax = axis / s * np.sin(half)
    return (float(ax[0]), float(ax[1]), float(ax[2]), float(np.cos(half)))


class PipeSim:
    """PyBullet world of the pipe task.

    Parameters
    ----------
    physics_dt : float
        Physics period (s).
    client : BulletClient, optional
        Build the scene into this client instead of a new DIRECT one (the viewer's GUI,
        the video painter's render-only copy).

    Attributes
    ----------
    client : BulletClient
    pipe_uids : list of int
        Body ids of the pipe (chunks of capsules) after :meth:`build`.
    supports_uid, led_uid : int
        Body ids after :meth:`build` (``supports_uid`` is -1 without supports).
    """

    @property
    def static_uids(self) -> list[int]:
        """Body ids of what never moves nor changes colour: table, pipe, supports."""
        supports = [self.supports_uid] if self.supports_uid >= 0 else []
        return [self.table_uid, *self.pipe_uids, *supports]

    def __init__(self, physics_dt: float = 1e-3, client=None):
        self.client = client or BulletClient(connection_mode=pybullet.DIRECT)
        self.physics_dt = float(physics_dt)
        self.led = "off"
        self._camera = None

    def build(self, pipe: PipeGeometry) -> None:
        """Reset the world and build table, pipe, supports and status LED."""
        c = self.client
        c.resetSimulation()
        c.setGravity(0.0, 0.0, -9.81)
        c.setTimeStep(self.physics_dt)
        c.setPhysicsEngineParameter(deterministicOverlappingPairs=1)
        table = c.createCollisionShape(pybullet.GEOM_PLANE)
        table_vis = c.createVisualShape(pybullet.GEOM_BOX, halfExtents=[1.0, 1.0, 0.001],
                                        rgbaColor=[0.85, 0.82, 0.76, 1.0])
        self.table_uid = c.createMultiBody(0.0, table, table_vis)

        idx = np.unique(np.linspace(0, len(pipe.points) - 1,
                                    max(2, int(np.ceil(pipe.length / PIPE_SEGMENT)) + 1)
                                    ).round().astype(int))
        starts, ends = pipe.points[idx[:-1]], pipe.points[idx[1:]]
        centres = 0.5 * (starts + ends)
        orns = [_z_to(e - s) for s, e in zip(starts, ends, strict=True)]
        lengths = np.linalg.norm(ends - starts, axis=1)
        self.pipe_uids = []
        for lo in range(0, len(lengths), MAX_SHAPES):  # PyBullet's shape arrays hold <= 16
            part = slice(lo, lo + MAX_SHAPES)
            n = len(lengths[part])
            col = c.createCollisionShapeArray(
                [pybullet.GEOM_CAPSULE] * n, radii=[PIPE_RADIUS] * n,
                lengths=lengths[part].tolist(), collisionFramePositions=centres[part].tolist(),
                collisionFrameOrientations=orns[part])
            vis = c.createVisualShapeArray(
                [pybullet.GEOM_CAPSULE] * n, radii=[PIPE_RADIUS] * n,
                lengths=lengths[part].tolist(), visualFramePositions=centres[part].tolist(),
                visualFrameOrientations=orns[part], rgbaColors=[COPPER] * n)
            uid = c.createMultiBody(0.0, col, vis)
            c.changeDynamics(uid, -1, lateralFriction=0.15)  # smooth copper
            self.pipe_uids.append(uid)

        if pipe.supports:
            if 2 * len(pipe.supports) > MAX_SHAPES:
                raise ValueError(f"at most {MAX_SHAPES // 2} supports")
            shapes, positions, orientations, radii, lens = [], [], [], [], []
            for s in pipe.supports:
                shapes.append(pybullet.GEOM_CYLINDER)
                positions.append((s.base + [0.0, 0.0, 0.5 * s.height]).tolist())
                orientations.append((0.0, 0.0, 0.0, 1.0))
                radii.append(SUPPORT_RADIUS)
                lens.append(s.height)
                arm = s.bracket_end - s.bracket_start
                shapes.append(pybullet.GEOM_CYLINDER)
                positions.append((0.5 * (s.bracket_start + s.bracket_end)).tolist())
                orientations.append(_z_to(arm))
                radii.append(0.5 * SUPPORT_RADIUS)
                lens.append(float(np.linalg.norm(arm)))
            m = len(shapes)
            col = c.createCollisionShapeArray(shapes, radii=radii, lengths=lens,
                                              collisionFramePositions=positions,
                                              collisionFrameOrientations=orientations)
            vis = c.createVisualShapeArray(shapes, radii=radii, lengths=lens,
                                           visualFramePositions=positions,
                                           visualFrameOrientations=orientations,
                                           rgbaColors=[SUPPORT_GREY] * m)
            self.supports_uid = c.createMultiBody(0.0, col, vis)
        else:
            self.supports_uid = -1

        centre = pipe.points.mean(axis=0)
        outward = np.array([centre[0], centre[1], 0.0])
        outward /= max(np.linalg.norm(outward), 1e-9)
        self.led_position = centre + 0.25 * outward + np.array([0.0, 0.0, 0.1])
        led_vis = c.createVisualShape(pybullet.GEOM_SPHERE, radius=0.015,
                                      rgbaColor=LED_COLORS["off"])
        self.led_uid = c.createMultiBody(0.0, -1, led_vis, self.led_position.tolist())
        self.led = "off"
        self._camera = self._camera_matrices(pipe)

    def step(self) -> None:
        self.client.stepSimulation()

    def set_led(self, state: str) -> None:
        """Colour the status LED: ``"off"``, ``"green"`` (contact) or ``"red"`` (slow)."""
        if state != self.led:
            self.client.changeVisualShape(self.led_uid, -1, rgbaColor=LED_COLORS[state])
            self.led = state

    def _camera_matrices(self, pipe: PipeGeometry):
        c = self.client
        target = 0.6 * pipe.points.mean(axis=0) + [0.0, 0.0, 0.1]  # pipe and robot in view
        view = c.computeViewMatrixFromYawPitchRoll(
            cameraTargetPosition=target.tolist(), distance=1.4, yaw=50.0, pitch=-25.0,
            roll=0.0, upAxisIndex=2)
        return view

    def render(self, width: int = 480, height: int = 360) -> np.ndarray:
        """An RGB image (height, width, 3) uint8 from TinyRenderer."""
        proj = self.client.computeProjectionMatrixFOV(fov=45.0, aspect=width / height,
                                                      nearVal=0.05, farVal=5.0)
        camera = {"view": self._camera, "projection": proj}
        return tiny_render(self.client, camera, width, height)[0][:, :, :3].copy()

    def close(self) -> None:
        disconnect(self.client)
        self.client = None
