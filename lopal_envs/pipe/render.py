"""Frames of the pipe env for videos (what ``PipeTraceEnv.painter`` returns).

:class:`PipePainter` renders the scene with PyBullet's TinyRenderer and draws over it,
with Pillow, a reference's probe path (red where
:meth:`~lopal_envs.pipe.env.PipeTraceEnv.pose_penalties` penalises it), the probe's
driven path (red where the step was penalised) and a caption.

TinyRenderer is a software rasteriser: a frame of the env's own scene costs ~40 ms at
384 x 288 (the FR3's visual meshes, ~94k triangles, are two thirds of it, pixels the
rest), which made a video cost more than the episode it films. The ``"fast"`` detail
(:class:`MirrorScene`) draws the table, pipe and supports once, and per frame only
the robot (its collision meshes as visuals, ~3k triangles, at half resolution) and the
LED, composited over them by depth: ~5 ms a frame (``benchmarks/bench_render.py``).
"""

from __future__ import annotations

import numpy as np
import pybullet

from lopal_envs.pipe.bullet import LED_COLORS, BulletClient, disconnect, project, tiny_render
from lopal_envs.pipe.robot import ARM_JOINTS, resolved_urdf
from lopal_envs.pipe.sim import PipeSim
from lopal_envs.render_details import DETAILS

__all__ = ["DETAILS", "PATH", "PENALTY", "MirrorScene", "PipePainter", "REFERENCE"]

PATH = (40, 200, 255)
PENALTY = (230, 25, 25)
REFERENCE = (250, 215, 40)


def _polyline(draw, points: list, red: np.ndarray, colour, width: int) -> None:
    """Draw a path of pixel tuples, segment ``k`` in red where ``red[k]``; one call per
    run of a colour."""
    if len(points) < 2:
        return
    changes = np.flatnonzero(np.diff(red.astype(np.int8))) + 1
    for a, b in zip(np.r_[0, changes], np.r_[changes, len(red)], strict=True):
        draw.line(points[a:b + 1], fill=PENALTY if red[a] else colour,
                  width=width + 1 if red[a] else width)


def _legend(font, width: int, reference: bool):
    """The colour key, a transparent (width x 20) strip to paste at the bottom left."""
    from PIL import Image, ImageDraw

    strip = Image.new("RGBA", (width, 20), (0, 0, 0, 0))
    draw = ImageDraw.Draw(strip)
    items = ([("reference", REFERENCE)] if reference else []) + [
        ("driven", PATH), ("penalised", PENALTY)]
    x = 8
    for name, colour in items:
        draw.line([(x, 8), (x + 18, 8)], fill=colour, width=3)
        draw.text((x + 22, 0), name, fill=(20, 20, 20), font=font)
        x += 30 + int(draw.textlength(name, font=font))
    return strip


