"""The bad-input battery of every CLI (issue 20): each case is refused before any unit
runs, with rc != 0, no traceback, at most 3 lines on stderr, and nothing in ``--out``.

Each CLI's ``main(argv)`` runs in this process (it exits through ``SystemExit`` or
returns the status); only the signal cases start a subprocess. Faults are simulated by
patching the write path: the tests run as root, for whom ``chmod`` blocks nothing, so
a read-only folder is an ``OSError(EROFS)`` from ``mkstemp`` and a full disk an
``OSError(ENOSPC)`` from ``os.fsync`` / ``torch.save``, exactly what the kernel returns.
"""

import errno
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import lopal_envs

TESTS = Path(__file__).parent
CAR = sorted((lopal_envs.DATA_DIR / "car_default").glob("*.npz"))
PIPE = sorted((lopal_envs.DATA_DIR / "pipe_default").glob("*.npz"))


def _fields(path) -> dict:
    with np.load(path, allow_pickle=False) as archive:
        return {name: archive[name] for name in archive.files}


def _write(path: Path, fields: dict) -> None:
    with open(path, "wb") as fh:
        np.savez(fh, **fields)


def _cut(fields: dict, n: int) -> dict:
    out = dict(fields)
    for name in ("poses", "penalties", "quality", "actions", "rewards"):
        if name in fields:  # quality: in files recorded since it exists
            out[name] = fields[name][:n]
    out["observations"] = fields["observations"][: n + 1]
    return out


def _changed(**changes):
    def make(fields):
        return {**fields, **{k: (v(fields) if callable(v) else v) for k, v in changes.items()}}
    return make


# name -> how the bad file differs from the first shipped car demo
BAD_CAR_DEMOS = {
    "npy_renamed": None,
    "dangling_link": None,
    "dt_array": _changed(dt=np.array([0.02, 0.02])),
    "terminated_array": _changed(terminated=np.array([True, False])),
    "two_samples": lambda f: _cut(f, 2),
    "constant_poses": _changed(poses=lambda f: np.repeat(f["poses"][:1], len(f["poses"]), 0)),
    "poses_3d": _changed(poses=lambda f: np.hstack([f["poses"], f["poses"][:, :1]])),
    "poses_1e300": _changed(poses=lambda f: f["poses"] * 0 + 1e300),
    "poses_1e6_off_track": _changed(poses=lambda f: f["poses"] + 1e6,
                                    penalties=lambda f: f["penalties"] * 0),
    "labelled_pipe": _changed(env_id=np.str_("lopal/PipeTrace-v0")),
    "format_version_99": _changed(format_version=np.int64(99)),
    "dt_0.5": _changed(dt=np.float64(0.5)),
    "no_observations": lambda f: {k: v for k, v in f.items() if k != "observations"},
    "actions_7_wide": _changed(actions=lambda f: np.zeros((len(f["poses"]), 7))),
}

MESSAGES = {
    "npy_renamed": "a single array (.npy)",
    "dangling_link": "a symbolic link to a missing file",
    "dt_array": "field 'dt' must be a single value",
    "terminated_array": "field 'terminated' must be a single value",
    "two_samples": "has 2 samples; needs at least",
    "constant_poses": "zero path length",
    "poses_3d": "poses have 3 dimension(s), lopal/CarTrack-v0 has 2",
    "poses_1e300": "beyond +-10000",
    "poses_1e6_off_track": "beyond +-10000",
    "labelled_pipe": "recorded in lopal/PipeTrace-v0, not in lopal/CarTrack-v0",
    "format_version_99": "format_version 99",
    "dt_0.5": "recorded with dt 0.5 s, lopal/CarTrack-v0 steps 0.02 s",
    "no_observations": "has no 'observations'",
    "actions_7_wide": "'actions' are 7-wide",
    "mixed_envs": "recorded in lopal/PipeTrace-v0, not in lopal/CarTrack-v0",
}


