"""lopal-evaluate on the real car env, methods and shipped demos (small), and the paper script."""

import importlib.util
from pathlib import Path

import pytest

import lopal_envs
from lopal_envs.experiments import leaderboard

ENV = "lopal/CarTrack-v0"
SCRIPT = Path(__file__).parents[1] / "scripts" / "reproduce_car_figure.py"
pytestmark = pytest.mark.skipif(
    not any(lopal_envs.default_demos_dir(ENV).glob("*.npz")), reason="car demos not shipped")


def _script():
    spec = importlib.util.spec_from_file_location("reproduce_car_figure", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_reproduce_script_on_two_sessions(tmp_path, capsys):
    out = tmp_path / "paper"
    code = _script().main(["--sessions", "2", "--jobs", "1", "--out", str(out), "--",
                           "--max-demos", "2", "--no-progress", "--bootstrap-resamples", "100",
                           "--ref-points", "300"])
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
