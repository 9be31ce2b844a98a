"""lopal-evaluate on the real car env, methods and shipped demos (small), and the paper script."""

import pytest

import lopal_envs
from lopal_envs.experiments import leaderboard

ENV = "lopal/CarTrack-v0"
pytestmark = pytest.mark.skipif(
    not any(lopal_envs.default_demos_dir(ENV).glob("*.npz")), reason="car demos not shipped")


def test_reproduce_script_on_two_sessions(tmp_path, capsys, script):
    out = tmp_path / "paper"
    code = script("reproduce_car_figure").main(
        ["--sessions", "2", "--jobs", "1", "--out", str(out), "--", "--max-demos", "2",
         "--no-progress", "--bootstrap-resamples", "100", "--ref-points", "300"])
    assert code == 0
    printed = capsys.readouterr().out
    assert "P-GMR and LP-GMR vs GMR; paper: p < 0.001" in printed
    assert "LP-GMR+I vs P-GMR and LP-GMR, 1-2 demos" in printed
    rows = leaderboard.read_rows(out / "leaderboard.csv")
    assert {r["method"] for r in rows} == {"gmr", "p-gmr", "lp-gmr", "lp-gmr+i"}
    assert len(rows) == 2 * 2 * 4
    for r in rows:
        fraction = float(r["ref_penalty_path_fraction"])
        assert 0.0 <= fraction <= 1.0 and int(r["ref_points"]) == 300
        assert r["rollout_steps"] == "nan"  # the paper's figure is open loop
        # a training set of one demo has that demo's own penalties as mean and min
        if r["n_demos"] == "1":
            assert r["demo_penalty_path_fraction_mean"] == r["demo_penalty_path_fraction_min"]
    stats_rows = leaderboard.read_rows(out / "statistics.csv")
    assert len(stats_rows) == 2 * 6  # n_demos 1, 2 x the 6 method pairs
    assert (out / "track_session0_n2.png").exists()


def test_videos_are_one_flag_away_and_change_no_row(tmp_path):
    import imageio.v3 as iio

    from lopal_envs.cli.evaluate import main

    argv = ["--methods", "gmr", "lp-gmr+i", "--sessions", "1", "--max-demos", "2",
            "--rollout-max-steps", "150", "--no-plots", "--no-progress",
            "--bootstrap-resamples", "20"]
    plain, filmed = tmp_path / "plain", tmp_path / "filmed"
    # the first films come from pool workers (sent back as bytes); the other runs compute
    # in this process: spawning a pool takes seconds
    assert main(argv + ["--out", str(plain), "--jobs", "1"]) == 0
    assert main(argv + ["--out", str(filmed), "--videos", "1", "--jobs", "2"]) == 0
    wall = {"fit_time_s", "reference_time_s", "rollout_time_s", "timestamp"}

    def rows(folder):  # in key order: two workers finish the units in either order
        return sorted(({k: v for k, v in r.items() if k not in wall}
                       for r in leaderboard.read_rows(folder / "leaderboard.csv")),
                      key=lambda r: (r["method"], r["session"], r["n_demos"]))

    assert rows(plain) == rows(filmed)  # filming changes no episode
    videos = sorted(p.name for p in (filmed / "videos").glob("*.mp4"))
    assert videos == ["gmr_session0_n1.mp4", "lp-gmr+i_session0_n1.mp4"]
    frames = iio.imread(filmed / "videos" / "gmr_session0_n1.mp4")
    assert frames.shape[0] >= 2 and frames.std() > 10  # a moving, non-blank picture
    # on a finished run: one more unit's videos, no row recomputed into the file
    before = (filmed / "leaderboard.csv").read_bytes()
    (filmed / "videos" / "gmr_session0_n1.mp4").unlink()
    assert main(argv + ["--out", str(filmed), "--videos", "2", "--jobs", "1"]) == 0
    assert (filmed / "leaderboard.csv").read_bytes() == before
    assert sorted(p.name for p in (filmed / "videos").glob("*.mp4")) == [
        "gmr_session0_n1.mp4", "gmr_session0_n2.mp4", "lp-gmr+i_session0_n1.mp4",
        "lp-gmr+i_session0_n2.mp4"]


def test_the_paper_preset_is_one_flag_away_and_keyed_apart(tmp_path):
    import json

    import lopal
    from lopal_envs.cli.evaluate import main

    argv = ["--methods", "gmr", "lp-gmr+i", "--sessions", "1", "--max-demos", "1",
            "--no-rollout", "--no-plots", "--no-progress", "--bootstrap-resamples", "20",
            "--jobs", "1", "--out", str(tmp_path)]
    assert main(argv) == 0 and main(argv + ["--preset", "paper"]) == 0
    rows = leaderboard.read_rows(tmp_path / "leaderboard.csv")
    presets = sorted(json.loads(r["params"])["fit"].get("preset", "default") for r in rows)
    assert presets == ["default", "default", "paper", "paper"]
    paper = next(r for r in rows if r["method"] == "lp-gmr+i" and "paper" in r["params"])
    demo = lopal_envs.default_demos(ENV)[int(paper["demo_order"])]
    model = lopal.fit([demo], "lp-gmr+i", preset="paper")
    ref = model.reference(1000)
    env_penalties = __import__("gymnasium").make(ENV).unwrapped.pose_penalties(ref.poses)
    from lopal_envs.experiments.metrics import path_penalty_fraction
    assert float(paper["ref_penalty_path_fraction"]) == path_penalty_fraction(ref.poses,
                                                                              env_penalties)
