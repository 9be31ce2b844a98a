"""lopal-train-rlpd --seeds: one exact single run per seed, resume, the summary over seeds."""

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch as th
from test_rlpd_envs import ENV_ID, built_once, record_demos

from lopal import save_demos
from lopal_baselines.rlpd.checkpoint import latest_checkpoint
from lopal_baselines.rlpd.cli import main
from lopal_baselines.rlpd.run import SCHEMA
from lopal_baselines.rlpd.seeds import summarize_seeds
from lopal_envs.experiments.leaderboard import read_rows
from lopal_envs.experiments.metrics import wall_columns

TESTS = Path(__file__).parent
CLI_ENV = f"test_rlpd_envs:{ENV_ID}"
STEPS = 200
SEEDS = ("3", "4")


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory, worker_id):
    return built_once(tmp_path_factory, worker_id, "seeds_demos",
                      lambda folder: save_demos(record_demos(4, seed=0), folder))


def seeds_args(demo_dir, out, *extra):
    return ["--env", CLI_ENV, "--demos", str(demo_dir), "--out", str(out),
            "--steps", str(STEPS), "--checkpoint-every", "100", "--eval-every", "200",
            "--utd", "2", "--learning-starts", "50", "--net-arch", "16", "16",
            "--batch-size", "32", "--n-critics", "4", "--quiet", *extra]


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(TESTS), env.get("PYTHONPATH", "")])
    env["OMP_NUM_THREADS"] = "1"
    return env


def _without_time(rows):
    return {SCHEMA.key(r): {k: v for k, v in r.items() if k not in wall_columns()}
            for r in rows}


def same_run(a: Path, b: Path, steps: int = STEPS) -> None:
    """Two run folders hold the same run of ``steps`` steps: logs, final buffer and policy."""
    for name in ("episodes.csv", "eval.csv"):
        assert (a / name).read_text() == (b / name).read_text(), name
    fa, fb = latest_checkpoint(a / "checkpoints"), latest_checkpoint(b / "checkpoints")
    assert fa.name == fb.name == f"step_{steps:09d}"
    with np.load(fa / "buffer.npz") as x, np.load(fb / "buffer.npz") as y:
        for name in x.files:
            np.testing.assert_array_equal(x[name], y[name], err_msg=name)
    pa = th.load(fa / "policy.pt", weights_only=False)["state_dict"]
    pb = th.load(fb / "policy.pt", weights_only=False)["state_dict"]
    assert pa.keys() == pb.keys()
    for key in pa:
        assert th.equal(pa[key], pb[key]), key


def _train_reference(demo_dir, root):
    assert main(seeds_args(demo_dir, root / "seeds", "--seeds", *SEEDS)) == 0
    for seed in SEEDS:
        assert main(seeds_args(demo_dir, root / "single" / f"seed_{seed}",
                               "--seed", seed)) == 0


@pytest.fixture(scope="module")
def reference(demo_dir, tmp_path_factory, worker_id):
    """``--seeds 3 4`` on the local backend, and the two single runs it must equal
    (trained once for all workers: the tests only read them)."""
    return built_once(tmp_path_factory, worker_id, "seeds_reference",
                      lambda folder: _train_reference(demo_dir, folder))


def test_each_seed_is_the_single_run_of_that_seed(reference):
    for seed in SEEDS:
        same_run(reference / "seeds" / f"seed_{seed}", reference / "single" / f"seed_{seed}")
    rows = read_rows(reference / "seeds" / "leaderboard.csv")
    assert sorted(r["seed"] for r in rows) == list(SEEDS)  # each seed once
    singles = [r for s in SEEDS
               for r in read_rows(reference / "single" / f"seed_{s}" / "leaderboard.csv")]
    assert _without_time(rows) == _without_time(singles)


