"""The incremental protocol and the lopal-evaluate CLI, on the fake line env and methods."""

import math
import os
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import test_evaluate_fakes as fakes

import lopal
from lopal_envs.experiments import leaderboard
from lopal_envs.experiments.lfd import (
    KEY_COLUMNS,
    SCHEMA,
    TWIST,
    EvaluationConfig,
    LfDStudy,
    evaluate_unit,
    lfd_envs,
    rollout_seed,
    run_protocol,
    session_order,
)
from lopal_envs.experiments.metrics import METRICS, demo_set_metrics, penalty_metrics
from lopal_envs.fingerprint import platform_summary
from lopal_envs.rollout import rollout, twist_controller

TESTS = Path(__file__).parent
PLUGIN = "test_evaluate_fakes"


def _config(**kw):
    base = dict(env_id=fakes.ENV_ID, methods=("fake-mean", "fake-raw"), sessions=2,
                max_demos=3, ref_points=60, plugins=(PLUGIN,))
    base.update(kw)
    return EvaluationConfig(**base)


def _comparable(rows):
    """Rows keyed by their key, without the columns that legitimately differ between runs."""
    drop = {m.name for m in METRICS.values() if m.timing} | {"timestamp"}
    return {leaderboard.row_key(r, KEY_COLUMNS): {k: v for k, v in r.items() if k not in drop}
            for r in rows}


@pytest.fixture(scope="module")
def demos():
    return fakes.make_demos(4)


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory, demos):
    folder = tmp_path_factory.mktemp("demos")
    lopal.save_demos(demos, folder)
    return folder


def test_session_orders_are_seeded_permutations():
    a = session_order(15, 0, 3)
    np.testing.assert_array_equal(a, session_order(15, 0, 3))
    assert sorted(a) == list(range(15))
    assert not np.array_equal(a, session_order(15, 0, 4))
    assert not np.array_equal(a, session_order(15, 1, 3))
    assert rollout_seed(0, 1, 2) == rollout_seed(0, 1, 2) != rollout_seed(0, 1, 3)


def test_tiny_protocol_rows_match_direct_calls(tmp_path, demos):
    config = _config()
    path = tmp_path / "leaderboard.csv"
    failures = run_protocol(config, demos, path, progress=False)
    assert failures == []
    header = path.read_text().splitlines()[0].split(",")
    assert header == SCHEMA.columns
    rows = leaderboard.read_rows(path)
    assert len(rows) == 2 * 3 * 2
    assert {(r["session"], r["n_demos"], r["method"]) for r in rows} == {
        (str(s), str(n), m) for s in range(2) for n in (1, 2, 3) for m in config.methods}
    env_raw = gym.make(fakes.ENV_ID)
    env_vel = gym.make(fakes.ENV_ID, action_mode="velocity")
    for row in rows:
        session, n = int(row["session"]), int(row["n_demos"])
        order = session_order(len(demos), 0, session)[:n]
        assert row["demo_order"] == " ".join(map(str, order))
        subset = [demos[i] for i in order]
        for stat, value in demo_set_metrics(subset).items():
            assert float(row[f"demo_penalty_{stat}"]) == value
        model = lopal.fit(subset, row["method"])
        seed = rollout_seed(0, session, n)
        assert int(row["rollout_seed"]) == seed
        if hasattr(model, "reference"):
            ref = model.reference(60)
            m = penalty_metrics(ref.poses, env_vel.unwrapped.pose_penalties(ref.poses))
            assert float(row["ref_penalty_count"]) == m["count"]
            assert float(row["ref_penalty_path_fraction"]) == m["path_fraction"]
            assert float(row["ref_path_length"]) == m["path_length"]
            assert int(row["ref_points"]) == 60
        else:  # capability-based: no reference, no open-loop metrics
            assert math.isnan(float(row["ref_penalty_count"]))
        policy = model.policy()
        env = env_vel if policy.action_mode == "twist" else env_raw
        episode = rollout(env, twist_controller(env, policy), seed=seed)
        assert int(row["rollout_steps"]) == len(episode)
        assert float(row["rollout_penalty_count"]) == episode.penalties.sum()
        assert row["rollout_completed"] == ("1" if episode.terminated else "0")
        if episode.terminated:
            assert float(row["rollout_lap_time"]) == pytest.approx(len(episode) * fakes.LineEnv.dt)
            assert float(row["rollout_progress"]) == 1.0
        assert row["lopal_version"] == lopal.__version__
        assert row["platform"] == platform_summary()  # the numerical platform of the row
        assert float(row["fit_time_s"]) >= 0.0
    # the training sets grow: each n_demos extends the previous order of its session
    for s in range(2):
        orders = [next(r["demo_order"] for r in rows if r["session"] == str(s)
                       and r["n_demos"] == str(n)) for n in (1, 2, 3)]
        assert orders[1].startswith(orders[0]) and orders[2].startswith(orders[1])


