"""The one runner: concurrent runs on one folder, provenance, clean shutdown, contract."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import test_evaluate_fakes as fakes

import lopal
import lopal_envs  # noqa: F401  (registers the env ids)
from lopal_envs.experiments import leaderboard
from lopal_envs.experiments.contract import INFO_KEYS, EnvCache, LfDEnv, check_contract
from lopal_envs.experiments.lfd import SCHEMA, EvaluationConfig, LfDStudy
from lopal_envs.experiments.local_backend import InProcessBackend
from lopal_envs.experiments.metrics import wall_columns
from lopal_envs.experiments.provenance import demo_hash, demo_set_hash
from lopal_envs.experiments.runner import run_study
from lopal_envs.experiments.units import Unit, UnitResult

TESTS = Path(__file__).parent
PLUGIN = "test_evaluate_fakes"
WALL = wall_columns()


def _env():
    return {**os.environ,
            "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}


def _comparable(rows):
    return {SCHEMA.key(r): {k: v for k, v in r.items() if k not in WALL} for r in rows}


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("demos")
    lopal.save_demos(fakes.make_demos(4), folder)
    return folder


def _evaluate_cmd(demo_dir, out, *extra):
    return [sys.executable, "-m", "lopal_envs.cli.evaluate", "--plugin", PLUGIN,
            "--env", fakes.ENV_ID, "--demos", str(demo_dir), "--methods", "fake-mean",
            "fake-raw", "--sessions", "3", "--param", "fake-mean.delay=0.05", "--no-plots",
            "--no-progress", "--bootstrap-resamples", "50", "--out", str(out), *extra]


def test_two_concurrent_evaluate_runs_write_each_row_once(tmp_path, demo_dir):
    shared, single = tmp_path / "shared", tmp_path / "single"
    runs = [subprocess.Popen(_evaluate_cmd(demo_dir, shared), env=_env(),
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
            for _ in range(2)]
    # the one-run reference, in this process (no pool: --jobs 1) while those two run
    from lopal_envs.cli.evaluate import main

    assert main([*_evaluate_cmd(demo_dir, single)[3:], "--jobs", "1"]) == 0
    for run in runs:
        assert run.wait(180) == 0, run.stderr.read().decode()
    rows = leaderboard.read_rows(shared / "leaderboard.csv")
    keys = [SCHEMA.key(r) for r in rows]
    assert len(keys) == len(set(keys)) == 3 * 4 * 2
    assert _comparable(rows) == _comparable(leaderboard.read_rows(single / "leaderboard.csv"))
    # the summary counts each session once
    summary = leaderboard.read_rows(shared / "summary.csv")
    assert {s["n"] for s in summary if s["metric"] == "rollout_steps"} == {"3"}


def test_two_concurrent_teach_runs_write_each_row_once(tmp_path):
    args = ["--modes", "gc", "--participants", "P1", "P2", "--trials", "1",
            "--max-steps", "60", "--param", "lp-gmr+i.n_components=4",
            "--param", "lp-gmr+i.n_samples=50", "--no-plots", "--no-progress",
            "--bootstrap-resamples", "20"]
    shared, single = tmp_path / "shared", tmp_path / "single"
    cmd = [sys.executable, "-m", "lopal_envs.cli.teach", *args, "--out"]
    runs = [subprocess.Popen([*cmd, str(shared)], env=_env(), stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE) for _ in range(2)]
    # the one-run reference, in this process (no pool: --jobs 1) while those two run
    from lopal_envs.cli.teach import main

    assert main([*args, "--jobs", "1", "--out", str(single)]) == 0
    for run in runs:
        assert run.wait(300) == 0, run.stderr.read().decode()
    from lopal_envs.experiments.teaching.config import SCHEMA as TEACH

    def comparable(path):
        return {TEACH.key(r): {k: v for k, v in r.items() if k not in WALL}
                for r in leaderboard.read_rows(path)}

    rows = leaderboard.read_rows(shared / "leaderboard.csv")
    assert len(rows) == len({TEACH.key(r) for r in rows}) == 2 * 2
    assert comparable(shared / "leaderboard.csv") == comparable(single / "leaderboard.csv")


def test_a_changed_demo_folder_is_keyed_apart_never_mixed(tmp_path, demo_dir, capsys):
    from lopal_envs.cli.evaluate import main

    folder = tmp_path / "demos"
    lopal.save_demos(fakes.make_demos(4)[:3], folder)
    out = tmp_path / "out"
    argv = ["--plugin", PLUGIN, "--env", fakes.ENV_ID, "--demos", str(folder), "--methods",
            "fake-mean", "--sessions", "2", "--max-demos", "2", "--no-plots",
            "--no-progress", "--bootstrap-resamples", "20", "--jobs", "1", "--out", str(out)]
    assert main(argv) == 0
    first = leaderboard.read_rows(out / "leaderboard.csv")
    # a user adds a demonstration to the folder and runs the same command again
    extra = fakes.make_demos(5)[4]
    extra.save(folder / "demo_100.npz")
    assert main(argv) == 0
    rows = leaderboard.read_rows(out / "leaderboard.csv")
    assert len(rows) == 2 * len(first)
    sets = {r["demo_set"] for r in rows}
    assert len(sets) == 2 and {r["demos"] for r in rows} == {str(folder)}
    assert demo_set_hash(lopal.load_demos(folder)) in sets
    # the summary of the second run is over its own demo set only
    summary = leaderboard.read_rows(out / "summary.csv")
    assert {s["n"] for s in summary if s["metric"] == "rollout_steps"} == {"2"}
    printed = capsys.readouterr().out
    assert f"set {demo_set_hash(lopal.load_demos(folder))}" in printed


def test_provenance_hashes_follow_the_data_not_the_notes():
    a, b = fakes.make_demos(2)
    noted = lopal.Demonstration(poses=a.poses, penalties=a.penalties, dt=a.dt,
                                env_id=a.env_id, meta={"note": "another file"})
    assert demo_hash(noted) == demo_hash(a) != demo_hash(b)
    shifted = lopal.Demonstration(poses=a.poses + 1e-12, penalties=a.penalties, dt=a.dt,
                                  env_id=a.env_id)
    assert demo_hash(shifted) != demo_hash(a)
    assert demo_set_hash([a, b]) != demo_set_hash([b, a])
    config = EvaluationConfig(env_id=fakes.ENV_ID, methods=("fake-mean",), sessions=1,
                              max_demos=2, rollout=False, plugins=(PLUGIN,))
    rows, _ = __import__("lopal_envs.experiments.lfd", fromlist=["x"]).evaluate_unit(
        LfDStudy(config, (a, b)), 0, 2)
    order = [int(i) for i in rows[0]["demo_order"].split()]
    assert rows[0]["train_demos"] == demo_set_hash([(a, b)[i] for i in order])
    assert rows[0]["demo_set"] == demo_set_hash([a, b])


def _descendants(pid):
    children = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(entry.name))
    out, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


def _alive(pid):
    try:
        state = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux)")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_killing_the_driver_leaves_no_worker_alive(tmp_path, demo_dir, sig):
    cmd = _evaluate_cmd(demo_dir, tmp_path / "out", "--jobs", "2")
    cmd[cmd.index("fake-mean.delay=0.05")] = "fake-mean.delay=0.5"
    driver = subprocess.Popen(cmd, env=_env(), stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, text=True, start_new_session=True)
    board = tmp_path / "out" / "leaderboard.csv"
    deadline = time.monotonic() + 120
    while not (board.exists() and leaderboard.read_rows(board)):  # workers are computing
        assert driver.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)
    family = _descendants(driver.pid)
    assert len(family) >= 2  # the two workers (and the resource tracker)
    os.kill(driver.pid, sig)
    err = driver.communicate(timeout=30)[1]
    if sig == signal.SIGTERM:  # stopped cleanly: one line, no traceback
        assert "Traceback" not in err and "interrupted; rows written so far are kept" in err
    deadline = time.monotonic() + 5
    while any(_alive(p) for p in family) and time.monotonic() < deadline:
        time.sleep(0.1)
    alive = [p for p in family if _alive(p)]
    for p in alive:
        os.kill(p, signal.SIGKILL)
    assert not alive, f"processes left running 5 s after the driver got signal {sig}"


class _CountingStudy:
    """Units that record where they ran (a file per computation)."""

    schema = leaderboard.Schema.for_study("rlpd", ("env", "seed"))

    def __init__(self, folder, n, delay=0.0):
        self.folder, self.n, self.delay = Path(folder), n, delay

    def plan(self):
        return [Unit(f"unit {i}", ((f"e{i}", "0"),), i) for i in range(self.n)]

    def open(self):
        return None

    def close(self, context):
        pass

    def run(self, spec, todo, context):
        time.sleep(self.delay)
        (self.folder / f"computed_{spec}_{os.getpid()}_{time.monotonic_ns()}").touch()
        row = {c: "nan" for c in self.schema.columns}
        row.update(env=f"e{spec}", seed=0, steps=spec)
        return UnitResult(rows=[row])


def test_a_second_runner_skips_units_claimed_by_the_first(tmp_path):
    import threading

    study = _CountingStudy(tmp_path, 6, delay=0.3)
    board = tmp_path / "lb.csv"
    # the second run starts while the first holds its first claim: it takes the others,
    # and waits for the claimed one instead of computing it too
    first = threading.Thread(target=run_study, args=(study, board),
                             kwargs={"progress": False})
    first.start()
    time.sleep(0.1)
    # a separate process: POSIX record locks are per process
    code = ("import sys, test_experiments_runner as t; from lopal_envs.experiments.runner "
            "import run_study; run_study(t._CountingStudy(sys.argv[1], 6, 0.3), "
            "sys.argv[2], progress=False)")
    subprocess.run([sys.executable, "-c", code, str(tmp_path), str(board)], env=_env(),
                   check=True, timeout=120)
    first.join(120)
    computed = [p.name.split("_")[1] for p in tmp_path.glob("computed_*")]
    assert sorted(computed) == [str(i) for i in range(6)]  # each unit computed once
    assert len(leaderboard.read_rows(board)) == 6


def test_a_unit_that_raises_is_reported_with_its_traceback(tmp_path):
    class Broken(_CountingStudy):
        def run(self, spec, todo, context):
            if spec == 1:
                raise ZeroDivisionError("unit one is broken")
            return super().run(spec, todo, context)

    failures = run_study(Broken(tmp_path, 3), tmp_path / "lb.csv", progress=False,
                         backend=InProcessBackend())
    assert [(f.unit, f.part) for f in failures] == [("unit 1", "unit")]
    assert "ZeroDivisionError: unit one is broken" in (tmp_path / "failures.log").read_text()
    assert len(leaderboard.read_rows(tmp_path / "lb.csv")) == 2


@pytest.mark.parametrize("env_id", ["lopal/CarTrack-v0", "lopal/PipeTrace-v0"])
def test_both_envs_satisfy_the_studies_contract(env_id):
    env = gym.make(env_id)
    try:
        unwrapped = check_contract(env)
        assert isinstance(unwrapped, LfDEnv)
        obs, info = env.reset(seed=0)
        assert set(INFO_KEYS) <= set(info)
        twist_env = gym.make(env_id, **unwrapped.twist_action_kwargs)
        action = twist_env.unwrapped.twist_to_action(np.zeros(len(info["pose"])))
        assert twist_env.action_space.contains(action)
        twist_env.close()
        poses = np.repeat(info["pose"][None], 3, axis=0)
        assert unwrapped.pose_penalties(poses).shape == (3,)
        json.dumps(dict(unwrapped.ds_policy_defaults))
    finally:
        env.close()


def test_an_env_without_the_contract_is_named():
    with pytest.raises(TypeError, match="lacks what the LOPAL studies need: dt, "
                                        "twist_action_kwargs, ds_policy_defaults"):
        check_contract(gym.make("CartPole-v1"))


def test_env_cache_makes_each_key_once_and_closes_each_env_once():
    class Env:
        def __init__(self, key):
            self.key, self.closed = key, 0

        def close(self):
            self.closed += 1

    made = []

    def make(key):
        made.append(key)
        return cache.get() if key == "alias" else Env(key)

    cache = EnvCache(make)
    first = cache.get()
    assert cache.get() is first and cache.get("P1") is cache.get("P1") is not first
    assert cache.get("alias") is first  # an env the cache holds, under a second key
    assert made == [None, "P1", "alias"]
    envs = [first, cache.get("P1")]
    cache.close()
    assert [e.closed for e in envs] == [1, 1]
    assert cache.get() is not first and made[-1] is None  # made again after close
