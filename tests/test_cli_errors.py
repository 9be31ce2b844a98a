"""Every CLI: each bad argument or file is one line on stderr, no traceback, nothing written."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import lopal
import lopal_envs

TESTS = Path(__file__).parent


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("cli_errors")
    a_file = root / "a_file.txt"
    a_file.write_text("not a folder")
    corrupt = root / "corrupt"
    corrupt.mkdir()
    shutil.copy(sorted((lopal_envs.DATA_DIR / "car_default").glob("*.npz"))[0], corrupt)
    (corrupt / "demo_999.npz").write_bytes(b"PK\x03\x04 truncated")
    board_dir = root / "board_is_a_dir"
    (board_dir / "leaderboard.csv").mkdir(parents=True)
    bad_demo = root / "bad_demo.npz"
    bad_demo.write_bytes(b"garbage")
    return {"root": root, "file": a_file, "corrupt": corrupt, "board_dir": board_dir,
            "bad_demo": bad_demo}


def _evaluate(argv):
    from lopal_envs.cli.evaluate import main
    return main(argv)


def _teach(argv):
    from lopal_envs.cli.teach import main
    return main(argv)


def _train(argv):
    from lopal_baselines.rlpd.cli import main
    return main(argv)


def _collect(argv):
    from lopal_envs.cli.collect import main
    return main(argv)


# (tool, arguments, what the one line must say); "{x}" names a fixture file
CASES = [
    (_evaluate, ["--out", "{file}"], "is a file, not a folder"),
    (_evaluate, ["--out", "{file}/sub"], "is a file, not a folder"),
    (_evaluate, ["--out", "/proc/lopal_out"], "cannot create it"),
    (_evaluate, ["--out", "{board_dir}"], "leaderboard.csv is not a file"),
    (_evaluate, ["--seed", "-1"], "--seed: expected an integer >= 0, got -1"),
    (_evaluate, ["--ref-points", "1"], "--ref-points must be >= 2"),
    (_evaluate, ["--figure-session", "-5"], "--figure-session: expected an integer >= 0"),
    (_evaluate, ["--figure-session", "5"], "the run has sessions 0..2"),
    (_evaluate, ["--track", "abc"], "track must be an int seed"),
    (_evaluate, ["--env-kwarg", "track_width=-5"], "track_width must be a finite number in (0, 100]"),
    (_evaluate, ["--env-kwarg", "bogus=1"], "unexpected keyword argument 'bogus'"),
    (_evaluate, ["--env", "lopal/Nope-v0"], "unknown env id 'lopal/Nope-v0'"),
    (_evaluate, ["--methods", "nope"], "unknown method(s) nope"),
    (_evaluate, ["--jobs", "0"], "--jobs: expected a positive integer"),
    (_evaluate, ["--dataset-size", "99"], "dataset_size 99 needs at least that many"),
    (_evaluate, ["--demos", "{corrupt}"], "demo_999.npz"),
    (_evaluate, ["--demos", "{root}/missing"], "no such file or folder"),
    (_evaluate, ["--plot-metric", "bogus"], "is not a leaderboard column"),
    (_evaluate, ["--videos", "1", "--no-rollout"], "videos film the closed-loop episodes"),
    (_evaluate, ["--videos", "-1"], "--videos: expected an integer >= 0"),
    (_evaluate, ["--video-detail", "pretty"], "--video-detail: invalid choice: 'pretty'"),
    (_teach, ["--pipe", "-1"], "--pipe: expected an integer >= 0, got -1"),
    (_teach, ["--gc-method", "foo"], "unknown gc_method 'foo'"),
    (_teach, ["--r-plus", "2"], "'r_plus' must lie in (0, 1], got 2.0"),
    (_teach, ["--wrench-a", "-1"], "'a' must be a positive number"),
    (_teach, ["--initial-demo", "{bad_demo}"], "bad_demo.npz"),
    (_teach, ["--initial-demo", "{root}/missing.npz"], "missing.npz: no such file"),
    (_teach, ["--seed", "-1"], "--seed: expected an integer >= 0"),
    (_teach, ["--stall-time", "-1"], "--stall-time must be >= 0"),
    (_teach, ["--env-kwarg", "bogus=1"], "unexpected keyword argument 'bogus'"),
    (_teach, ["--out", "{file}"], "is a file, not a folder"),
    (_teach, ["--trials", "0"], "--trials: expected a positive integer"),
    (_train, ["--env-kwargs", '{"track_width": -5}'], "track_width must be a finite number in"),
    (_train, ["--env-kwargs", "[1]"], "must be a JSON object"),
    (_train, ["--net-arch", "0"], "--net-arch: expected a positive integer, got 0"),
    (_train, ["--seed", "-1"], "--seed: expected an integer >= 0"),
    (_train, ["--out", "{file}"], "is a file, not a folder"),
    (_train, ["--gamma", "2"], "--gamma must lie in (0, 1]"),
    (_train, ["--demos", "{corrupt}"], "demo_999.npz"),
    (_train, ["--leaderboard", "{board_dir}/leaderboard.csv"], "is not a file"),
    (_train, ["--resume"], "holds no run (no config.json)"),
    (_collect, ["--seed", "-1"], "--seed"),
    (_collect, ["--track", "-3"], "--track"),
    (_collect, ["--prefix", "../x"], "--prefix"),
    (_collect, ["--out", "{file}"], "a_file.txt"),
]


@pytest.mark.parametrize("tool, argv, message", CASES,
                         ids=[f"{t.__name__[1:]} {' '.join(a)}" for t, a, _ in CASES])
def test_bad_argument_is_one_line_and_writes_nothing(tool, argv, message, files, tmp_path,
                                                     capsys):
    argv = [a.format(**files) if "{" in a and not a.startswith(("{\"", "[")) else a
            for a in argv]
    out = tmp_path / "out"
    if "--out" not in argv:
        argv = argv + ["--out", str(out)]
    if tool is _train and "--steps" not in argv:
        argv = argv + ["--steps", "10", "--quiet"]
    with pytest.raises(SystemExit) as exit_info:
        tool(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert err.count("\n") == 1, err  # exactly one line
    assert message in err, err
    assert not out.exists()  # validated before anything was created


def _tiny_rlpd(out, *extra):
    return [sys.executable, "-m", "lopal_baselines.rlpd.cli",
            "--env", "test_rlpd_envs:rlpd-test/Reach1D-v0", "--out", str(out),
            "--steps", "60", "--learning-starts", "20", "--checkpoint-every", "30",
            "--eval-every", "0", "--utd", "1", "--n-critics", "2", "--net-arch", "8",
            "--batch-size", "8", "--quiet", *extra]


@pytest.fixture(scope="module")
def rlpd_run(tmp_path_factory):
    """A finished tiny RLPD run (demos recorded in the test env)."""
    import os

    from test_rlpd_envs import record_demos

    root = tmp_path_factory.mktemp("rlpd_cli")
    demos = root / "demos"
    lopal.save_demos(record_demos(2, seed=0), demos)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS),
                                                       os.environ.get("PYTHONPATH", "")])}
    run = root / "run"
    # trained in this process: the tests below start the processes that must fail
    assert _train(_tiny_rlpd(run, "--demos", str(demos))[3:]) == 0
    return {"run": run, "demos": demos, "env": env}


def _copy_run(rlpd_run, tmp_path):
    copy = tmp_path / "run"
    shutil.copytree(rlpd_run["run"], copy)
    return copy


def test_rlpd_resume_with_a_corrupt_config_is_one_line(rlpd_run, tmp_path):
    run = _copy_run(rlpd_run, tmp_path)
    (run / "config.json").write_text('{"env": "rlpd-test/Reach1D-v0", trunc')
    result = subprocess.run(_tiny_rlpd(run, "--demos", str(rlpd_run["demos"]), "--resume",
                                       "--steps", "90"), env=rlpd_run["env"],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 2 and result.stderr.count("\n") == 1, result.stderr
    assert "config.json is corrupt" in result.stderr and "Traceback" not in result.stderr


def test_rlpd_resume_with_a_truncated_buffer_is_one_line(rlpd_run, tmp_path):
    run = _copy_run(rlpd_run, tmp_path)
    latest = run / "checkpoints" / (run / "checkpoints" / "latest").read_text().strip()
    data = (latest / "buffer.npz").read_bytes()
    (latest / "buffer.npz").write_bytes(data[: len(data) // 2])
    result = subprocess.run(_tiny_rlpd(run, "--demos", str(rlpd_run["demos"]), "--resume",
                                       "--steps", "90"), env=rlpd_run["env"],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 1, result.stderr
    assert result.stderr.count("\n") == 1 and "Traceback" not in result.stderr
    assert "buffer.npz: cannot read checkpoint" in result.stderr  # the file is named
    assert "buffer" not in result.stdout


def test_rlpd_removes_stale_temporaries_and_refuses_a_second_launch(rlpd_run, tmp_path,
                                                                   capsys):
    import time

    from filelock import FileLock

    from lopal_baselines.rlpd.run import run_lock

    run = _copy_run(rlpd_run, tmp_path)
    stale = run / "checkpoints" / ".tmp_step_000000045_99999"
    stale.mkdir()
    (stale / "model.zip").write_bytes(b"half written")
    with FileLock(run_lock(run).lock_file):  # a first run holds the folder
        start = time.monotonic()
        held = subprocess.run(_tiny_rlpd(run, "--demos", str(rlpd_run["demos"]), "--resume",
                                         "--steps", "90"), env=rlpd_run["env"],
                              capture_output=True, text=True, timeout=300)
        assert time.monotonic() - start < 60  # refused at once, not after a wait
    assert held.returncode == 2 and held.stderr.count("\n") == 1
    assert "another lopal-train-rlpd is running in it" in held.stderr
    assert stale.exists()  # the refused launch touched nothing
    # the launch after it, in this process (the refused one above is the real process)
    assert _train(_tiny_rlpd(run, "--demos", str(rlpd_run["demos"]), "--resume",
                             "--steps", "90")[3:]) == 0
    assert not stale.exists() and "removed 1 temporary checkpoint" in capsys.readouterr().err
    eval_rows = (run / "eval.csv").read_text().splitlines()
    assert eval_rows[0].startswith("seed,timesteps")
    assert json.loads((run / "config.json").read_text())["steps"] == 90