def test_an_unfinished_episode_is_not_completed(demos):
    config = _config(methods=("fake-mean",), rollout_max_steps=5, sessions=1, max_demos=1)
    rows, failures = evaluate_unit(LfDStudy(config, demos), 0, 1)
    assert failures == []
    assert rows[0]["rollout_steps"] == 5 and rows[0]["rollout_completed"] is False
    assert math.isnan(rows[0]["rollout_lap_time"]) and rows[0]["rollout_progress"] < 1.0


def test_envs_without_action_mode_serve_twist_policies_with_their_one_mode(demos):
    envs = lfd_envs(fakes.SINGLE_MODE_ENV_ID, {})
    assert envs.get(TWIST) is envs.get()
    envs.close()
    two = lfd_envs(fakes.ENV_ID, {})
    assert two.get(TWIST).unwrapped.action_mode == "velocity"
    assert two.get().unwrapped.action_mode == "raw"
    with pytest.raises(KeyError, match="'velocity'"):
        two.get("velocity")
    two.close()
    config = _config(env_id=fakes.SINGLE_MODE_ENV_ID, sessions=1, max_demos=1)
    rows, failures = evaluate_unit(LfDStudy(config, demos), 0, 1)
    assert failures == [] and [r["rollout_completed"] for r in rows] == [True, True]


def test_method_params_reach_fit_and_enter_the_key(tmp_path, demos):
    config = _config(methods=("fake-mean",), method_params={"fake-mean": {"offset": 0.5}},
                     sessions=1, max_demos=1)
    rows, _ = evaluate_unit(LfDStudy(config, demos), 0, 1)
    # offset 0.5 puts the whole reference outside the band
    assert rows[0]["ref_penalty_fraction"] == 1.0
    assert '"offset":0.5' in rows[0]["params"]
    plain = _config(methods=("fake-mean",), sessions=1, max_demos=1)
    keys = [u.keys for u in LfDStudy(config, demos).plan()]
    assert keys != [u.keys for u in LfDStudy(plain, demos).plan()]


def test_failures_are_reported_not_written_and_retried(tmp_path, demos):
    config = _config(methods=("fake-mean", "fake-broken"))
    path = tmp_path / "leaderboard.csv"
    failures = run_protocol(config, demos, path, progress=False)
    assert {(f.unit, f.part) for f in failures} == {
        ("session 0, n_demos 2", "method 'fake-broken'"),
        ("session 1, n_demos 2", "method 'fake-broken'")}
    assert "broken on purpose" in str(failures[0])
    log = (tmp_path / "failures.log").read_text()
    assert log.count("RuntimeError: broken on purpose") == 4  # message + traceback, x2
    assert "Traceback (most recent call last)" in log
    assert len(leaderboard.read_rows(path)) == 2 * 3 * 2 - 2
    seen = []
    again = run_protocol(config, demos, path, progress=False,
                         on_unit=lambda unit, result: seen.append((*unit.spec,
                                                                    len(result.rows))))
    assert len(again) == 2 and sorted(seen) == [(0, 2, 0), (1, 2, 0)]  # only those retried
    assert len(leaderboard.read_rows(path)) == 10


def test_resume_runs_only_missing_units(tmp_path, demos):
    path = tmp_path / "leaderboard.csv"
    run_protocol(_config(max_demos=2), demos, path, progress=False)
    first = leaderboard.read_rows(path)
    seen = []
    run_protocol(_config(max_demos=3), demos, path, progress=False,
                 on_unit=lambda unit, result: seen.append(unit.spec))
    assert sorted(seen) == [(0, 3), (1, 3)]
    rows = leaderboard.read_rows(path)
    assert rows[:len(first)] == first and len(rows) == 12
    assert len({leaderboard.row_key(r, KEY_COLUMNS) for r in rows}) == 12


def test_jobs_2_equals_jobs_1(tmp_path, demos):
    one, two = tmp_path / "one.csv", tmp_path / "two.csv"
    config = _config(sessions=3)
    run_protocol(config, demos, one, jobs=1, progress=False)
    run_protocol(config, demos, two, jobs=2, progress=False)
    assert _comparable(leaderboard.read_rows(one)) == _comparable(leaderboard.read_rows(two))


