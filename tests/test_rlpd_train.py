"""lopal-train-rlpd: learning, exact resume after SIGKILL, leaderboard, registry method."""

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from test_rlpd_envs import ENV_ID, built_once, record_demos

import lopal
import lopal_envs
from lopal import save_demos
from lopal_baselines.rlpd.checkpoint import CheckpointError, latest_checkpoint, read_checkpoint
from lopal_baselines.rlpd.cli import build_parser, main
from lopal_baselines.rlpd.policies import load_policy
from lopal_baselines.rlpd.run import demo_buffer_kwargs, evaluate
from lopal_baselines.rlpd.sac import RLPD
from lopal_envs.experiments.leaderboard import read_rows

TESTS = Path(__file__).parent
CLI_ENV = f"test_rlpd_envs:{ENV_ID}"
STEPS = 300
SEED = 6  # its first penalty-free episode ends mid-run (step 180 here): see the stop test


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory, worker_id):
    return built_once(tmp_path_factory, worker_id, "rlpd_demos",
                      lambda folder: save_demos(record_demos(4, seed=0), folder))


def _cli(demo_dir, out, *extra, seed=SEED):
    return [sys.executable, "-m", "lopal_baselines.rlpd.cli", "--env", CLI_ENV,
            "--demos", str(demo_dir), "--out", str(out), "--steps", str(STEPS),
            "--checkpoint-every", "100", "--eval-every", "150", "--eval-episodes", "2",
            "--utd", "2", "--learning-starts", "50", "--net-arch", "16", "16",
            "--batch-size", "32", "--n-critics", "4", "--seed", str(seed), "--quiet", *extra]


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(TESTS), env.get("PYTHONPATH", "")])
    env["OMP_NUM_THREADS"] = "1"
    return env


