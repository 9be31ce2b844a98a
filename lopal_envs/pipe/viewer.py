"""The pipe env's window: a PyBullet GUI in its own process, mirroring the simulation.

Why a separate process: every GUI request of PyBullet (mouse and key events, debug
text, the camera, colours) waits until the GUI thread has drawn a frame. Measured under
Xvfb with Mesa's software OpenGL (llvmpipe) on the 2-core project machine: 10-16 ms per
request in a 320 x 240 window, 30-60 ms in 960 x 720; an env stepping PyBullet in GUI
mode took 16 ms per 10 ms step even without any request, and 15 s to build its scene. So
``render_mode="human"`` simulates in DIRECT mode, exactly as the headless modes do (same
numbers, bit for bit), and :class:`PipeViewer` draws the robot's joint positions and
the LED in a GUI process of its own and sends the person's mouse and key input back.
Neither side waits for the other: the viewer always draws the newest state it has.

Messages, env -> viewer: ``("robot", q (7,), led)``, ``("hud", lines)``,
``("drag", a (3,) | None, b (3,) | None)``, ``None`` (quit). Viewer -> env:
``("ready", camera)``, ``("press", origin, direction, forward, hit_robot, hit_point)``,
``("move", origin, direction, forward)``, ``("release",)``, ``("key", code)``,
``("camera", camera)``, ``("closed",)``, ``("error", text)``.
"""

from __future__ import annotations

import collections
import os
import subprocess
import sys
import tempfile
import time
from multiprocessing.connection import Connection

import numpy as np

from lopal_envs.pipe.bullet import pixel_ray, world_to_pixel

__all__ = ["PipeViewer", "default_camera", "require_display"]

WINDOW = (960, 720)
ROBOT_RATE = 60.0  # Hz: joint positions sent to the viewer at most this often
KEY_TRIGGERED = 2  # pybullet.KEY_WAS_TRIGGERED
KEY_DOWN = 1  # pybullet.KEY_IS_DOWN
KEY_RELEASED = 4  # pybullet.KEY_WAS_RELEASED
MOUSE_MOVE, MOUSE_BUTTON = 1, 2  # getMouseEvents event types
HUD_COLOUR = (0.05, 0.05, 0.1)
HUD_LEFT, HUD_TOP, HUD_LINE = 14, 24, 22  # pixels: where the text lines start, spacing
HUD_DEPTH = 0.3  # m from the camera: in front of the scene
HUD_SIZE = 1.0
HUD_RATE, DRAG_RATE, KEY_RATE = 2.0, 10.0, 10.0  # Hz, at most


def require_display() -> None:
    """``RuntimeError`` unless a window can open here (Linux without a display)."""
    if (sys.platform.startswith("linux")
            and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))):
        # PyBullet's GUI would terminate the whole process without a display
        raise RuntimeError('render_mode="human" needs a display (PyBullet GUI); '
                           'use render_mode="rgb_array" on a headless machine')


def default_camera(pipe) -> dict:
    """``resetDebugVisualizerCamera`` arguments showing the pipe and the robot's wrist."""
    target = 0.85 * pipe.points.mean(axis=0) + np.array([0.0, 0.0, 0.05])
    return {"cameraDistance": 0.85, "cameraYaw": 50.0, "cameraPitch": -30.0,
            "cameraTargetPosition": target.tolist()}