class MirrorScene:
    """A render-only copy of one pipe scene that draws only what moves per frame.

    The static scene (table, pipe, supports) is rendered once, with its depth buffer;
    a frame renders the robot (collision meshes as visuals) and the LED alone, in a
    client of its own (nothing is simulated there), at ``1 / scale`` of the frame's
    resolution, and puts each of its pixels that is nearer than the static scene over
    it. Both renders use one camera (the projection depends on the aspect only), so
    their depths compare directly.
    """

    def __init__(self, pipe, camera: dict, scale: int = 2):
        width, height = camera["width"], camera["height"]
        self.scale = scale if width % scale == 0 and height % scale == 0 else 1
        self.camera = camera
        self.client = c = BulletClient(connection_mode=pybullet.DIRECT)
        scene = PipeSim(client=c)
        scene.build(pipe)
        self.led_uid = scene.led_uid
        c.changeVisualShape(self.led_uid, -1, rgbaColor=[0.0, 0.0, 0.0, 0.0])  # not drawn
        self.background, self.depth = tiny_render(c, camera, width, height)
        for uid in scene.static_uids:
            c.removeBody(uid)
        self.robot_uid = c.loadURDF(resolved_urdf(coarse_visuals=True), useFixedBase=True)
        self.led = None

    def draw(self, joints, led: str) -> np.ndarray:
        """The scene with the robot at ``joints`` (7,) and the LED ``led``: (H, W, 4)."""
        c = self.client
        for j, value in zip(ARM_JOINTS, joints, strict=True):
            c.resetJointState(self.robot_uid, j, float(value))
        if led != self.led:
            c.changeVisualShape(self.led_uid, -1, rgbaColor=LED_COLORS[led])
            self.led = led
        k = self.scale
        rgba, depth = tiny_render(c, self.camera, self.camera["width"] // k,
                                   self.camera["height"] // k)
        if k > 1:
            rgba = rgba.repeat(k, axis=0).repeat(k, axis=1)
            depth = depth.repeat(k, axis=0).repeat(k, axis=1)
        near = depth < self.depth
        frame = self.background.copy()
        frame[near] = rgba[near]
        return frame

    def close(self) -> None:
        disconnect(self.client)
        self.client = None


class PipePainter:
    """Frames of one pipe episode: the scene, a reference, the driven probe path.

    Parameters
    ----------
    env : PipeTraceEnv
        The (unwrapped) env: its robot and LED are drawn as they stand.
    reference : array_like, shape (M, 6), optional
        A method's reference poses; drawn in :data:`REFERENCE` colour, red where
        ``env.pose_penalties`` penalises them.
    size : tuple of int
        Frame width and height, pixels (multiples of 16 suit video codecs).
    camera : dict, optional
        ``computeViewMatrixFromYawPitchRoll`` keyword arguments; default: closer to
        the pipe than the env's ``rgb_array`` camera.
    detail : {"fast", "full"}
        ``"fast"``: the static scene drawn once and the robot, with its collision
        meshes, at half resolution per frame (:class:`MirrorScene`, kept by the
        env's ``mirror_scene``; ~7x cheaper); ``"full"``: the env's own scene,
        visual meshes, every frame at full resolution.
    """

    def __init__(self, env, reference=None, size=(384, 288), camera=None,
                 detail: str = "fast"):
        from PIL import ImageFont

        if detail not in DETAILS:
            raise ValueError(f"detail must be one of {DETAILS}, got {detail!r}")
        self.env = env
        self.size = (int(size[0]), int(size[1]))
        self.frame_shape = (self.size[1], self.size[0], 4)  # what frame() returns
        client = env.sim.client
        pose = camera or {
            "cameraTargetPosition": (env.pipe.points.mean(axis=0) + [0.0, 0.0, 0.06]).tolist(),
            "distance": 0.8, "yaw": 50.0, "pitch": -32.0, "roll": 0.0, "upAxisIndex": 2}
        self.camera = {
            "width": self.size[0], "height": self.size[1],
            "view": list(client.computeViewMatrixFromYawPitchRoll(**pose)),
            "projection": list(client.computeProjectionMatrixFOV(
                fov=45.0, aspect=self.size[0] / self.size[1], nearVal=0.05, farVal=5.0))}
        self.detail = detail
        self._mirror = env.mirror_scene(self.camera) if detail == "fast" else None
        self.font = ImageFont.load_default(size=14)
        self.reference = None
        if reference is not None:
            reference = np.asarray(reference, dtype=np.float64)
            self.reference = ([tuple(p) for p in project(reference[:, :3], self.camera)],
                              env.pose_penalties(reference)[1:] > 0)
        self._legend = _legend(self.font, self.size[0], reference is not None)
        self.reset()

    def reset(self) -> None:
        """A new episode: the driven path starts again."""
        self._points = []  # pixel tuples of the driven path
        self._red = []
        self._new = []  # positions not projected yet

    def add(self, position, penalty: float) -> None:
        """Extend the driven path to the tip position (a pose's first 3 values).

        Only remembered here: the new positions are projected with the next frame.
        """
        self._new.append(np.asarray(position, dtype=np.float64)[:3])
        self._red.append(penalty > 0)

    def recorded_states(self, demo) -> np.ndarray:
        """What :meth:`frame` draws for each recorded step of ``demo``: joint positions
        (n, 7), from the observations, else by inverse kinematics of the poses."""
        obs = demo.observations
        if obs is not None and obs.shape[1] >= 19:
            return obs[1:, 12:19]
        return np.array([self.env.pose_joints(pose) for pose in demo.poses])

    def _scene(self, joints) -> np.ndarray:
        env = self.env
        if self._mirror is not None:
            q = env.robot.joint_state()[0] if joints is None else joints
            return self._mirror.draw(q, env.sim.led)
        if joints is not None:  # moves the env's simulated robot: replaying only
            for j, value in zip(ARM_JOINTS, joints, strict=True):
                env.sim.client.resetJointState(env.robot.uid, j, float(value))
        return tiny_render(env.sim.client, self.camera, *self.size)[0]

    def frame(self, caption=(), state=None) -> np.ndarray:
        """One (H, W, 4) RGBX uint8 frame (the 4th byte is padding) with the paths drawn.

        Parameters
        ----------
        caption : sequence of str
        state : array_like, shape (7,), optional
            Draw the robot at these joint positions (a recorded state, see
            :meth:`recorded_states`) instead of the env's. With ``detail="full"`` this
            moves the env's robot: only for replays, never mid-episode.
        """
        from PIL import Image, ImageDraw

        scene = np.ascontiguousarray(self._scene(state), dtype=np.uint8)  # (H, W, 4)
        image = Image.fromarray(scene)  # RGBA, inferred from the 4 channels
        draw = ImageDraw.Draw(image)
        if self._new:
            self._points += [tuple(p) for p in project(self._new, self.camera)]
            self._new = []
        _polyline(draw, self._points, np.asarray(self._red[1:]), PATH, 3)
        if self.reference is not None:  # thin, over the driven path: both stay visible
            _polyline(draw, self.reference[0], self.reference[1], REFERENCE, 1)
        image.alpha_composite(self._legend, (0, self.size[1] - 20))
        y = 4
        for line in caption:
            box = draw.textbbox((6, y), line, font=self.font)
            draw.rectangle((box[0] - 3, box[1] - 2, box[2] + 3, box[3] + 2), fill=(25, 25, 30))
            draw.text((6, y), line, fill=(255, 255, 255), font=self.font)
            y = box[3] + 5
        return np.asarray(image)
