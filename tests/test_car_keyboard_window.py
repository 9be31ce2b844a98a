"""lopal-collect --keyboard as a person meets it: a real X server, real key presses.

Each test starts Xvfb, runs ``lopal-collect --keyboard`` in it, presses keys with
xdotool, takes a screenshot of the screen and checks the recorded files.
"""

import subprocess
import sys
import time

import numpy as np
import pytest
from _xvfb import assert_not_blank, read_line, running_xserver, stop

from lopal import Demonstration
from lopal_envs.car.render import GRASS, ROAD

TITLE = "lopal-collect"


@pytest.fixture
def xserver():
    yield from running_xserver()


def _start(xserver, out, *args):
    proc = subprocess.Popen(
        [sys.executable, "-m", "lopal_envs.cli.collect", "--keyboard", "--out", str(out),
         *args], env=xserver.env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True)
    window = xserver.wait_for_window(TITLE, proc)
    x, y, w, h = xserver.geometry(window)
    # keyboard focus: the pointer over the window (no window manager runs) and focus set
    xserver.xdotool("mousemove", x + w // 4, y + h // 2)
    xserver.xdotool("windowfocus", "--sync", window)
    return proc, (x, y, w, h)


def _count(image, colour):
    return int(np.sum(np.all(image == np.array(colour, dtype=np.uint8), axis=-1)))


def test_holding_the_gas_key_drives_the_car_forward_and_saves_the_lap(xserver, tmp_path):
    out = tmp_path / "laps"
    proc, (x, y, w, h) = _start(xserver, out, "-n", "1", "--max-steps", "120",
                                "--countdown", "0.5", "--seed", "3")
    xserver.xdotool("keydown", "Up")
    release = time.monotonic() + 2.0  # however long the screenshot takes
    time.sleep(1.0)
    shot = xserver.screenshot(tmp_path / "car_window.png")
    time.sleep(max(0.0, release - time.monotonic()))
    xserver.xdotool("keyup", "Up")
    stdout, stderr = stop(proc)
    assert proc.returncode == 0, stderr
    # the window as a person sees it: the track view (road and grass) and the panel
    assert_not_blank(shot, (x, y, w, h))
    view = shot[y:y + h, x:x + h]
    assert _count(view, ROAD) > 10_000 and _count(view, GRASS) > 10_000
    assert_not_blank(shot, (x + h, y, w - h, h), min_colours=5)  # text of the HUD

    assert sorted(p.name for p in out.iterdir()) == ["demo_000.npz"]
    demo = Demonstration.load(out / "demo_000.npz")
    assert "1 of 1 laps" in stdout and len(demo) == 120 and demo.truncated
    assert demo.meta["demonstrator"] == "keyboard" and demo.meta["seed"] == 3
    assert demo.observations.shape == (121, 16) and demo.rewards.shape == (120,)
    # the gas key was held from the start (it was pressed before the countdown ended)
    # for ~1.5 s (75 steps in real time; a loaded machine runs slower), then released;
    # nothing else was pressed
    gas = demo.actions[:, 1] == 1.0
    assert gas[0] and np.all(np.diff(gas.astype(int)) <= 0)  # gas, then coasting
    assert 30 <= gas.sum() < 120 and np.all(demo.actions[:, [0, 2]] == 0.0)
    # ... and the car moved forward along the road: speed, progress and distance grow
    obs = demo.observations
    heading = np.arctan2(obs[0, 3], obs[0, 2])
    moved = demo.poses[-1] - obs[0, :2]
    assert moved @ [np.cos(heading), np.sin(heading)] > 1.0  # metres, forwards
    assert obs[-1, -1] > obs[0, -1] + 0.004  # progress
    assert obs[gas.sum(), 4] > 1.0  # forward speed (m/s) when the key came up


def test_pause_discard_save_and_quit_keys(xserver, tmp_path):
    out = tmp_path / "laps"
    proc, (x, y, w, h) = _start(xserver, out, "-n", "2", "--max-steps", "2000",
                                "--countdown", "0.3")
    centre = (x + h // 2, y + h // 2)  # the middle of the track view (the infield)
    time.sleep(0.5)
    xserver.xdotool("keydown", "Up")
    time.sleep(1.0)
    xserver.xdotool("keyup", "Up")
    xserver.xdotool("key", "BackSpace")  # discard: the lap starts again at the line
    time.sleep(0.5)
    xserver.xdotool("keydown", "Up")
    time.sleep(0.6)
    xserver.xdotool("keyup", "Up")
    xserver.xdotool("key", "Return")  # save this lap now (incomplete)
    read_line(proc, str(out / "demo_000.npz"))  # saved: lap 2 has begun
    xserver.xdotool("key", "space")  # pause lap 2 (in its countdown or driving)

    def shows_pause(shot):  # a dark box over the (green) infield in the middle of the view
        patch = shot[centre[1] - 10:centre[1] + 10, centre[0] - 60:centre[0] + 60]
        return (np.all(patch < 70, axis=-1).mean() > 0.4
                and np.all(patch > 240, axis=-1).mean() > 0.03)

    paused = xserver.screenshot_until(tmp_path / "paused.png", shows_pause)
    xserver.xdotool("key", "Escape")  # quit: lap 2 is not saved
    stdout, stderr = stop(proc)
    assert proc.returncode == 0, stderr
    assert "1 of 2 laps" in stdout
    assert sorted(p.name for p in out.iterdir()) == ["demo_000.npz"]
    demo = Demonstration.load(out / "demo_000.npz")
    assert demo.truncated and not demo.terminated
    # saved after the discard: it holds only the second attempt (~0.6 s of gas plus
    # the coasting until Enter), not the first one's 1 s as well
    assert 10 <= np.sum(demo.actions[:, 1] == 1.0) <= 45
    assert shows_pause(paused), "no PAUSED message in the middle of the window"