class PipeViewer:
    """A PyBullet GUI window, in a child process, showing one pipe scene.

    Parameters
    ----------
    pipe : PipeGeometry
    q0 : ndarray, shape (7,)
        Joint positions to show until the first :meth:`show_robot`.
    size : tuple of int
        Window width and height, pixels.
    camera : dict, optional
        ``resetDebugVisualizerCamera`` keyword arguments (default :func:`default_camera`).

    Attributes
    ----------
    camera : dict or None
        The window's camera (``width, height, view, projection, forward``) once ready.
    closed : bool
        The window was closed (by the person, or the viewer failed).
    """

    def __init__(self, pipe, q0, size=WINDOW, camera=None):
        self.camera_pose = dict(camera or default_camera(pipe))
        # A plain child process on two pipes, not multiprocessing's spawn: spawn would
        # re-import the user's __main__ script, which breaks scripts without a main guard.
        # PyBullet's GUI prints a lot to stdout: the child's stdout goes nowhere, its
        # stderr to a file that an error message quotes.
        down_r, down_w = os.pipe()
        up_r, up_w = os.pipe()
        self._log = tempfile.TemporaryFile()
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "lopal_envs.pipe.viewer", str(down_r), str(up_w)],
            pass_fds=(down_r, up_w), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
            stderr=self._log)
        os.close(down_r)
        os.close(up_w)
        self._conn = _Duplex(Connection(up_r, writable=False),
                             Connection(down_w, readable=False))
        self.camera = None
        self.closed = False
        self.error = None
        # the robot's URDF (the env's meshes) and joints, from this side: the viewer then
        # never imports the robot module (its controller needs scipy: 0.5 s of start-up)
        from lopal_envs.pipe.robot import ARM_JOINTS, resolved_urdf

        self._send((pipe, np.asarray(q0, dtype=np.float64), tuple(size), self.camera_pose,
                    resolved_urdf(), tuple(ARM_JOINTS)))
        self.mouse = collections.deque()
        self.keys = collections.deque()
        self._last_robot = -np.inf
        self._hud = None
        self._hud_pending = False
        self._drag_shown = None

    # ------------------------------------------------------------------ input
    def poll(self) -> None:
        """Read what the viewer sent (never waits): mouse events, keys, camera changes."""
        try:
            while not self.closed and self._conn.poll():
                msg = self._conn.recv()
                kind = msg[0]
                if kind in ("ready", "camera"):
                    self.camera = msg[1]
                elif kind in ("press", "move", "release"):
                    self.mouse.append(msg)
                elif kind == "key":
                    self.keys.append(msg[1])
                elif kind in ("closed", "error"):
                    self.closed = True
                    self.error = msg[1] if kind == "error" else None
        except (EOFError, OSError):
            self.closed = True

    @property
    def ready(self) -> bool:
        self.poll()
        return self.camera is not None

    def wait_ready(self, timeout: float = 120.0) -> None:
        """Block until the window shows the scene; ``RuntimeError`` if it cannot open."""
        end = time.monotonic() + timeout
        while not self.ready:
            if self.closed or self._proc.poll() is not None:
                raise RuntimeError("the PyBullet window could not open: "
                                   + (self.error or self._log_tail()))
            if time.monotonic() > end:
                raise RuntimeError(f"the PyBullet window did not open within {timeout} s")
            time.sleep(0.02)

    def _log_tail(self) -> str:
        self._log.seek(0)
        lines = self._log.read().decode(errors="replace").strip().splitlines()
        return lines[-1] if lines else f"viewer exit status {self._proc.poll()}"

    def take_keys(self) -> list[int]:
        """Key codes pressed since the last call (PyBullet's: ``ord(c)``, ``B3G_*``)."""
        self.poll()
        keys = list(self.keys)
        self.keys.clear()
        return keys

    def pixel(self, point) -> tuple[int, int]:
        """Window pixel of a world point (after :meth:`wait_ready`)."""
        x, y = world_to_pixel(point, self.camera)
        return int(round(x)), int(round(y))

    # ----------------------------------------------------------------- output
    def _send(self, msg) -> None:
        if self.closed:
            return
        try:
            self._conn.send(msg)
        except (BrokenPipeError, EOFError, OSError):
            self.closed = True

    def show_robot(self, q, led: str, force: bool = False) -> None:
        """Joint positions (7,) and LED state to draw (at most :data:`ROBOT_RATE` Hz).

        Dropped until the window is ready: queued states would fill the pipe while the
        viewer starts and stall the env.
        """
        now = time.monotonic()
        if (force or now - self._last_robot >= 1.0 / ROBOT_RATE) and self.ready:
            self._last_robot = now
            self._send(("robot", np.asarray(q, dtype=np.float64), led))
            if self._hud_pending:
                self._send(("hud", self._hud))
                self._hud_pending = False

    def set_hud(self, lines) -> None:
        """Text lines (``str`` or ``(str, (r, g, b))``) at the top of the view, if changed."""
        lines = tuple(lines)
        if lines != self._hud:
            self._hud = lines
            if self.ready:
                self._send(("hud", lines))
            else:
                self._hud_pending = True

    def set_drag(self, start, end) -> None:
        """A rubber band from ``start`` to ``end`` (world points), or none (None)."""
        if start is None and self._drag_shown is None:
            return
        self._drag_shown = start
        self._send(("drag", start, end))

    def close(self) -> None:
        self._send(None)
        self.closed = True
        try:
            self._proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait(timeout=5)
        self._conn.close()
        self._log.close()


# ---------------------------------------------------------------------- the process
class _Duplex:
    """Two one-way connections (pipes) used as one."""

    def __init__(self, reader: Connection, writer: Connection):
        self.reader, self.writer = reader, writer

    def poll(self) -> bool:
        return self.reader.poll()

    def recv(self):
        return self.reader.recv()

    def send(self, msg) -> None:
        self.writer.send(msg)

    def close(self) -> None:
        self.reader.close()
        self.writer.close()


def _camera_of(c) -> dict:
    cam = c.getDebugVisualizerCamera()
    return {"width": cam[0], "height": cam[1], "view": list(cam[2]),
            "projection": list(cam[3]), "forward": list(cam[5])}