def test_config_rejects_nonsense():
    with pytest.raises(ValueError, match="sessions"):
        _config(sessions=0)
    with pytest.raises(ValueError, match="repeated"):
        _config(methods=("fake-mean", "fake-mean"))
    with pytest.raises(ValueError, match="seed must be an integer >= 0"):
        _config(seed=-1)
    with pytest.raises(ValueError, match="ref_points"):
        _config(ref_points=1)
    with pytest.raises(ValueError, match="no demonstrations"):
        run_protocol(_config(), [], "unused.csv", progress=False)


# ------------------------------------------------------------------------------- CLI
def _cli(argv):
    from lopal_envs.cli.evaluate import main

    return main(argv)


def test_help_documents_every_option(capsys):
    from lopal_envs.cli.evaluate import build_parser

    with pytest.raises(SystemExit) as exit_info:
        _cli(["--help"])
    assert exit_info.value.code == 0
    text = capsys.readouterr().out
    for action in build_parser()._actions:
        assert action.help, f"option {action.option_strings} has no help"
        for option in action.option_strings:
            assert option in text


def test_cli_end_to_end(tmp_path, demo_dir, capsys):
    out = tmp_path / "out"
    code = _cli(["--plugin", PLUGIN, "--env", fakes.ENV_ID, "--demos", str(demo_dir),
                 "--methods", "fake-mean", "fake-raw", "--sessions", "3", "--max-demos", "2",
                 "--param", "fake-mean.offset=0.02", "--policy-param", "fake-mean.speed=0.3",
                 "--bootstrap-resamples", "200", "--no-progress", "--out", str(out)])
    assert code == 0
    printed = capsys.readouterr().out
    assert "mean ref_penalty_path_fraction" in printed
    rows = leaderboard.read_rows(out / "leaderboard.csv")
    assert len(rows) == 3 * 2 * 2
    assert {r["demos"] for r in rows} == {str(demo_dir)}
    mean = next(r for r in rows if r["method"] == "fake-mean")
    assert '"offset":0.02' in mean["params"] and '"speed":0.3' in mean["params"]
    stats_rows = leaderboard.read_rows(out / "statistics.csv")
    # the raw fake has no reference: only the rollout metric compares the two
    assert {r["metric"] for r in stats_rows} == {"rollout_penalty_path_fraction"}
    assert {r["n_demos"] for r in stats_rows} == {"1", "2"}
    summary = leaderboard.read_rows(out / "summary.csv")
    steps = next(s for s in summary if s["method"] == "fake-mean" and s["n_demos"] == "1"
                 and s["metric"] == "rollout_steps")
    values = [float(r["rollout_steps"]) for r in rows
              if r["method"] == "fake-mean" and r["n_demos"] == "1"]
    assert float(steps["mean"]) == pytest.approx(np.mean(values)) and steps["n"] == "3"
    for name in ("ref_penalty_path_fraction_vs_demos.png",
                 "rollout_penalty_path_fraction_vs_demos.png", "track_session0_n2.png"):
        assert (out / name).stat().st_size > 10_000
    # a re-run computes nothing and leaves the leaderboard as it was
    before = (out / "leaderboard.csv").read_bytes()
    assert _cli(["--plugin", PLUGIN, "--env", fakes.ENV_ID, "--demos", str(demo_dir),
                 "--methods", "fake-mean", "fake-raw", "--sessions", "3", "--max-demos", "2",
                 "--param", "fake-mean.offset=0.02", "--policy-param", "fake-mean.speed=0.3",
                 "--no-plots", "--no-progress", "--out", str(out)]) == 0
    assert (out / "leaderboard.csv").read_bytes() == before


def test_cli_returns_1_when_a_method_fails(tmp_path, demo_dir, capsys):
    code = _cli(["--plugin", PLUGIN, "--env", fakes.ENV_ID, "--demos", str(demo_dir),
                 "--methods", "fake-broken", "--sessions", "1", "--no-plots", "--no-progress",
                 "--bootstrap-resamples", "100", "--out", str(tmp_path)])
    assert code == 1
    err = capsys.readouterr().err
    assert "method 'fake-broken' failed in session 0, n_demos 2" in err
    assert "failures.log" in err and (tmp_path / "failures.log").exists()


