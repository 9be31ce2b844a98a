"""A trained RLPD checkpoint is evaluated by `lopal-evaluate` like any other method."""

import csv
import math
import shutil

import pytest

pytest.importorskip("stable_baselines3")

import lopal_envs  # noqa: E402
from lopal_baselines.rlpd import cli  # noqa: E402
from lopal_envs.cli import evaluate  # noqa: E402


def test_rlpd_checkpoint_runs_through_the_evaluator(tmp_path):
    # one shipped lap: replaying all 15 in the training env is most of the run's time
    demos = tmp_path / "demos"
    demos.mkdir()
    shutil.copy(sorted((lopal_envs.DATA_DIR / "car_default").glob("*.npz"))[0], demos)
    run = tmp_path / "run"
    assert cli.main([
        "--env", "lopal/CarTrack-v0", "--demos", str(demos), "--steps", "120",
        "--learning-starts", "100", "--utd", "1", "--n-critics", "2", "--net-arch", "16", "16",
        "--batch-size", "32", "--eval-every", "0", "--checkpoint-every", "120",
        "--out", str(run), "--quiet",
    ]) == 0
    out = tmp_path / "eval"
    # --jobs 1: the one unit in this process, not in a spawned pool worker (a 1-core
    # machine's default anyway)
    assert evaluate.main([
        "--env", "lopal/CarTrack-v0", "--methods", "rlpd", "gmr",
        "--param", f"rlpd.checkpoint={run}", "--sessions", "1", "--max-demos", "1",
        "--rollout-max-steps", "50", "--no-plots", "--no-progress", "--jobs", "1",
        "--out", str(out),
    ]) == 0
    rows = {row["method"]: row for row in csv.DictReader(open(out / "leaderboard.csv"))}
    assert set(rows) == {"rlpd", "gmr"}
    # RLPD has no generated reference: open-loop metrics are empty, closed-loop ones are not
    assert math.isnan(float(rows["rlpd"]["ref_penalty_fraction"]))
    assert not math.isnan(float(rows["gmr"]["ref_penalty_fraction"]))
    for method in ("rlpd", "gmr"):
        assert int(float(rows[method]["rollout_steps"])) == 50
        assert 0.0 <= float(rows[method]["rollout_progress"]) <= 1.0
    assert str(run) in rows["rlpd"]["params"]
