"""Pipe teaching by mouse as a person meets it: a real X server, real mouse drags.

Each test starts Xvfb, opens the pipe env's window (PyBullet's GUI on Mesa's software
OpenGL), drags the wrist handle with xdotool, takes a screenshot and checks the
recorded demonstration.
"""

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pybullet
import pytest
from _xvfb import assert_not_blank, read_line, running_xserver, stop

from lopal import Demonstration

TITLE = "Bullet Physics"
HERE = Path(__file__).parent


@pytest.fixture
def xserver():
    yield from running_xserver()


def _drag(xserver, start, offset, steps: int = 12, pause: float = 0.08):
    """Press on ``start`` and move by ``offset`` pixels in small steps, keep holding."""
    x, y = start
    # one xdotool run (its own sleeps between the moves): a process per move took
    # 40-100 ms each on a loaded machine
    moves = [("mousemove", x + offset[0] * k // steps, y + offset[1] * k // steps,
              "sleep", pause) for k in range(1, steps + 1)]
    xserver.xdotool("mousemove", x, y, "sleep", 0.1, "mousedown", 1,
                    *(word for move in moves for word in move))


def _screen_axes(camera: dict) -> tuple[np.ndarray, np.ndarray]:
    """World directions of the window's right and up (from the recorded camera)."""
    view = pybullet.computeViewMatrixFromYawPitchRoll(
        camera["cameraTargetPosition"], camera["cameraDistance"], camera["cameraYaw"],
        camera["cameraPitch"], 0.0, 2)
    rotation = np.asarray(view).reshape(4, 4, order="F")[:3, :3]
    return rotation[0], rotation[1]


def test_dragging_the_handle_moves_the_robot_in_gravity_compensation(xserver, tmp_path):
    out = tmp_path / "trial.npz"
    proc = subprocess.Popen(
        [sys.executable, "-m", "lopal_envs.pipe.human", "--out", str(out),
         "--countdown", "0.5"],
        env=xserver.env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = read_line(proc, "window open")
    x, y = (int(v) for v in line.split("(")[1].rstrip(")\n").split(","))
    read_line(proc, "attempt 1: recording")  # the countdown is over
    _drag(xserver, (x, y), (-120, 0))  # a first attempt, to the left ...
    xserver.xdotool("mouseup", 1)
    time.sleep(0.4)  # the window lags the input on a busy machine
    xserver.xdotool("key", "r")  # ... discarded: the trial starts again
    read_line(proc, "attempt 2: recording")  # back at the start, the countdown over
    _drag(xserver, (x, y), (120, 0))  # to the right on the screen
    time.sleep(0.5)  # holding: the window catches up
    shot = xserver.screenshot(tmp_path / "pipe_window.png")
    wx, wy, ww, wh = xserver.geometry(xserver.wait_for_window(TITLE))
    xserver.xdotool("mouseup", 1)
    xserver.xdotool("key", "Return")  # end the trial now and keep it
    stdout, stderr = stop(proc, timeout=90)
    assert proc.returncode == 0, stderr
    assert_not_blank(shot, (wx, wy, ww, wh))
    view = shot[wy:wy + wh, wx:wx + ww].astype(int)
    copper = (np.abs(view - [184, 115, 51]).max(axis=-1) < 60).sum()  # the pipe
    robot = ((view.min(axis=-1) > 150) & (np.ptp(view, axis=-1) < 10)).sum()  # white links
    hud = np.all(view[:120, :560] < 60, axis=-1).sum()  # dark text over the sky
    assert copper > 300 and robot > 2000 and hud > 300, (copper, robot, hud)

    demo = Demonstration.load(out)
    assert demo.truncated and not demo.terminated and 50 < len(demo) < 2000
    assert demo.meta["mode"] == "gc" and demo.meta["demonstrator"] == "human (mouse)"
    assert np.all(demo.actions[:, 6] == -1.0)  # compliance 0 all along: GC
    force = np.linalg.norm(demo.observations[:, 26:29], axis=1)  # sensed at the wrist
    assert force[1:5].max() < 1.0  # nobody touched it before the press
    # the user's pull: its peak depends on how far the light arm lags the cursor, which
    # is less on a quiet machine (9.8 N seen there, 10-20 N under load): 5 N, the same
    # floor as the wrist's
    assert (force > 5.0).sum() >= 30 and demo.meta["user_peak_force"] > 5.0
    # the handle followed the drag: to the screen's right, little up or down (after the
    # release a gravity-compensated arm coasts on, so the farthest point is checked);
    # the discarded first attempt (to the left) is not in the file
    right, up = _screen_axes(demo.meta["camera"])
    moved = demo.observations[:, :3] - demo.observations[0, :3]
    far = moved[np.argmax(moved @ right)]
    assert far @ right > 0.05 and abs(far @ up) < 0.5 * (far @ right), far
    assert (moved @ right).min() > -0.01


def test_shared_autonomy_yields_to_the_drag_and_the_led_asks_for_help(xserver, tmp_path):
    out = tmp_path / "trial.npz"
    proc = subprocess.Popen(
        [sys.executable, str(HERE / "_pipe_trial.py"), str(out), "200", "0.5"],
        env=xserver.env(), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True)
    words = read_line(proc, "handle").split()
    handle, led = (int(words[1]), int(words[2])), (int(words[4]), int(words[5]))
    read_line(proc, "recording")  # the countdown is over
    _drag(xserver, handle, (0, -120), steps=10)  # lift the probe off the pipe
    time.sleep(0.3)
    xserver.xdotool("mouseup", 1)
    read_line(proc, "saved")

    def red_led(shot):
        patch = shot[led[1] - 6:led[1] + 7, led[0] - 6:led[0] + 7].astype(int)
        return ((patch[..., 0] > 180) & (patch[..., 1] < 80)).sum() >= 10

    # until the window has caught up with the last state
    shot = xserver.screenshot_until(tmp_path / "pipe_led.png", red_led)
    stdout, stderr = stop(proc, timeout=30, stdin="close\n")
    assert proc.returncode == 0, stderr
    # the LED is red: eq. 6 slowed the DS below the threshold (the reference is poor)
    assert red_led(shot)

    demo = Demonstration.load(out)
    assert demo.meta["mode"] == "lopal" and len(demo) == 200
    assert demo.meta["red_led_steps"] == 200  # eq. 6: s = s_min < led_threshold
    compliance = 0.5 * (demo.actions[:, 6] + 1.0)  # 1 - alpha_h of every step
    assert compliance[0] > 0.99  # the robot starts with full autonomy ...
    assert compliance.min() < 0.5  # ... and yields to the person's pull (eq. 7-9)
    force = np.linalg.norm(demo.observations[:, 26:29], axis=1)
    assert force[np.argmin(compliance)] > 3.0 or force.max() > 10.0