@pytest.mark.parametrize("argv, message", [
    (["--methods", "no-such-method"], "unknown method(s) no-such-method; available: "),
    (["--param", "fake-mean-offset=1"], "METHOD.PARAM=VALUE"),
    (["--param", "gmr.k=1", "--methods", "fake-mean"], "'gmr' is not among --methods"),
    (["--sessions", "0"], "positive integer"),
    (["--env", "lopal/Nope-v0"], "unknown env id 'lopal/Nope-v0'"),
    (["--plugin", "no_such_plugin_module"], "cannot import plugin module"),
    (["--stat-metrics", "bogus"], "not leaderboard columns: bogus"),
])
def test_cli_errors_are_clear(argv, message, demo_dir, tmp_path, capsys):
    base = ["--plugin", PLUGIN, "--env", fakes.ENV_ID, "--demos", str(demo_dir),
            "--out", str(tmp_path)]
    with pytest.raises(SystemExit) as exit_info:
        _cli(base + argv)
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err


def test_cli_names_the_bad_demo_file(tmp_path, demo_dir, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(SystemExit):
        _cli(["--plugin", PLUGIN, "--env", fakes.ENV_ID, "--demos", str(empty)])
    assert "holds no .npz" in capsys.readouterr().err
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "demo_000.npz").write_bytes((demo_dir / "demo_000.npz").read_bytes())
    (broken / "demo_001.npz").write_bytes(b"not a zip archive")
    with pytest.raises(SystemExit):
        _cli(["--plugin", PLUGIN, "--env", fakes.ENV_ID, "--demos", str(broken)])
    assert "demo_001.npz" in capsys.readouterr().err


def test_cli_warns_when_demos_were_recorded_on_another_track(tmp_path, demos, capsys):
    folder = tmp_path / "tracked"
    lopal.save_demos([lopal.Demonstration(poses=d.poses, penalties=d.penalties,
                                          meta={"track": 7}) for d in demos[:2]], folder)
    argv = ["--plugin", PLUGIN, "--env", fakes.ENV_ID, "--demos", str(folder), "--methods",
            "fake-mean", "--sessions",
            "1", "--max-demos", "1", "--no-plots", "--no-progress", "--bootstrap-resamples",
            "50", "--jobs", "1", "--out", str(tmp_path / "out")]
    assert _cli(argv + ["--track", "3"]) == 0
    err = capsys.readouterr().err
    assert "recorded on another task than the env's (track 7, the env's 3)" in err, err
    assert len(err.splitlines()) == 1 and err.startswith("warning: "), err
    assert _cli(argv + ["--track", "7"]) == 0
    assert "another task" not in capsys.readouterr().err
    # no --track: the env's default track (0) is not theirs either
    assert _cli(argv) == 0
    assert "(track 7, the env's 0)" in capsys.readouterr().err
    rows = leaderboard.read_rows(tmp_path / "out" / "leaderboard.csv")
    assert sorted(r["env_kwargs"] for r in rows) == ['{"track":3}', '{"track":7}', '{}']


def test_task_differences_read_the_recorded_task_of_both_envs():
    import lopal_envs
    from lopal_envs.demo_checks import task_differences

    car = lopal_envs.default_demos("lopal/CarTrack-v0")  # recorded on track 7
    assert task_differences(car, "lopal/CarTrack-v0") == []
    assert task_differences(car, "lopal/CarTrack-v0", {"track": 3}) == ["track 7, the env's 3"]
    wider = [lopal.Demonstration(poses=d.poses, penalties=d.penalties,
                                 meta={**d.meta, "env_kwargs": {"track_width": 14.0}})
             for d in car[:2]]
    assert task_differences(wider, "lopal/CarTrack-v0") == ["track_width 14.0, the env's 10.0"]
    pipe = lopal_envs.default_demos("lopal/PipeTrace-v0")  # pipe 0, with user P1
    assert task_differences(pipe, "lopal/PipeTrace-v0") == []  # the user is no task kwarg
    assert task_differences(pipe, "lopal/PipeTrace-v0", {"pipe": 4}) == ["pipe 0, the env's 4"]


def test_list_methods(capsys):
    assert _cli(["--plugin", PLUGIN, "--list-methods"]) == 0
    listed = capsys.readouterr().out.split()
    assert {"fake-mean", "fake-raw", "gmr", "lp-gmr+i"} <= set(listed)


def test_param_values_parse_as_json_scalars():
    from lopal_envs.cli.evaluate import build_parser

    args = build_parser().parse_args([
        "--param", "lp-gmr+i.l_th=0.7", "--param", "rlpd.checkpoint=runs/x/model.zip",
        "--param", "gmr.n_components=8", "--param", "gmr.flag=true", "--track", "3"])
    assert args.param == [("lp-gmr+i", "l_th", 0.7), ("rlpd", "checkpoint", "runs/x/model.zip"),
                          ("gmr", "n_components", 8), ("gmr", "flag", True)]
    assert args.track == 3