def _viewer_main(conn) -> None:
    """The viewer process: open the window, then mirror and forward until told to stop."""
    import pybullet

    try:
        window = _Window(*conn.recv())
        conn.send(("ready", window.camera))
    except Exception as exc:  # no display, no OpenGL: the env reports it
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    try:
        window.serve(conn)
    except (EOFError, OSError, BrokenPipeError):
        return  # the env process is gone
    except pybullet.error:
        pass  # the window was closed
    else:
        return  # the env said quit
    try:
        conn.send(("closed",))
    except (OSError, BrokenPipeError):
        pass


class _Window:
    """The viewer's GUI client: the scene and robot drawn, and what is left to draw.

    Parameters
    ----------
    pipe, q0, size, camera_pose, urdf, joints
        As :class:`PipeViewer` sends them: the pipe, the robot's joint positions, the
        window size (pixels), ``resetDebugVisualizerCamera``'s arguments, the robot's
        URDF file and its arm joints.
    """

    def __init__(self, pipe, q0, size, camera_pose: dict, urdf: str, joints: tuple):
        import pybullet

        from lopal_envs.pipe.bullet import BulletClient
        from lopal_envs.pipe.sim import PipeSim

        c = BulletClient(connection_mode=pybullet.GUI,
                         options=f"--width={size[0]} --height={size[1]}")
        c.configureDebugVisualizer(pybullet.COV_ENABLE_RENDERING, 0)
        for flag in (pybullet.COV_ENABLE_GUI, pybullet.COV_ENABLE_MOUSE_PICKING,
                     pybullet.COV_ENABLE_KEYBOARD_SHORTCUTS, pybullet.COV_ENABLE_SHADOWS):
            c.configureDebugVisualizer(flag, 0)
        self.c = c
        self.scene = PipeSim(client=c)
        self.scene.build(pipe)
        # only drawn and hit by clicks, never stepped: FR3Probe's dynamics, sensor and
        # controller model (a second client) cost GUI requests and ~0.6 s of start-up
        # for nothing the window shows
        self.joints = list(joints)
        self.robot_uid = c.loadURDF(urdf, useFixedBase=True)
        self.mirror(q0, "off")
        c.resetDebugVisualizerCamera(**camera_pose)
        c.configureDebugVisualizer(pybullet.COV_ENABLE_RENDERING, 1)
        self.camera = self._settled_camera(size, camera_pose)
        self.hud_drawn: list = []
        self.hud_camera = self.camera
        self.drag_id = -1
        self.down = False
        self.held: set[int] = set()  # keys seen going down, not yet up
        self.hud = self.drag = None  # the newest not yet drawn
        self.last = {"hud": -np.inf, "drag": -np.inf, "keys": -np.inf}

    def _settled_camera(self, size, camera_pose: dict) -> dict:
        """The window's camera once the GUI shows ``camera_pose``."""
        c = self.c
        # the GUI takes the new camera at a later frame: wait until it reports it, so
        # that the camera sent (pixels of points, rays of clicks) is the one shown
        wanted = [camera_pose[k] for k in ("cameraYaw", "cameraPitch", "cameraDistance")]
        for _ in range(500):
            cam = c.getDebugVisualizerCamera()
            if (tuple(cam[:2]) == tuple(size) and np.allclose(cam[8:11], wanted, atol=1e-3)
                    and np.allclose(cam[11], camera_pose["cameraTargetPosition"],
                                    atol=1e-4)):
                break
            time.sleep(0.01)
        camera = _camera_of(c)
        # the view asked for (on a busy machine the GUI may still report the old one);
        # PyBullet's GUI builds it the same way (equal to 1e-7)
        camera["view"] = list(c.computeViewMatrixFromYawPitchRoll(
            camera_pose["cameraTargetPosition"], camera_pose["cameraDistance"],
            camera_pose["cameraYaw"], camera_pose["cameraPitch"], 0.0, 2))
        return camera

    def serve(self, conn) -> None:
        """Mirror the env's messages and forward the person's input until ``None``."""
        while True:
            robot_msg, quit_ = self._take_messages(conn)
            if quit_:
                return
            if robot_msg is not None:  # cheap: the physics thread answers it
                self.mirror(robot_msg[1], robot_msg[2])
            # every other request waits for a drawn frame: text, the rubber band and the
            # keyboard are served at a few Hz, the mouse on every pass
            now = time.monotonic()
            self._draw_pending(now)
            keys = {}
            if now - self.last["keys"] >= 1.0 / KEY_RATE:
                keys, self.last["keys"] = self.c.getKeyboardEvents(), now  # PyBullet keeps them
            events = self.c.getMouseEvents()
            self._forward_keys(conn, keys)
            self._forward_mouse(conn, events)
            if not events and not keys and robot_msg is None:
                time.sleep(0.002)

    def _take_messages(self, conn) -> tuple[tuple | None, bool]:
        """Read every waiting message: the newest robot state, and whether to quit.

        HUD lines and the rubber band are kept (the newest) until drawn.
        """
        robot_msg = None
        while conn.poll():
            msg = conn.recv()
            if msg is None:
                return robot_msg, True
            if msg[0] == "robot":
                robot_msg = msg
            elif msg[0] == "hud":
                self.hud = msg[1]
            else:
                self.drag = msg
        return robot_msg, False

    def mirror(self, q, led: str) -> None:
        """Show the robot at joint positions ``q`` and the LED's colour."""
        self.c.resetJointStatesMultiDof(self.robot_uid, self.joints, [[v] for v in q])
        self.scene.set_led(led)

    def _draw_pending(self, now: float) -> None:
        """Draw the newest HUD lines and rubber band, each at its rate at most."""
        last = self.last
        if self.hud is not None and now - last["hud"] >= 1.0 / HUD_RATE:
            if self.camera["view"] != self.hud_camera["view"]:  # the view turned: lines move
                for _, uid in self.hud_drawn:
                    self.c.removeUserDebugItem(uid)
                self.hud_drawn, self.hud_camera = [], self.camera
            self.hud_drawn = _draw_hud(self.c, self.hud, self.camera, self.hud_drawn)
            self.hud, last["hud"] = None, now
        if self.drag is not None and now - last["drag"] >= 1.0 / DRAG_RATE:
            self.drag_id = _draw_drag(self.c, self.drag[1], self.drag[2], self.drag_id)
            self.drag, last["drag"] = None, now

    def _forward_keys(self, conn, keys: dict) -> None:
        """Send each key press once."""
        for code, state in keys.items():
            # a key pressed and released between two polls shows only "released"
            if state & KEY_TRIGGERED or (state & KEY_RELEASED and code not in self.held):
                conn.send(("key", code))
            if state & KEY_RELEASED:
                self.held.discard(code)
            elif state & KEY_TRIGGERED:
                self.held.add(code)

    def _forward_mouse(self, conn, events) -> None:
        """Send the left button's press (a ray, what it hit), drag moves and release."""
        for event_type, x, y, button, state in events:
            if event_type == MOUSE_BUTTON and button == 0 and state & KEY_TRIGGERED:
                self.camera = camera = _camera_of(self.c)  # the person may have turned the view
                origin, direction = pixel_ray(x, y, camera)
                hit = self.c.rayTest(origin.tolist(), (origin + 5.0 * direction).tolist())[0]
                conn.send(("press", origin, direction, np.asarray(camera["forward"]),
                           hit[0] == self.robot_uid, np.asarray(hit[3])))
                self.down = True
            if event_type == MOUSE_MOVE and self.down:
                origin, direction = pixel_ray(x, y, self.camera)
                conn.send(("move", origin, direction, np.asarray(self.camera["forward"])))
            if (event_type == MOUSE_BUTTON and button == 0 and state & KEY_RELEASED
                    and self.down):
                conn.send(("release",))
                self.down = False


