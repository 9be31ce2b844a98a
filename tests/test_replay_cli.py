"""lopal-replay: demonstrations to mp4 / png, and its bad arguments."""

import subprocess
import sys

import imageio.v2 as imageio
import pytest

import lopal_envs
from lopal import Demonstration
from lopal_envs.cli import replay

CAR = "lopal/CarTrack-v0"


def _short_laps(folder, n=2, steps=120):
    folder.mkdir(parents=True, exist_ok=True)
    for i, demo in enumerate(lopal_envs.default_demos(CAR)[:n]):
        Demonstration(poses=demo.poses[:steps], penalties=demo.penalties[:steps],
                      observations=demo.observations[:steps + 1], dt=demo.dt, env_id=CAR,
                      meta=demo.meta).save(folder / f"lap_{i}.npz")
    return folder


def test_a_folder_becomes_one_video_and_a_still(tmp_path):
    laps = _short_laps(tmp_path / "laps")
    video, still = tmp_path / "out" / "laps.mp4", tmp_path / "out" / "first.png"
    result = subprocess.run(
        [sys.executable, "-m", "lopal_envs.cli.replay", str(laps), "--video", str(video),
         "--still", str(still), "--speed", "2"], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert "2 demonstration(s), 60 frames" in result.stdout  # 2 x 120 steps / stride 4
    reader = imageio.get_reader(video)
    assert reader.count_frames() == 60 and reader.get_meta_data()["fps"] == 25
    reader.close()
    assert imageio.imread(still).shape == (480, 480, 3)
    assert sorted(p.name for p in video.parent.iterdir()) == ["first.png", "laps.mp4"]


@pytest.mark.parametrize("argv, message", [
    ([], "nothing to write"),
    (["--video", "out.avi"], "--video must end in .mp4"),
    (["--still", "out.jpg"], "--still must end in .png"),
    (["--video", "out.mp4", "--fps", "0"], "--fps"),
    (["--video", "out.mp4", "--speed", "nan"], "--speed"),
    (["--video", "out.mp4", "--env-kwarg", "track"], "KEY=VALUE"),
])
def test_bad_arguments_are_one_usage_line(tmp_path, argv, message, capsys, monkeypatch):
    laps = _short_laps(tmp_path / "laps", n=1, steps=5)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        replay.main([str(laps), *argv])
    assert exc.value.code == 2
    lines = [x for x in capsys.readouterr().err.splitlines() if x.startswith("lopal-replay")]
    assert len(lines) == 1 and message in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["laps"]


def test_missing_sources_and_existing_outputs(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    for source, extra, message in [
        (tmp_path / "nope.npz", [], "does not exist"),
        (empty, [], "holds no .npz"),
    ]:
        with pytest.raises(SystemExit):
            replay.main([str(source), "--video", str(tmp_path / "v.mp4"), *extra])
        assert message in capsys.readouterr().err
    laps = _short_laps(tmp_path / "laps", n=1, steps=5)
    (tmp_path / "v.mp4").write_bytes(b"keep")
    with pytest.raises(SystemExit):
        replay.main([str(laps), "--video", str(tmp_path / "v.mp4")])
    assert "--overwrite" in capsys.readouterr().err
    assert (tmp_path / "v.mp4").read_bytes() == b"keep"
    assert replay.main([str(laps), "--video", str(tmp_path / "v.mp4"), "--overwrite"]) == 0
    assert imageio.get_reader(tmp_path / "v.mp4").count_frames() == 3


@pytest.mark.parametrize("content, kwarg, message", [
    (b"not a zip", None, "bad.npz"),
    (None, "bogus=1", "bogus"),
    (None, "track=-3", "track"),
])
def test_bad_files_and_env_kwargs_are_one_error_line(tmp_path, capsys, content, kwarg,
                                                     message):
    laps = _short_laps(tmp_path / "laps", n=1, steps=5)
    if content is not None:
        (laps / "bad.npz").write_bytes(content)
    argv = [str(laps), "--video", str(tmp_path / "out" / "v.mp4"), "--still",
            str(tmp_path / "out" / "v.png")]
    assert replay.main(argv + (["--env-kwarg", kwarg] if kwarg else [])) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("lopal-replay: error:") and message in err[0]
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_help_names_both_envs_and_outputs(capsys):
    with pytest.raises(SystemExit):
        replay.main(["--help"])
    text = capsys.readouterr().out
    for word in ("--video", "--still", "--fps", "--speed", "--env-kwarg", "FILE_OR_DIR"):
        assert word in text