@pytest.fixture(scope="module")
def demo_sets(tmp_path_factory):
    """One folder per bad case: a good car demo beside the bad file ``z_bad.npz``."""
    root = tmp_path_factory.mktemp("battery")
    good = _fields(CAR[0])
    sets = {}
    for name, make in [*BAD_CAR_DEMOS.items(), ("mixed_envs", None)]:
        folder = root / name
        folder.mkdir()
        shutil.copy(CAR[1], folder / "a_good.npz")
        bad = folder / "z_bad.npz"
        if name == "npy_renamed":
            with open(bad, "wb") as fh:
                np.save(fh, good["poses"])
        elif name == "dangling_link":
            os.symlink(folder / "missing.npz", bad)
        elif name == "mixed_envs":
            shutil.copy(PIPE[0], bad)
        else:
            _write(bad, make(good))
        sets[name] = folder
    pipe_only = root / "pipe_only"
    pipe_only.mkdir()
    shutil.copy(PIPE[0], pipe_only)
    sets["pipe_only"] = pipe_only
    return sets


def _evaluate(argv):
    from lopal_envs.cli.evaluate import main
    return main(argv)


def _teach(argv):
    from lopal_envs.cli.teach import main
    return main(argv)


def _train(argv):
    from lopal_baselines.rlpd.cli import main
    return main([*argv, "--steps", "10", "--quiet"])


def _export(argv):
    from lopal_envs.cli.export_minari import main
    return main(argv)


def _run(tool, argv, capsys) -> tuple[int, str]:
    try:
        rc = tool(argv)
    except SystemExit as exc:
        rc = exc.code
    return rc, capsys.readouterr().err


def _assert_refused(rc, err, message, out: Path):
    assert rc not in (0, None), err
    assert "Traceback" not in err, err
    assert len(err.splitlines()) <= 3, err
    assert message in err, err
    assert not out.exists() or not any(out.iterdir()), "wrote into --out"


EVALUATE_DEMO_CASES = [n for n in MESSAGES if n not in ("no_observations", "actions_7_wide")]
TRAIN_DEMO_CASES = ["two_samples", "poses_3d", "labelled_pipe", "dt_0.5", "no_observations",
                    "actions_7_wide", "mixed_envs", "format_version_99", "npy_renamed"]


@pytest.mark.parametrize("case", EVALUATE_DEMO_CASES)
def test_evaluate_refuses_a_bad_demo_file(case, demo_sets, tmp_path, capsys):
    out = tmp_path / "out"
    rc, err = _run(_evaluate, ["--demos", str(demo_sets[case]), "--out", str(out)], capsys)
    _assert_refused(rc, err, MESSAGES[case], out)
    if case not in ("npy_renamed", "dangling_link"):
        assert "z_bad.npz" in err  # the file is named


@pytest.mark.parametrize("case", TRAIN_DEMO_CASES)
def test_train_rlpd_refuses_a_bad_demo_file(case, demo_sets, tmp_path, capsys):
    out = tmp_path / "out"
    rc, err = _run(_train, ["--demos", str(demo_sets[case]), "--out", str(out)], capsys)
    _assert_refused(rc, err, MESSAGES[case], out)


def test_train_rlpd_refuses_pipe_demos_for_the_car(demo_sets, tmp_path, capsys):
    out = tmp_path / "out"
    rc, err = _run(_train, ["--demos", str(demo_sets["pipe_only"]), "--out", str(out)], capsys)
    _assert_refused(rc, err, "recorded in lopal/PipeTrace-v0, not in lopal/CarTrack-v0", out)


