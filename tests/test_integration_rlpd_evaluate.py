"""A trained RLPD checkpoint is evaluated by `lopal-evaluate` like any other method."""

import csv
import math

import pytest

pytest.importorskip("stable_baselines3")

from lopal_baselines.rlpd import cli  # noqa: E402
from lopal_envs.cli import evaluate  # noqa: E402


def test_rlpd_checkpoint_runs_through_the_evaluator(tmp_path):
    run = tmp_path / "run"
    assert cli.main([
        "--env", "lopal/CarTrack-v0", "--steps", "120", "--learning-starts", "100",
        "--utd", "1", "--n-critics", "2", "--net-arch", "16", "16", "--batch-size", "32",
        "--eval-every", "0", "--checkpoint-every", "120", "--out", str(run), "--quiet",
    ]) == 0
    out = tmp_path / "eval"
    assert evaluate.main([
        "--env", "lopal/CarTrack-v0", "--methods", "rlpd", "gmr",
        "--param", f"rlpd.checkpoint={run}", "--sessions", "1", "--max-demos", "1",
        "--rollout-max-steps", "50", "--no-plots", "--no-progress", "--out", str(out),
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
