"""A real X server for tests of windows: Xvfb, xdotool input and root-window screenshots.

Tests that use an X server (a fixture doing ``yield from running_xserver()``) are skipped, with the reason, where Xvfb, xdotool
or ImageMagick's ``import`` is missing; ``.ci/run`` installs them, so CI runs them.
"""

from __future__ import annotations

import os
import selectors
import shutil
import subprocess
import time

import numpy as np
import pytest

TOOLS = {"Xvfb": "xvfb", "xdotool": "xdotool", "xwininfo": "x11-utils",
         "import": "imagemagick"}
SCREEN = (1280, 800)


class XServer:
    """One Xvfb display; the display number is chosen by Xvfb itself (``-displayfd``)."""

    def __init__(self):
        read, write = os.pipe()
        # -noreset: else Xvfb resets whenever its last client leaves (every xwininfo and
        # xdotool call before the program's window is up): a client connecting meanwhile
        # is refused ("cannot connect to X server") and the pointer jumps back
        self.proc = subprocess.Popen(
            ["Xvfb", "-displayfd", str(write), "-screen", "0",
             f"{SCREEN[0]}x{SCREEN[1]}x24", "-nolisten", "tcp", "-noreset"],
            pass_fds=(write,), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.close(write)
        with os.fdopen(read) as fh:
            number = fh.readline().strip()
        if not number:
            self.proc.kill()
            pytest.skip("Xvfb did not start")
        self.display = f":{number}"
        # -displayfd reports the number once Xvfb listens; a client connecting at once
        # was still refused once on a loaded machine (SDL: "x11 not available"), so wait
        # until one gets in
        end = time.monotonic() + 20.0
        while self.run("xwininfo", "-root", check=False) == "" and time.monotonic() < end:
            time.sleep(0.1)

    def env(self, **extra) -> dict:
        """Environment for a child process drawing on this display."""
        env = dict(os.environ)
        env.pop("WAYLAND_DISPLAY", None)
        env.update(DISPLAY=self.display, SDL_VIDEODRIVER="x11", **extra)
        return env

    def run(self, *args, check: bool = True) -> str:
        result = subprocess.run(list(args), env=self.env(), capture_output=True, text=True,
                                timeout=30)
        if check and result.returncode != 0:
            raise RuntimeError(f"{args[0]} failed: {result.stderr.strip()}")
        return result.stdout

    def xdotool(self, *args) -> str:
        return self.run("xdotool", *(str(a) for a in args))

    def wait_for_window(self, name: str, proc=None, timeout: float = 60.0) -> str:
        """Id of the first window whose title contains ``name`` (waits for it)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if proc is not None and proc.poll() is not None:
                out, err = proc.communicate()
                raise AssertionError(f"the program exited ({proc.returncode}) before its "
                                     f"window appeared:\n{out}\n{err}")
            # xwininfo, not `xdotool search --name`: xdotool 3.2016 cannot read SDL's
            # UTF8_STRING window names
            for line in self.run("xwininfo", "-root", "-tree", check=False).splitlines():
                window, _, rest = line.strip().partition(" ")
                if window.startswith("0x") and rest.startswith('"') and name in rest:
                    return window
            time.sleep(0.1)
        raise AssertionError(f"no window named {name!r} after {timeout} s")

    def geometry(self, window: str) -> tuple[int, int, int, int]:
        """x, y, width, height of a window on the screen."""
        values = {}
        for line in self.xdotool("getwindowgeometry", "--shell", window).splitlines():
            key, _, value = line.partition("=")
            values[key] = int(value)
        return values["X"], values["Y"], values["WIDTH"], values["HEIGHT"]

    def screenshot(self, path) -> np.ndarray:
        """Save the whole screen as PNG at ``path`` (what a person sees) and return it."""
        import imageio.v2 as imageio

        self.run("import", "-window", "root", str(path))
        return np.asarray(imageio.imread(path))[..., :3]

    def screenshot_until(self, path, shows, timeout: float = 20.0) -> np.ndarray:
        """:meth:`screenshot` again until ``shows(image)`` or ``timeout`` s; the last one.

        A loaded machine draws late: a test looks until the window shows what it checks.
        """
        end = time.monotonic() + timeout
        image = self.screenshot(path)
        while not shows(image) and time.monotonic() < end:
            time.sleep(0.1)
            image = self.screenshot(path)
        return image

    def close(self):
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()


def running_xserver():
    """Generator for a test module's fixture: ``yield from running_xserver()``."""
    missing = [f"{tool} (Debian package {pkg})" for tool, pkg in TOOLS.items()
               if shutil.which(tool) is None]
    if missing:
        pytest.skip("no X server for window tests: missing " + ", ".join(missing)
                    + "; .ci/run installs them")
    server = XServer()
    try:
        yield server
    finally:
        server.close()


def _blankness(image: np.ndarray, box, min_colours: int) -> str | None:
    """Why a screenshot (region) is no drawn picture, or None if it is one."""
    region = image if box is None else image[box[1]:box[1] + box[3], box[0]:box[0] + box[2]]
    colours = len(np.unique(region.reshape(-1, 3), axis=0))
    if colours < min_colours:
        return f"only {colours} colours: blank window?"
    if float(region.std()) <= 10.0:
        return "an almost uniform screenshot"
    return None


def assert_not_blank(image: np.ndarray, box=None, min_colours: int = 20) -> None:
    """A screenshot (region) shows a drawn picture: many colours, not one flat fill."""
    reason = _blankness(image, box, min_colours)
    assert reason is None, reason


def drawn(image: np.ndarray, box=None, min_colours: int = 20) -> bool:
    """Whether :func:`assert_not_blank` passes (to wait for a picture)."""
    return _blankness(image, box, min_colours) is None


def read_line(proc, prefix: str, timeout: float = 90.0) -> str:
    """The first line of the child's stdout starting with ``prefix`` (waits for it)."""
    selector = selectors.DefaultSelector()
    selector.register(proc.stdout, selectors.EVENT_READ)
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if selector.select(timeout=0.5):
            line = proc.stdout.readline()
            if not line:
                break
            if line.startswith(prefix):
                return line
    proc.kill()
    raise AssertionError(f"no '{prefix}' line: {proc.communicate()}")


def stop(proc, timeout: float = 30.0, stdin: str | None = None) -> tuple[str, str]:
    """Wait for a child to exit (killing it after ``timeout``); its stdout and stderr."""
    try:
        return proc.communicate(stdin, timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        raise AssertionError(f"still running after {timeout} s:\n{out}\n{err}") from None