ARGUMENT_CASES = [
    (_evaluate, ["--track", "3", "--env-kwarg", "track=4"], "give the track once"),
    (_evaluate, ["--out", ""], "--out: expected a folder, got an empty path"),
    (_evaluate, ["--figure-demos", "99"], "--figure-demos 99: the run's training sets have"),
    (_evaluate, ["--param", "gmr.bogus=1"], "gmr has no parameter 'bogus'"),
    (_evaluate, ["--policy-param", "gmr.k_ds_translation=abc"],
     "gmr.k_ds_translation=abc: expected a number"),
    (_evaluate, ["--policy-param", "gmr.q=3"], "gmr has no parameter 'q'"),
    (_evaluate, ["--methods", "tlfsd", "--param", "tlfsd.bogus=1"],
     "tlfsd has no parameter 'bogus'"),
    (_evaluate, ["--env-kwarg", "track=-1"], "track must be an int seed >= 0"),
    (_evaluate, ["--env-kwarg", "track_width=1e6"], "track_width must be a finite number in (0, 100]"),
    (_evaluate, ["--param", "lp-gmr+i.l_th=3"], "--param lp-gmr+i: l_th must lie in [0, 1]"),
    (_evaluate, ["--policy-param", "lp-gmr.delta=-3"],
     "--policy-param lp-gmr: delta must be a non-negative integer, got -3"),
    (_teach, ["--param", "gmr.bogus=1"], "gmr has no parameter 'bogus'"),
    (_teach, ["--param", "lp-gmr+i.s_min=2"], "--param lp-gmr+i: s_min must lie in [0, 1]"),
    (_teach, ["--param", "nope.x=1"], "unknown method 'nope'"),
    (_teach, ["--out", ""], "--out: expected a folder, got an empty path"),
    (_teach, ["--initial-demo", str(CAR[0])], "recorded in lopal/CarTrack-v0, not in "
                                             "lopal/PipeTrace-v0"),
    (_train, ["--env-kwargs", '{"track": -1}'], "track must be an int seed >= 0"),
    (_export, ["--shipped", "lopal/CarTrack-v0", "lopal/car-default"],
     "expected (namespace/)name-v<version>"),
    (_export, ["--shipped", "lopal/CarTrack-v0", "lopal/car-default-v0", "--env-kwargs",
               '{"bogus": 1}'], "unexpected keyword argument 'bogus'"),
    (_export, ["--shipped", "lopal/CarTrack-v0", "lopal/car-default-v0", "--root",
               str(CAR[0])], "--root"),
]


@pytest.mark.parametrize("tool, argv, message", ARGUMENT_CASES,
                         ids=[f"{t.__name__[1:]} {' '.join(a)[-60:]}"
                              for t, a, _ in ARGUMENT_CASES])
def test_bad_argument_is_refused_before_any_unit(tool, argv, message, tmp_path, capsys):
    out = tmp_path / "out"
    if tool is _export:
        argv = argv if "--root" in argv else [*argv, "--root", str(out)]
    elif "--out" not in argv:
        argv = [*argv, "--out", str(out)]
    rc, err = _run(tool, argv, capsys)
    _assert_refused(rc, err, message, out)


def test_export_refuses_a_bad_demo_folder(demo_sets, tmp_path, capsys):
    out = tmp_path / "out"
    rc, err = _run(_export, [str(demo_sets["mixed_envs"]), "lopal/x-v0", "--root",
                             str(out)], capsys)
    _assert_refused(rc, err, "come from several envs", out)


# ------------------------------------------------------------------ faults

def _tiny_evaluate(out):
    return ["--methods", "gmr", "--sessions", "1", "--max-demos", "1", "--no-rollout",
            "--no-plots", "--no-progress", "--out", str(out)]


@pytest.mark.parametrize("fault, code, text", [
    ("fsync", errno.ENOSPC, "No space left on device"),
    ("mkstemp", errno.EROFS, "Read-only file system"),
])
def test_evaluate_disk_full_or_read_only_is_one_line(fault, code, text, tmp_path, capsys,
                                                     monkeypatch):
    import tempfile

    from lopal_envs.cli import evaluate

    out = tmp_path / "out"
    real_validate = evaluate._validate

    def validated_then_broken(args, parser):  # the fault strikes once the run writes
        result = real_validate(args, parser)

        def fail(*a, **k):
            raise OSError(code, os.strerror(code), str(out / "leaderboard.csv"))
        monkeypatch.setattr(os if fault == "fsync" else tempfile, fault, fail)
        return result

    monkeypatch.setattr(evaluate, "_validate", validated_then_broken)
    rc, err = _run(_evaluate, _tiny_evaluate(out), capsys)
    assert rc == 1 and "Traceback" not in err and len(err.splitlines()) == 1, err
    assert text in err and "lopal-evaluate: error:" in err
    assert not list(out.rglob("*.tmp")), "a temporary file was left behind"


