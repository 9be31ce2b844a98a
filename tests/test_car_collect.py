"""lopal-collect: scripted recording, file handling, argument checks, keyboard pieces."""

import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

from lopal import Demonstration, load_demos
from lopal_envs.cli import collect


def test_scripted_collection_writes_seeded_demos(tmp_path):
    out = tmp_path / "demos"
    assert collect.main(["--out", str(out), "-n", "2", "--driver", "tired", "--seed", "4",
                         "--max-steps", "120"]) == 0
    demos = load_demos(out)
    assert [p.name for p in sorted(out.glob("*.npz"))] == ["demo_000.npz", "demo_001.npz"]
    assert [d.meta["seed"] for d in demos] == [4, 5]
    assert all(d.meta["demonstrator"] == "tired" and len(d) == 120 and d.truncated
               for d in demos)
    assert not np.array_equal(demos[0].actions, demos[1].actions)
    # the same command again refuses to overwrite ...
    with pytest.raises(SystemExit) as exc:
        collect.main(["--out", str(out), "-n", "1", "--max-steps", "50"])
    assert exc.value.code == 2
    # ... unless asked to; "mixed" starts with the first profile
    collect.main(["--out", str(out), "-n", "1", "--max-steps", "50", "--overwrite"])
    assert load_demos(out / "demo_000.npz")[0].meta["demonstrator"] == "average"


@pytest.mark.parametrize("argv", [["-n", "0"], ["--max-steps", "0"], ["--track-width", "-2"],
                                  ["--driver", "racer"]])
def test_bad_options_exit_with_usage_error(tmp_path, argv):
    with pytest.raises(SystemExit) as exc:
        collect.main(["--out", str(tmp_path), *argv])
    assert exc.value.code == 2


def test_help_documents_every_option(capsys):
    with pytest.raises(SystemExit) as exc:
        collect.main(["--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    for option in ("--out", "--num-demos", "--driver", "--seed", "--track", "--track-width",
                   "--max-steps", "--prefix", "--overwrite", "--keyboard", "--zoom",
                   "--countdown"):
        assert option in text
    # the keys of the keyboard window, from the same table the window shows
    for keys, meaning in collect.KEYS:
        assert keys in text and meaning in text


def test_keys_to_action_gives_valid_keyboard_actions():
    env = gym.make("lopal/CarTrack-v0")
    combos = [(a, b, c, d) for a in (0, 1) for b in (0, 1) for c in (0, 1) for d in (0, 1)]
    for combo in combos:
        assert collect.keys_to_action(*combo) in env.action_space
    assert np.array_equal(collect.keys_to_action(True, False, False, False), [-1, 0, 0])
    assert np.array_equal(collect.keys_to_action(False, True, True, False), [1, 1, 0])
    assert np.array_equal(collect.keys_to_action(True, True, False, False), [0, 0, 0])
    assert np.allclose(collect.keys_to_action(False, False, False, True), [0, 0, 0.8])


def test_lap_recorder_builds_a_demonstration_in_the_shipped_format(tmp_path):
    env = gym.make("lopal/CarTrack-v0", max_episode_steps=30)
    recorder = collect.LapRecorder()
    obs, info = env.reset(seed=0)
    recorder.start(obs)
    action = collect.keys_to_action(False, False, True, False)
    done = False
    while not done:
        obs, reward, terminated, truncated, info = env.step(action)
        recorder.add(action, obs, reward, info)
        done = terminated or truncated
    demo = recorder.demonstration(terminated, truncated, env.unwrapped.dt,
                                  {"demonstrator": "keyboard"})
    assert len(demo) == len(recorder) == 30 and demo.truncated and not demo.terminated
    assert demo.observations.shape == (31, 16) and demo.actions.shape == (30, 3)
    assert np.array_equal(demo.observations[0], env.reset(seed=0)[0])
    assert demo.meta == {"demonstrator": "keyboard"} and demo.env_id == "lopal/CarTrack-v0"
    loaded = Demonstration.load(demo.save(tmp_path / "lap.npz"))
    for name in ("poses", "penalties", "actions", "observations", "rewards"):
        assert np.array_equal(getattr(loaded, name), getattr(demo, name))
    # a new attempt forgets the old one
    recorder.start(env.reset(seed=1)[0])
    assert len(recorder) == 0 and len(recorder.observations) == 1


@pytest.mark.parametrize("argv, names", [
    (["--seed", "-1"], "--seed"),
    (["--track", "-3"], "--track"),
    (["--prefix", "../x"], "--prefix"),
    (["--prefix", "sub/x"], "--prefix"),
    (["--prefix", ".hidden"], "--prefix"),
    (["--zoom", "0"], "--zoom"),
    (["--countdown", "-1"], "--countdown"),
    (["--track-width", "nan"], "--track-width"),
])
def test_bad_arguments_are_one_line_and_write_nothing(tmp_path, argv, names, capsys):
    """Issue 11 item 7: one error line on stderr, exit 2, nothing written (not even --out)."""
    out = tmp_path / "nested" / "out"
    with pytest.raises(SystemExit) as exc:
        collect.main(["--out", str(out), "-n", "1", "--max-steps", "5", *argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("lopal-collect: error:")]
    assert len(lines) == 1 and names in lines[0]
    assert list(tmp_path.rglob("*")) == []


def test_a_prefix_leaving_out_is_refused_end_to_end(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "lopal_envs.cli.collect", "--out", "out", "-n", "1",
         "--max-steps", "5", "--prefix", "../x"], capture_output=True, text=True,
        cwd=tmp_path)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert result.stderr.splitlines()[-1].startswith("lopal-collect: error: --prefix")
    assert list(tmp_path.rglob("*")) == []


def test_out_naming_a_file_is_a_usage_error(tmp_path, capsys):
    target = tmp_path / "file"
    target.write_text("x")
    with pytest.raises(SystemExit) as exc:
        collect.main(["--out", str(target), "-n", "1"])
    assert exc.value.code == 2 and "not a folder" in capsys.readouterr().err
    assert target.read_text() == "x"


def test_keyboard_without_a_display_is_one_line(tmp_path, monkeypatch):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["SDL_VIDEODRIVER"] = "x11"  # no X server to talk to
    result = subprocess.run(
        [sys.executable, "-m", "lopal_envs.cli.collect", "--keyboard", "--out",
         str(tmp_path / "laps"), "-n", "1"], capture_output=True, text=True, env=env)
    assert result.returncode == 1
    assert "lopal-collect: error: cannot open the keyboard window" in result.stderr
    assert "Traceback" not in result.stderr and not (tmp_path / "laps").exists()