def test_killed_run_resumes_without_lost_or_duplicate_rows(tmp_path, demo_dir, demos):
    options = ["--plugin", PLUGIN, "--env", fakes.ENV_ID, "--demos", str(demo_dir),
               "--methods", "fake-mean", "--sessions", "3", "--param", "fake-mean.delay=0.1",
               "--no-plots", "--no-progress", "--bootstrap-resamples", "100"]
    env = {**os.environ,
           "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}
    out = tmp_path / "killed"
    board = out / "leaderboard.csv"
    proc = subprocess.Popen([sys.executable, "-m", "lopal_envs.cli.evaluate", *options,
                             "--out", str(out)], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    config = _config(methods=("fake-mean",), sessions=3, max_demos=None, ref_points=1000,
                     method_params={"fake-mean": {"delay": 0.1}}, demos_label=str(demo_dir))
    # the uninterrupted run to compare with, computed (its fits asleep) in a thread while
    # the killed one starts
    clean = tmp_path / "clean.csv"
    pool = ThreadPoolExecutor(1)
    reference = pool.submit(run_protocol, config, demos, clean, progress=False)
    pool.shutdown(wait=False)
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        if board.exists() and len(leaderboard.read_rows(board)) >= 3:
            break
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(10)
    partial = len(leaderboard.read_rows(board))
    assert 3 <= partial < 12, "the run was not killed mid-way"
    seen = []
    run_protocol(config, demos, board, progress=False,
                 on_unit=lambda unit, result: seen.append(unit.spec))
    assert len(seen) == 12 - partial  # only the lost units were computed again
    rows = leaderboard.read_rows(board)
    keys = [leaderboard.row_key(r, KEY_COLUMNS) for r in rows]
    assert len(keys) == len(set(keys)) == 12
    reference.result(timeout=120)
    assert _comparable(rows) == _comparable(leaderboard.read_rows(clean))


def test_a_release_that_changes_defaults_keys_its_rows_apart(monkeypatch):
    import lopal
    from lopal_envs.experiments.lfd import EvaluationConfig
    from lopal_envs.experiments.teaching.config import TeachingConfig

    lfd, teaching = EvaluationConfig(), TeachingConfig()
    before = (lfd.key("gmr", 1, 0, "set"), teaching.key("lopal", "P1", 1, "d", "set"))
    assert f'"lopal":"{lopal.__version__}"' in before[0]["settings"]
    monkeypatch.setattr(lopal, "__version__", "99.0.0")
    after = (lfd.key("gmr", 1, 0, "set"), teaching.key("lopal", "P1", 1, "d", "set"))
    assert after[0]["settings"] != before[0]["settings"]
    assert after[1]["params"] != before[1]["params"]
    assert {k: v for k, v in after[0].items() if k != "settings"} == \
        {k: v for k, v in before[0].items() if k != "settings"}


def test_video_options_are_no_part_of_the_key():
    from lopal_envs.experiments.lfd import VideoOptions

    plain = _config()
    filmed = _config(videos=VideoOptions(units=2, fps=5.0, speed=2.0, detail="full"))
    assert filmed.key("fake-mean", 1, 0, "set") == plain.key("fake-mean", 1, 0, "set")
    # the key of the default config, as the leaderboards on disk hold it
    assert EvaluationConfig().key("gmr", 2, 1, "set") == {
        "env": "lopal/CarTrack-v0", "env_kwargs": "{}", "demos": "default",
        "demo_set": "set", "method": "gmr", "params": '{"fit":{},"policy":{}}',
        "settings": '{"dataset_size":null,"lopal":"' + lopal.__version__
                    + '","ref_points":1000,"rollout":true,"rollout_max_steps":null}',
        "n_demos": 2, "session": 1, "seed": 0}


@pytest.mark.parametrize("kwargs, message", [
    ({"units": -1}, "videos must be an integer >= 0"),
    ({"fps": 0.0}, "video_fps must be a positive number"),
    ({"speed": float("nan")}, "video_speed must be a positive number"),
    ({"detail": "best"}, "video_detail must be one of"),
])
def test_bad_video_options_name_the_option(kwargs, message):
    from lopal_envs.experiments.lfd import VideoOptions

    with pytest.raises(ValueError, match=message):
        VideoOptions(**kwargs)


def test_videos_need_the_closed_loop_episode():
    from lopal_envs.experiments.lfd import VideoOptions

    with pytest.raises(ValueError, match="they need rollout=True"):
        _config(rollout=False, videos=VideoOptions(units=1))
    with pytest.raises(TypeError, match="VideoOptions"):
        _config(videos=1)