def _kill_at_first_checkpoint_and_resume(victim, demo_dir, killed):
    deadline = time.monotonic() + 120
    while not (killed / "checkpoints" / "latest").exists():
        assert victim.poll() is None, victim.stderr.read().decode()
        assert time.monotonic() < deadline, "no checkpoint within 120 s"
        time.sleep(0.01)
    os.kill(victim.pid, signal.SIGKILL)
    victim.wait()
    killed_at = int(latest_checkpoint(killed / "checkpoints").name.split("_")[1])
    resumed = subprocess.run(_cli(demo_dir, killed, "--resume"), env=_env(),
                             capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    return killed_at, resumed


def _train_runs(demo_dir, root):
    full, killed = root / "full", root / "killed"
    victim = subprocess.Popen(_cli(demo_dir, killed), env=_env(), stderr=subprocess.PIPE)
    # a thread kills and resumes the victim while the reference trains in this process
    with ThreadPoolExecutor(1) as pool:
        victim_side = pool.submit(_kill_at_first_checkpoint_and_resume, victim, demo_dir,
                                  killed)
        assert main(_cli(demo_dir, full)[3:]) == 0
        killed_at, _ = victim_side.result()
    (root / "killed_at").write_text(str(killed_at))


@pytest.fixture(scope="module")
def runs(demo_dir, tmp_path_factory, worker_id):
    """One uninterrupted run and one killed with SIGKILL after a checkpoint, then resumed
    in a fresh process (trained once for all workers: the tests only read them)."""
    root = built_once(tmp_path_factory, worker_id, "rlpd_runs",
                      lambda folder: _train_runs(demo_dir, folder))
    return {"full": root / "full", "killed": root / "killed",
            "killed_at": int((root / "killed_at").read_text())}


def test_killed_run_resumes_exactly_where_its_checkpoint_left_it(runs):
    assert 100 <= runs["killed_at"] < STEPS  # killed mid-run, after its first checkpoint
    final_full = latest_checkpoint(runs["full"] / "checkpoints")
    final_killed = latest_checkpoint(runs["killed"] / "checkpoints")
    assert final_full.name == final_killed.name == f"step_{STEPS:09d}"
    with np.load(final_full / "buffer.npz") as a, np.load(final_killed / "buffer.npz") as b:
        assert int(a["pos"]) == int(b["pos"]) == STEPS  # no transition lost or repeated
        for name in a.files:
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    pa = th.load(final_full / "policy.pt", weights_only=False)["state_dict"]
    pb = th.load(final_killed / "policy.pt", weights_only=False)["state_dict"]
    assert pa.keys() == pb.keys()
    for key in pa:
        assert th.equal(pa[key], pb[key]), key
    for name in ("episodes.csv", "eval.csv"):
        assert (runs["full"] / name).read_text() == (runs["killed"] / name).read_text(), name
    # the wall time of the training, kept in the state: the killed run's counts both parts
    times = [json.loads((f / "state.json").read_text())["trainer"]["train_time_s"]
             for f in (final_full, final_killed)]
    assert all(t > 0 for t in times)
    rows = [read_rows(runs[run] / "leaderboard.csv") for run in ("full", "killed")]
    for row in rows:
        assert len(row) == 1 and row[0].pop("timestamp")
    assert rows[0] == rows[1]


def test_logs_and_leaderboard_row(runs):
    with open(runs["full"] / "episodes.csv") as fh:
        episodes = list(csv.DictReader(fh))
    assert int(episodes[-1]["timesteps"]) <= STEPS
    assert sum(int(e["length"]) for e in episodes) == int(episodes[-1]["timesteps"])
    with open(runs["full"] / "leaderboard.csv") as fh:
        (row,) = list(csv.DictReader(fh))
    assert row["env"] == ENV_ID and row["method"] == "rlpd" and row["n_demos"] == "4"
    assert row["steps"] == str(STEPS) and row["episodes"] == str(len(episodes))
    clean = [e for e in episodes if e["complete"] == "1" and float(e["penalty"]) == 0]
    if clean:
        assert row["episodes_to_penalty_free"] == clean[0]["episode"]
        assert row["steps_to_penalty_free"] == clean[0]["timesteps"]
    else:
        assert row["episodes_to_penalty_free"] == "nan"
    with open(runs["full"] / "eval.csv") as fh:
        evals = list(csv.DictReader(fh))
    assert [int(e["timesteps"]) for e in evals] == [STEPS // 2, STEPS]
    assert row["eval_return"] == evals[-1]["return"]
    assert (runs["full"] / "training.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the buffer learnt from the demos as replayed in the training env, kept in the run
    replayed = sorted((runs["full"] / "demos").glob("*.npz"))
    assert len(replayed) == 4
    assert lopal.Demonstration.load(replayed[0]).meta["rewards"] == "replayed in the training env"


def test_registry_method_loads_the_trained_actor(runs, demo_dir):
    demos = lopal.load_demos(demo_dir)
    assert "rlpd" in lopal.available_methods()
    model = lopal.fit(demos, "rlpd", checkpoint=runs["full"])
    assert model.method == "rlpd" and not hasattr(model, "reference")
    assert len(model.demos) == 4
    policy = model.policy()
    assert policy.action_mode == "raw" and policy.speed_scale == 1.0
    policy.reset()
    # the training state's weights (weights.pt), not the policy.pt the method read
    latest = latest_checkpoint(runs["full"] / "checkpoints")
    sb3 = load_policy(latest / "policy.pt")
    sb3.load_state_dict(th.load(latest / "weights.pt", weights_only=True)["policy"])
    env = gym.make(ENV_ID)
    obs, info = env.reset(seed=0)
    for _ in range(5):
        action = policy.act(info["pose"], obs)
        np.testing.assert_allclose(action, sb3.predict(obs, deterministic=True)[0], atol=1e-6)
        assert env.action_space.contains(action.astype(np.float32))
        obs, _, _, _, info = env.step(action)
    with pytest.raises(ValueError, match="shape"):
        policy.act(info["pose"], np.zeros(3))
    with pytest.raises(ValueError, match="NaN"):
        policy.act(info["pose"], np.array([np.nan, 0.0]))


def _open_files():
    fds = Path("/proc/self/fd")
    return {os.readlink(fd) for fd in fds.iterdir() if fd.exists()}


def test_reading_a_checkpoint_refuses_a_truncated_buffer_and_keeps_no_file_open(runs, tmp_path):
    ckpt = latest_checkpoint(runs["full"] / "checkpoints")
    files = read_checkpoint(ckpt)
    assert files["state"]["trainer"]["episodes"] >= 1 and files["weights"]
    assert str(files["buffer"].resolve()) not in _open_files()  # closed until it is loaded
    broken = tmp_path / ckpt.name
    shutil.copytree(ckpt, broken)
    data = (broken / "buffer.npz").read_bytes()
    (broken / "buffer.npz").write_bytes(data[:len(data) // 2])
    with pytest.raises(CheckpointError, match="buffer.npz"):
        read_checkpoint(broken)


def test_registry_method_needs_a_checkpoint(tmp_path):
    with pytest.raises(ValueError, match="checkpoint"):
        lopal.fit([], "rlpd")
    with pytest.raises(CheckpointError, match="no RLPD policy"):
        lopal.fit([], "rlpd", checkpoint=tmp_path)
    bad = tmp_path / "policy.pt"
    bad.write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="not a readable"):
        lopal.fit([], "rlpd", checkpoint=bad)


def test_resume_refuses_changed_options_and_missing_runs(runs, demo_dir, tmp_path, capsys):
    argv = _cli(demo_dir, runs["full"], "--resume")[3:]
    seed = argv.index("--seed")
    argv[seed + 1] = "4"
    with pytest.raises(SystemExit):
        main(argv)
    assert "seed" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(_cli(demo_dir, tmp_path / "nothing", "--resume")[3:])
    assert "no run" in capsys.readouterr().err
    # a run folder written before --normalize-observations existed ran without it
    legacy = tmp_path / "legacy"
    shutil.copytree(runs["full"], legacy)
    config = json.loads((legacy / "config.json").read_text())
    del config["normalize_observations"]
    (legacy / "config.json").write_text(json.dumps(config))
    with pytest.raises(SystemExit):
        main(_cli(demo_dir, legacy, "--resume")[3:])
    assert "normalize_observations (False -> True)" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # a finished run is not overwritten without --resume
        main(_cli(demo_dir, runs["full"])[3:])
    assert "already holds a run" in capsys.readouterr().err


def test_bad_demos_are_refused_before_anything_is_written(demo_dir, tmp_path, capsys):
    bad = tmp_path / "demos"
    shutil.copytree(demo_dir, bad)
    corrupt = sorted(bad.glob("*.npz"))[1]
    corrupt.write_bytes(b"not an archive")
    out = tmp_path / "run"
    with pytest.raises(SystemExit):
        main(_cli(bad, out)[3:])
    err = capsys.readouterr().err
    assert str(corrupt) in err and "not a .npz archive" in err
    assert not out.exists()


def _shipped_car_cli(tmp_path, *extra):
    demos = tmp_path / "car_demos"
    demos.mkdir()
    shutil.copy(sorted((lopal_envs.DATA_DIR / "car_default").glob("*.npz"))[0], demos)
    return [sys.executable, "-m", "lopal_baselines.rlpd.cli", "--demos", str(demos),
            "--out", str(tmp_path / "run"), "--steps", "10", "--quiet", *extra]


@pytest.mark.parametrize("env_args, message", [
    # a fresh interpreter: lopal/ ids resolve without a module prefix (the env exists, so
    # the error is about its kwargs, not 'Namespace lopal not found')
    (["--env", "lopal/CarTrack-v0", "--env-kwargs", '{"wheels": 3}'],
     "unexpected keyword argument 'wheels'"),
    (["--env", "nope/Nothing-v0"], "Namespace nope not found"),
])
def test_bad_env_is_a_one_line_error(tmp_path, env_args, message):
    result = subprocess.run(_shipped_car_cli(tmp_path, *env_args), env=_env(),
                            capture_output=True, text=True, timeout=120)
    assert result.returncode != 0
    assert "Traceback" not in result.stderr and result.stderr.count("\n") == 1
    assert result.stderr.startswith("lopal-train-rlpd: error: --env ")
    assert message in result.stderr


def test_training_improves_the_evaluation_return(demo_dir):
    paths = sorted(str(p) for p in Path(demo_dir).glob("*.npz"))
    th.set_num_threads(1)
    model = RLPD(env=gym.make(ENV_ID), seed=0, learning_starts=100, utd=2, batch_size=64,
                 policy_kwargs={"net_arch": [32, 32], "n_critics": 4},
                 replay_buffer_kwargs={"demo_paths": paths})
    env = gym.make(ENV_ID)
    before = evaluate(model, env, n_episodes=5, seed=100, success_progress=1.0)
    model.learn(500)  # +20.1 here (+24.4 after 800 steps)
    after = evaluate(model, env, n_episodes=5, seed=100, success_progress=1.0)
    assert after["return"] > before["return"] + 10.0
    assert after["progress"] > before["progress"]


class _NoisyReach(gym.Wrapper):
    """Reach1D whose steps draw from an RNG outside ``np_random``: not replayable."""

    def __init__(self, env, seed):
        super().__init__(env)
        self.rng = np.random.default_rng(seed)

    def step(self, action):
        self.env.unwrapped.x += float(self.rng.normal(0.0, 0.01))
        return self.env.step(action)


def _play(recorder, n, seed=4):
    recorder.reset(seed=seed)
    obs = None
    for _ in range(n):
        obs, *_ = recorder.step(np.array([0.03], dtype=np.float32))
    return obs


def test_episode_recorder_rebuilds_the_episode_by_replay():
    from lopal_baselines.rlpd.checkpoint import EpisodeRecorder

    original = EpisodeRecorder(gym.make(ENV_ID))
    obs = _play(original, 7)
    fresh = EpisodeRecorder(gym.make(ENV_ID))
    np.testing.assert_array_equal(fresh.restore(original.snapshot()), obs)
    # both continue identically, and report the same episode summary
    for rec in (original, fresh):
        rec.env.unwrapped.x = -0.8
    out = [rec.step(np.array([0.0], dtype=np.float32)) for rec in (original, fresh)]
    np.testing.assert_array_equal(out[0][0], out[1][0])
    assert original.snapshot()["actions"] == fresh.snapshot()["actions"]


def test_episode_recorder_refuses_a_non_deterministic_env():
    from lopal_baselines.rlpd.checkpoint import EpisodeRecorder

    original = EpisodeRecorder(_NoisyReach(gym.make(ENV_ID), seed=0))
    _play(original, 5)
    with pytest.raises(CheckpointError, match="not deterministic"):
        EpisodeRecorder(_NoisyReach(gym.make(ENV_ID), seed=1)).restore(original.snapshot())


def test_episode_summary_counts_penalties_and_completion():
    from lopal_baselines.rlpd.checkpoint import EpisodeRecorder

    rec = EpisodeRecorder(gym.make(ENV_ID))
    rec.reset(seed=0)
    rec.env.unwrapped.x = -0.72
    info, done = {}, False
    while not done:  # two penalised steps, then straight to the goal
        _, _, terminated, truncated, info = rec.step(np.array([0.1], dtype=np.float32))
        done = terminated or truncated
    summary = info["lopal_episode"]
    assert summary["penalty"] == 2.0 and summary["complete"] and summary["progress"] == 1.0
    assert summary["length"] == 13


def test_dangling_latest_pointer_is_an_error(tmp_path):
    (tmp_path / "latest").write_text("step_000000100")
    with pytest.raises(CheckpointError, match="does not exist"):
        latest_checkpoint(tmp_path)


def test_car_demos_end_at_penalties_when_the_env_does():
    import lopal_envs
    from lopal_baselines.rlpd.buffer import DemoReplayBuffer

    folder = lopal_envs.default_demos_dir("lopal/CarTrack-v0")
    paths = sorted(str(p) for p in folder.glob("*.npz"))[:2]
    dones = {}
    for flag in (False, True):
        args = build_parser().parse_args(
            ["--out", "unused", "--env-kwargs", f'{{"terminate_on_penalty": {str(flag).lower()}}}'])
        env = gym.make(args.env, **args.env_kwargs)
        kwargs = demo_buffer_kwargs(args, paths, env)
        assert kwargs["terminal_penalties"] is flag
        buffer = DemoReplayBuffer(10, env.observation_space, env.action_space, **kwargs)
        dones[flag] = buffer.demo_dones
    penalised = np.concatenate([lopal.Demonstration.load(p).penalties for p in paths]) > 0
    assert penalised.any()
    np.testing.assert_array_equal(dones[True], np.maximum(dones[False], penalised))
    assert dones[False].sum() == 2  # the two laps' last steps only



def test_stop_at_penalty_free_ends_after_that_episode_and_resumes_exactly(runs, demo_dir,
                                                                         tmp_path):
    def train(out, *extra):
        main(_cli(demo_dir, out, *extra, seed=seed)[3:])
        (row,) = read_rows(out / "leaderboard.csv")
        return row, latest_checkpoint(out / "checkpoints")

    # a seed whose first clean episode ends mid-run, after a checkpoint: the runs' own
    # (SEED: step 180 here), the others in case another machine's rounding moves it
    for seed in (SEED, 11, 5, 8):
        reference = runs["full"] if seed == SEED else tmp_path / f"full_{seed}"
        if seed == SEED:  # the fixture's uninterrupted run, trained with these options
            (full,) = read_rows(reference / "leaderboard.csv")
            final_full = latest_checkpoint(reference / "checkpoints")
        else:
            full, final_full = train(reference)
        first = float(full["steps_to_penalty_free"])
        if 100 < first < STEPS:
            break
    else:
        pytest.fail("no seed has a penalty-free episode between steps 100 and STEPS")
    first = int(first)
    stopped, final = train(tmp_path / "stopped", "--stop-at-penalty-free")
    assert int(stopped["steps"]) == first and stopped["steps_to_penalty_free"] == str(first)
    assert stopped["episodes_to_penalty_free"] == full["episodes_to_penalty_free"]
    assert final.name == f"step_{first:09d}"
    with np.load(final / "buffer.npz") as buffer:
        assert int(buffer["pos"]) == first  # the episode's last step is stored
    _, again = train(tmp_path / "stopped", "--stop-at-penalty-free", "--resume")
    assert again.name == final.name  # a stopped run resumed with the flag takes no step
    _, final = train(tmp_path / "stopped", "--resume")
    assert final.name == final_full.name
    with np.load(final_full / "buffer.npz") as a, np.load(final / "buffer.npz") as b:
        for name in a.files:
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    pa = th.load(final_full / "policy.pt", weights_only=False)["state_dict"]
    pb = th.load(final / "policy.pt", weights_only=False)["state_dict"]
    assert all(th.equal(pa[key], pb[key]) for key in pa)
    assert (reference / "episodes.csv").read_text() \
        == (tmp_path / "stopped" / "episodes.csv").read_text()