def _tiny_rlpd(out, demos, *extra):
    return ["--env", "test_rlpd_envs:rlpd-test/Reach1D-v0", "--demos", str(demos),
            "--out", str(out), "--learning-starts", "20", "--checkpoint-every", "30",
            "--eval-every", "0", "--utd", "1", "--n-critics", "2", "--net-arch", "8",
            "--batch-size", "8", "--quiet", *extra]


@pytest.fixture(scope="module")
def rlpd_demos(tmp_path_factory):
    from test_rlpd_envs import record_demos

    import lopal

    folder = tmp_path_factory.mktemp("battery_rlpd_demos")
    lopal.save_demos(record_demos(2, seed=0), folder)
    return folder


def test_rlpd_disk_full_while_checkpointing_is_one_line_and_leaves_no_temporary(
        rlpd_demos, tmp_path, capsys, monkeypatch):
    from lopal_baselines.rlpd import checkpoint
    from lopal_baselines.rlpd.cli import main

    def full(*a, **k):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), "weights.pt")

    monkeypatch.setattr(checkpoint.th, "save", full)
    out = tmp_path / "run"
    rc = main(_tiny_rlpd(out, rlpd_demos, "--steps", "40"))
    err = capsys.readouterr().err
    assert rc == 1 and "Traceback" not in err and len(err.splitlines()) == 1, err
    assert "No space left on device" in err
    assert not list((out / "checkpoints").glob(".tmp_*"))


def test_rlpd_sigterm_is_one_line_and_keeps_the_last_checkpoint(rlpd_demos, tmp_path):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS),
                                                       os.environ.get("PYTHONPATH", "")])}
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "lopal_baselines.rlpd.cli",
                             *_tiny_rlpd(out, rlpd_demos, "--steps", "100000")],
                            env=env, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not (out / "checkpoints" / "latest").exists() and time.monotonic() < deadline:
        time.sleep(0.01)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert "interrupted" in err and "--resume" in err
    assert not list((out / "checkpoints").glob(".tmp_*"))


# ------------------------------------------------ Ctrl-C and SIGTERM, one table
def _subprocess_env() -> dict:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS),
                                                         os.environ.get("PYTHONPATH", "")])}


def _rows_so_far(out: Path) -> bool:
    from lopal_envs.experiments import leaderboard

    board = out / "leaderboard.csv"
    return board.exists() and len(leaderboard.read_rows(board)) > 0


def _laps_so_far(out: Path) -> bool:
    return out.is_dir() and any(out.glob("lap_*.npz"))


def _rows_intact(out: Path) -> None:
    from lopal_envs.experiments import leaderboard

    rows = leaderboard.read_rows(out / "leaderboard.csv")
    columns = set(rows[0])
    assert rows and all(set(r) == columns and r["method"] for r in rows), rows


def _laps_intact(out: Path) -> None:
    import lopal

    laps = sorted(out.glob("lap_*.npz"))
    assert laps and all(len(lopal.Demonstration.load(p)) > 0 for p in laps), laps