def test_the_summary_is_over_the_seeds_rows(reference):
    rows = read_rows(reference / "seeds" / "leaderboard.csv")
    summary = {s["metric"]: s for s in read_rows(reference / "seeds" / "seeds_summary.csv")}
    assert set(summary) == {"episodes_to_penalty_free", "steps_to_penalty_free"}
    for metric, s in summary.items():
        assert s["seeds"] == "3 4"
        values = [float(r[metric]) for r in rows if not math.isnan(float(r[metric]))]
        assert int(s["n"]) == len(values)
        if values:
            assert float(s["mean"]) == pytest.approx(np.mean(values))
    png = (reference / "seeds" / "seeds.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


def test_summarize_seeds_by_hand():
    rows = [{"env": "e", "env_kwargs": "{}", "seed": s, "episodes_to_penalty_free": e,
             "steps_to_penalty_free": t}
            for s, e, t in [(0, "20", "61969"), (1, "32", "90368"), (2, "nan", "nan")]]
    by_metric = {s["metric"]: s for s in summarize_seeds(rows)}
    episodes, steps = by_metric["episodes_to_penalty_free"], by_metric["steps_to_penalty_free"]
    assert episodes["seeds"] == "0 1 2" and episodes["n"] == 2  # seed 2 never reached one
    assert episodes["mean"] == 26.0 and episodes["std"] == pytest.approx(math.sqrt(72))
    assert steps["mean"] == 76168.5
    assert steps["std"] == pytest.approx(abs(90368 - 61969) / math.sqrt(2))


def test_a_killed_seeds_run_resumes_every_unfinished_seed_exactly(reference, demo_dir,
                                                                  tmp_path):
    out = tmp_path / "seeds"
    cmd = [sys.executable, "-m", "lopal_baselines.rlpd.cli",
           *seeds_args(demo_dir, out, "--seeds", *SEEDS)]
    victim = subprocess.Popen(cmd, env=_env(), stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE)
    second = out / f"seed_{SEEDS[1]}" / "checkpoints" / "latest"
    deadline = time.monotonic() + 180
    while not second.exists():  # the first seed is done, the second half-way
        assert victim.poll() is None, victim.stderr.read().decode()
        assert time.monotonic() < deadline, "no checkpoint of the second seed in 180 s"
        time.sleep(0.01)
    os.kill(victim.pid, signal.SIGKILL)
    victim.wait()
    killed_at = latest_checkpoint(second.parent).name
    assert killed_at != f"step_{STEPS:09d}"
    assert [r["seed"] for r in read_rows(out / "leaderboard.csv")] == [SEEDS[0]]
    first_log = (out / f"seed_{SEEDS[0]}" / "train.log").read_text()
    # resumed in this process: a fresh process resumes exactly in test_rlpd_train
    assert main([*cmd[3:], "--resume"]) == 0
    # the finished seed was not run again; the other continued from its checkpoint
    assert (out / f"seed_{SEEDS[0]}" / "train.log").read_text() == first_log
    for seed in SEEDS:
        same_run(out / f"seed_{seed}", reference / "seeds" / f"seed_{seed}")
    rows = read_rows(out / "leaderboard.csv")
    assert sorted(r["seed"] for r in rows) == list(SEEDS)
    assert _without_time(rows) == _without_time(read_rows(reference / "seeds" /
                                                          "leaderboard.csv"))


@pytest.mark.parametrize("extra, message", [
    (["--seeds", "1", "1"], "--seeds repeats a seed: 1 1"),
    (["--seed", "1", "--seeds", "2"], "not allowed with argument"),
    (["--backend", "ray"], "--backend: only with --seeds"),
    (["--jobs", "2"], "--jobs: only with --seeds"),
    (["--seeds", "1", "--address", "auto"], "--address auto: only with --backend ray"),
    (["--seeds", "1", "--resume"], "holds no run of seeds 1"),
])
def test_seeds_errors_are_one_line_before_anything_is_written(demo_dir, tmp_path, capsys,
                                                              extra, message):
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exc:
        main(seeds_args(demo_dir, out, *extra))
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not out.exists()


def test_a_seed_folder_holding_a_run_needs_resume(reference, demo_dir, capsys):
    with pytest.raises(SystemExit):
        main(seeds_args(demo_dir, reference / "seeds", "--seeds", *SEEDS))
    assert "already holds a run; pass --resume" in capsys.readouterr().err
