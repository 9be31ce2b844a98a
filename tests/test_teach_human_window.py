"""lopal-teach with a person: the pipe window opens, the trial is recorded and scored.

(The drag itself, through the force-torque path, is tested in test_pipe_mouse_window.py.)
"""

import subprocess
import sys
import time

import pytest
from _xvfb import assert_not_blank, drawn, running_xserver, stop

from lopal import Demonstration
from lopal_envs.experiments.leaderboard import read_rows


@pytest.fixture
def xserver():
    yield from running_xserver()


def test_a_person_teaches_in_gravity_compensation_through_lopal_teach(xserver, tmp_path):
    out = tmp_path / "teach"
    proc = subprocess.Popen(
        [sys.executable, "-m", "lopal_envs.cli.teach", "--participants", "human",
         "--modes", "gc", "--trials", "1", "--max-steps", "1000", "--countdown", "0.5",
         "--param", "lp-gmr+i.n_components=4", "--param", "lp-gmr+i.n_samples=50",
         "--no-plots", "--no-progress", "--bootstrap-resamples", "20", "--out", str(out)],
        env=xserver.env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    window = xserver.wait_for_window("Bullet Physics", proc, timeout=120)
    box = xserver.geometry(window)
    # the window stays blank until the viewer is ready; the countdown starts then
    shot = xserver.screenshot_until(tmp_path / "teach_window.png",
                                    lambda image: drawn(image, box), timeout=90)
    assert_not_blank(shot, box)
    # the countdown, then ~1 s of recording: more than the 2 q + 1 samples a trial needs
    time.sleep(1.5)
    end = time.monotonic() + 60
    while proc.poll() is None and time.monotonic() < end:
        # keep the trial as it is; again until lopal-teach is done (a press in a late
        # countdown does not count)
        xserver.xdotool("key", "Return")
        time.sleep(0.5)
    stdout, stderr = stop(proc, timeout=180)
    assert proc.returncode == 0, stderr
    rows = read_rows(out / "leaderboard.csv")
    assert sorted((r["participant"], r["trial"]) for r in rows) == [("human", "0"),
                                                                   ("human", "1")]
    trial = Demonstration.load(out / "demos" / "gc" / "human" / "trial_1.npz")
    assert trial.meta["demonstrator"] == "human (mouse)" and trial.meta["mode"] == "gc"
    assert trial.truncated and 0 < len(trial) < 1000  # ended by the person's Enter
    row = next(r for r in rows if r["trial"] == "1")
    assert int(row["trial_steps"]) == len(trial)
    assert float(row["user_peak_force"]) == 0.0  # nobody touched the handle
    # the FR3's friction held the untouched arm still: nothing to learn from, so the
    # trial is kept on disk but left out of the dataset, and the person is told why
    assert int(row["trial_rejected"]) == 1 and int(row["n_demos"]) == 1
    assert "zero path length" in trial.meta["rejected"]
    assert "trial 1 was not added to the dataset" in stderr


def test_a_person_needs_a_display_and_this_process(tmp_path, capsys, monkeypatch):
    from lopal_envs.cli.teach import main

    monkeypatch.delenv("DISPLAY", raising=False)
    with pytest.raises(SystemExit):
        main(["--participants", "human", "--out", str(tmp_path / "x")])
    assert "needs a display" in capsys.readouterr().err
    monkeypatch.setenv("DISPLAY", ":99")
    with pytest.raises(SystemExit):
        main(["--participants", "human", "--jobs", "2", "--out", str(tmp_path / "x")])
    assert "runs in this process" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--participants", "human", "--countdown", "-1", "--out", str(tmp_path / "x")])
    assert "--countdown must lie in [0, 60] s" in capsys.readouterr().err