def _draw_hud(c, lines, camera, drawn) -> list:
    """Debug text lines at the window's top left; only changed lines are redrawn.

    ``drawn``: ``[(line, item id), ...]`` on screen now; returns the new list. Each
    text request costs the GUI a frame, so unchanged lines are left alone.
    """
    new = []
    for i, line in enumerate(lines):
        if i < len(drawn) and drawn[i][0] == line:
            new.append(drawn[i])
            continue
        text, colour = (line, HUD_COLOUR) if isinstance(line, str) else line
        origin, direction = pixel_ray(HUD_LEFT, HUD_TOP + HUD_LINE * i, camera)
        position = (origin + HUD_DEPTH * direction).tolist()
        replace = drawn[i][1] if i < len(drawn) else -1
        new.append((line, c.addUserDebugText(text, position, list(colour), HUD_SIZE,
                                             replaceItemUniqueId=replace)))
    for _, uid in drawn[len(lines):]:
        c.removeUserDebugItem(uid)
    return new


def _draw_drag(c, start, end, drag_id) -> int:
    if start is None:
        if drag_id >= 0:
            c.removeUserDebugItem(drag_id)
        return -1
    return c.addUserDebugLine(list(start), list(end), [0.1, 0.3, 1.0], 3.0,
                              replaceItemUniqueId=drag_id)


if __name__ == "__main__":  # the viewer process: python -m lopal_envs.pipe.viewer R W
    _viewer_main(_Duplex(Connection(int(sys.argv[1]), writable=False),
                         Connection(int(sys.argv[2]), readable=False)))