# (command, what shows the run is under way, what must be intact afterwards): each long
# enough to be interrupted mid-run; the evaluate units sleep (the fake method's delay)
INTERRUPT_CASES = {
    "lopal-evaluate": (["lopal_envs.cli.evaluate", "--plugin", "test_evaluate_fakes", "--env",
                        "lopal_test/Line-v0", "--demos", "{demos}", "--methods", "fake-mean",
                        "fake-raw", "--sessions", "20", "--param", "fake-mean.delay=0.3",
                        "--jobs", "1", "--no-plots", "--no-progress",
                        "--bootstrap-resamples", "20"],
                       _rows_so_far, _rows_intact),
    "lopal-teach": (["lopal_envs.cli.teach", "--modes", "gc", "lopal", "--participants", "P1",
                     "P2", "P3", "--trials", "3", "--max-steps", "100", "--param",
                     "lp-gmr+i.n_components=4", "--param", "lp-gmr+i.n_samples=50",
                     "--jobs", "1", "--no-plots", "--no-progress",
                     "--bootstrap-resamples", "20"],
                    _rows_so_far, _rows_intact),
    "lopal-collect": (["lopal_envs.cli.collect", "-n", "200", "--prefix", "lap",
                       "--driver", "mixed", "--no-progress"], _laps_so_far, _laps_intact),
}


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
@pytest.mark.parametrize("prog", list(INTERRUPT_CASES))
def test_an_interrupt_is_one_line_and_keeps_what_was_written(prog, sig, tmp_path):
    import test_evaluate_fakes as fakes

    import lopal

    command, under_way, intact = INTERRUPT_CASES[prog]
    if "{demos}" in command:
        lopal.save_demos(fakes.make_demos(4), tmp_path / "demos")
        command = [str(tmp_path / "demos") if c == "{demos}" else c for c in command]
    out = tmp_path / "out"
    # Ctrl-C in a terminal signals the whole process group (a backend's workers too). A
    # terminal's foreground job has SIGINT at its default; a suite started in the
    # background of a shell (`cmd &`) would pass it on ignored, and Python then never
    # raises KeyboardInterrupt: the child gets the default back.
    proc = subprocess.Popen([sys.executable, "-m", *command, "--out", str(out)],
                            env=_subprocess_env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 180
        while not under_way(out):
            assert proc.poll() is None, proc.communicate()[1]
            assert time.monotonic() < deadline, f"{prog} wrote nothing in 180 s"
            time.sleep(0.1)
        if sig == signal.SIGINT:
            os.killpg(proc.pid, sig)
        else:
            proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert err.startswith(f"{prog}: interrupted; "), err
    intact(out)
    assert not list(out.rglob("*.tmp")) and not list(out.rglob(".*.npz.*")), \
        "a temporary file was left behind"


# ------------------------------------------- disk full / read-only: collect, replay
@pytest.mark.parametrize("fault, code, text", [
    ("fsync", errno.ENOSPC, "No space left on device"),
    ("mkstemp", errno.EROFS, "Read-only file system"),
])
def test_collect_disk_full_or_read_only_is_one_line(fault, code, text, tmp_path, capsys,
                                                    monkeypatch):
    import tempfile

    from lopal_envs.cli.collect import main

    out = tmp_path / "out"
    target = out / "lap_000.npz"

    def fail(*a, **k):
        raise OSError(code, os.strerror(code), str(target))

    monkeypatch.setattr(os if fault == "fsync" else tempfile, fault, fail)
    rc, err = _run(main, ["-n", "1", "--prefix", "lap", "--max-steps", "50", "--no-progress",
                          "--out", str(out)], capsys)
    assert rc == 1 and "Traceback" not in err and len(err.splitlines()) == 1, err
    assert err.startswith(f"lopal-collect: error: {target}: {text}"), err
    assert not target.exists() and not list(out.rglob("*.tmp"))


def _ffmpeg_that_finds_the_disk_full(folder: Path) -> str:
    """A stand-in for ffmpeg that reads every frame, then fails as on a full disk."""
    script = folder / "ffmpeg"
    script.write_text("#!/bin/sh\ncat > /dev/null\n"
                      "echo 'Error writing trailer: No space left on device' >&2\nexit 1\n")
    script.chmod(0o755)
    return str(script)


@pytest.mark.parametrize("fault", ["disk full", "read-only"])
def test_replay_disk_full_or_read_only_is_one_line(fault, tmp_path, capsys, monkeypatch):
    pytest.importorskip("imageio_ffmpeg")
    import tempfile

    import imageio_ffmpeg

    from lopal_envs.cli.replay import main

    video = tmp_path / "lap.mp4"
    if fault == "disk full":
        fake = _ffmpeg_that_finds_the_disk_full(tmp_path)
        monkeypatch.setattr(imageio_ffmpeg, "get_ffmpeg_exe", lambda: fake)
    else:
        def read_only(*a, **k):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(video))
        monkeypatch.setattr(tempfile, "mkstemp", read_only)
    rc, err = _run(main, [str(CAR[0]), "--video", str(video), "--speed", "50"], capsys)
    assert rc == 1 and "Traceback" not in err and len(err.splitlines()) == 1, err
    assert err.startswith("lopal-replay: error: ") and str(video) in err, err
    assert ("No space left on device" if fault == "disk full" else "Read-only") in err, err
    assert not video.exists() and not list(tmp_path.glob(".lap.mp4.*"))
