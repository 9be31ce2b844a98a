"""The runner's Ray backend: the rows of the local backend, resume, failures, shutdown, a cluster.

The in-process tests share one private local Ray instance (``num_cpus=2``, started by
the module fixture and shut down after it); the command-line tests start their own
instance, or a two-node cluster of ``ray start`` processes on 127.0.0.1, and check that
no Ray process of theirs is left afterwards, whatever the outcome.
"""

import os
import secrets
import signal
import socket
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

import test_evaluate_fakes as fakes  # noqa: E402

import lopal  # noqa: E402
from lopal_envs.experiments import leaderboard  # noqa: E402
from lopal_envs.experiments.backends import make_backend  # noqa: E402
from lopal_envs.experiments.lfd import SCHEMA  # noqa: E402
from lopal_envs.experiments.metrics import wall_columns  # noqa: E402
from lopal_envs.experiments.ray_backend import RayBackend  # noqa: E402
from lopal_envs.experiments.runner import run_study  # noqa: E402
from lopal_envs.experiments.units import Unit, UnitResult  # noqa: E402

TESTS = Path(__file__).parent
ROOT = TESTS.parent
PLUGIN = "test_evaluate_fakes"
WALL = wall_columns()


def _pythonpath() -> str:
    return os.pathsep.join([str(TESTS), str(ROOT), os.environ.get("PYTHONPATH", "")])


def _env() -> dict:
    return {**os.environ, "PYTHONPATH": _pythonpath(), "RAY_USAGE_STATS_ENABLED": "0"}


def _comparable(path, schema=SCHEMA) -> dict:
    return {schema.key(r): {k: v for k, v in r.items() if k not in WALL}
            for r in leaderboard.read_rows(path)}


def _children() -> dict:
    children: dict = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(entry.name))
    return children


def _descendants(*pids) -> list[int]:
    children, out, todo = _children(), [], list(pids)
    while todo:
        for child in children.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


def _alive(pid) -> bool:
    try:
        state = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


RAY_AGENTS = ("ray::DashboardAgent", "ray::RuntimeEnvAgent")


def _cmdline(pid) -> str:
    try:
        return (Path("/proc") / str(pid) / "cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def _kill_all(pids) -> list[int]:
    """SIGKILL ``pids``; the ones that were still alive."""
    alive = [p for p in pids if _alive(p)]
    for p in alive:
        try:
            os.kill(p, signal.SIGKILL)
        except ProcessLookupError:
            pass
    return alive


@pytest.fixture(scope="module")
def ray_instance():
    """A private local Ray instance with 2 CPUs; its workers import the test plugins."""
    assert not ray.is_initialized()
    previous = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = _pythonpath()  # inherited by the workers Ray starts
    backend = RayBackend(jobs=2)
    try:
        backend.connect()
        assert ray.cluster_resources()["CPU"] == 2
        yield backend
    finally:
        backend.shutdown()
        if previous is None:
            os.environ.pop("PYTHONPATH", None)
        else:
            os.environ["PYTHONPATH"] = previous
    assert not ray.is_initialized()


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("demos")
    lopal.save_demos(fakes.make_demos(3), folder)
    return folder


def _evaluate_args(demo_dir, out, *extra):
    return ["--plugin", PLUGIN, "--env", fakes.ENV_ID, "--demos", str(demo_dir),
            "--methods", "fake-mean", "fake-raw", "--sessions", "1", "--no-plots",
            "--no-progress", "--bootstrap-resamples", "50", "--out", str(out), *extra]


@pytest.fixture(scope="module")
def local_rows(demo_dir, tmp_path_factory):
    """The local backend's rows of ``_evaluate_args``, computed once for the tests that
    compare other backends with them (``--jobs 1``: no process pool to start)."""
    from lopal_envs.cli.evaluate import main

    out = tmp_path_factory.mktemp("local")
    assert main(_evaluate_args(demo_dir, out, "--jobs", "1")) == 0
    return _comparable(out / "leaderboard.csv")


def test_evaluate_rows_on_ray_equal_the_local_backend(ray_instance, local_rows, demo_dir,
                                                      tmp_path):
    from lopal_envs.cli.evaluate import main

    assert main(_evaluate_args(demo_dir, tmp_path / "ray", "--backend", "ray",
                               "--jobs", "2")) == 0
    assert len(local_rows) == 1 * 3 * 2  # 1 session x 3 training-set sizes x 2 methods
    assert _comparable(tmp_path / "ray" / "leaderboard.csv") == local_rows
    assert ray.is_initialized()  # the CLI left the instance it did not start running


def test_a_car_unit_on_ray_equals_the_local_backend(ray_instance, tmp_path):
    from lopal_envs.cli.evaluate import main

    args = ["--methods", "lp-gmr+i", "--sessions", "1", "--max-demos", "1",
            "--ref-points", "200", "--rollout-max-steps", "150", "--no-plots",
            "--no-progress", "--stat-metrics", "rollout_steps"]
    assert main([*args, "--jobs", "1", "--out", str(tmp_path / "local")]) == 0
    assert main([*args, "--backend", "ray", "--out", str(tmp_path / "ray")]) == 0
    local = _comparable(tmp_path / "local" / "leaderboard.csv")
    assert len(local) == 1
    (row,) = local.values()
    assert row["env"] == "lopal/CarTrack-v0" and float(row["rollout_steps"]) == 150
    assert _comparable(tmp_path / "ray" / "leaderboard.csv") == local


def test_teach_rows_and_demos_on_ray_equal_the_local_backend(ray_instance, tmp_path):
    from lopal_envs.cli.teach import main
    from lopal_envs.experiments.teaching.config import SCHEMA as TEACH

    args = ["--modes", "gc", "--participants", "P1", "P2", "--trials", "1",
            "--max-steps", "60", "--param", "lp-gmr+i.n_components=4",
            "--param", "lp-gmr+i.n_samples=50", "--no-plots", "--no-progress",
            "--bootstrap-resamples", "20"]
    assert main([*args, "--jobs", "1", "--out", str(tmp_path / "local")]) == 0
    assert main([*args, "--backend", "ray", "--jobs", "2",
                 "--out", str(tmp_path / "ray")]) == 0
    local = _comparable(tmp_path / "local" / "leaderboard.csv", TEACH)
    assert len(local) == 2 * 2  # trial 0 and trial 1 of each participant
    assert _comparable(tmp_path / "ray" / "leaderboard.csv", TEACH) == local
    # the trials' demonstrations: returned by the actors, written by the driver
    for participant in ("P1", "P2"):
        relative = Path("demos") / "gc" / participant / "trial_1.npz"
        a = lopal.Demonstration.load(tmp_path / "local" / relative)
        b = lopal.Demonstration.load(tmp_path / "ray" / relative)
        assert (a.poses == b.poses).all() and (a.penalties == b.penalties).all()


class _DyingStudy:
    """Unit 1 kills its worker process; unit 2's worker cannot open its context."""

    schema = leaderboard.Schema.for_study("rlpd", ("env", "seed"))

    def __init__(self, n, fail_open=False):
        self.n, self.fail_open = n, fail_open

    def plan(self):
        return [Unit(f"unit {i}", ((f"e{i}", "0"),), i) for i in range(self.n)]

    def open(self):
        if self.fail_open:
            raise OSError("no display on this worker")
        return os.getpid()

    def close(self, context):
        pass

    def run(self, spec, todo, context):
        if spec == 1:
            os._exit(3)  # a segfault, the OOM killer: the process is gone
        row = {c: "nan" for c in self.schema.columns}
        row.update(env=f"e{spec}", seed=0, steps=context)  # which worker computed it
        return UnitResult(rows=[row])


def test_a_dead_worker_fails_its_unit_and_is_replaced(ray_instance, tmp_path):
    backend = make_backend("ray", jobs=1)  # one worker: the rest needs its replacement
    failures = run_study(_DyingStudy(4), tmp_path / "lb.csv", backend=backend,
                         progress=False)
    assert [f.unit for f in failures] == ["unit 1"]
    assert "Ray worker failed (ActorDiedError" in failures[0].error
    assert "unit 1" in (tmp_path / "failures.log").read_text()
    rows = {r["env"]: r["steps"] for r in leaderboard.read_rows(tmp_path / "lb.csv")}
    assert sorted(rows) == ["e0", "e2", "e3"]
    assert rows["e0"] != rows["e2"] == rows["e3"]  # computed by the replacement
    # a re-run retries the failed unit only (and fails it again: it always dies)
    again = run_study(_DyingStudy(4), tmp_path / "lb.csv", backend=backend, progress=False)
    assert [f.unit for f in again] == ["unit 1"]


def test_a_worker_that_cannot_open_the_study_fails_each_unit_not_the_run(ray_instance,
                                                                       tmp_path):
    failures = run_study(_DyingStudy(3, fail_open=True), tmp_path / "lb.csv",
                         backend=make_backend("ray", jobs=2), progress=False)
    assert sorted(f.unit for f in failures) == ["unit 0", "unit 1", "unit 2"]
    assert "no display on this worker" in (tmp_path / "failures.log").read_text()
    assert leaderboard.read_rows(tmp_path / "lb.csv") == []


def test_a_killed_driver_leaves_no_ray_process_and_resumes_without_duplicates(
        ray_instance, demo_dir, tmp_path):
    from lopal_envs.cli.evaluate import main

    out = tmp_path / "out"
    args = _evaluate_args(demo_dir, out, "--sessions", "2", "--param",
                          "fake-mean.delay=0.5")
    driver = subprocess.Popen([sys.executable, "-m", "lopal_envs.cli.evaluate", *args,
                               "--backend", "ray", "--jobs", "2"], env=_env(),
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                              start_new_session=True)
    # the local backend's rows to compare with, computed (its fits asleep) in a thread
    # while the driver starts its Ray instance
    pool = ThreadPoolExecutor(1)
    single = pool.submit(main, _evaluate_args(demo_dir, tmp_path / "single", "--sessions",
                                              "2", "--param", "fake-mean.delay=0.5",
                                              "--jobs", "1"))
    pool.shutdown(wait=False)
    board = out / "leaderboard.csv"
    family: list[int] = []
    try:
        deadline = time.monotonic() + 120
        while not (board.exists() and leaderboard.read_rows(board)):  # actors computing
            assert driver.poll() is None, driver.stderr.read().decode()
            assert time.monotonic() < deadline, "no row within 120 s"
            time.sleep(0.05)
        family = _descendants(driver.pid)
        assert len(family) >= 4  # gcs, raylet, the two actors, ...
        os.kill(driver.pid, signal.SIGKILL)
        driver.wait(30)
        deadline = time.monotonic() + 20
        partial = len(leaderboard.read_rows(board))
        assert 0 < partial < 2 * 3 * 2
        # resumed on the module's instance while the dead driver's processes go
        assert main([*args, "--backend", "ray", "--jobs", "2"]) == 0
        # Ray ties its processes to the driver: the actors (no unit goes on computing),
        # the raylet and the GCS go at once. Its two idle agents notice too, but first
        # try to report to the dead GCS, which times out after 60 s (Ray's
        # publish_error_to_driver): not waited for here, killed below.
        agents = [p for p in family if _cmdline(p).startswith(RAY_AGENTS)]
        while any(_alive(p) for p in family if p not in agents) \
                and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not [p for p in family if _alive(p) and p not in agents], \
            "Ray processes outlived the driver"
    finally:
        if driver.poll() is None:
            driver.kill()
        _kill_all(family)
    rows = leaderboard.read_rows(board)
    assert len(rows) == len({SCHEMA.key(r) for r in rows}) == 2 * 3 * 2
    assert single.result(timeout=120) == 0
    assert _comparable(board) == _comparable(tmp_path / "single" / "leaderboard.csv")


@pytest.mark.slow
@pytest.mark.parametrize("how", ["exit", signal.SIGINT, signal.SIGTERM])
def test_the_ray_instance_a_cli_started_ends_with_it(demo_dir, tmp_path, how):
    args = _evaluate_args(demo_dir, tmp_path / "out", "--param", "fake-mean.delay=0.5")
    driver = subprocess.Popen([sys.executable, "-m", "lopal_envs.cli.evaluate", *args,
                               "--backend", "ray", "--jobs", "2"], env=_env(),
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                              start_new_session=True)
    board = tmp_path / "out" / "leaderboard.csv"
    family: list[int] = []
    try:
        deadline = time.monotonic() + 120
        while not (board.exists() and leaderboard.read_rows(board)):
            assert driver.poll() is None, driver.stderr.read().decode()
            assert time.monotonic() < deadline
            time.sleep(0.05)
        family = _descendants(driver.pid)
        if how == "exit":
            assert driver.wait(120) == 0
            assert driver.stderr.read() == b""  # no Ray log lines with --no-progress
        else:
            # Ctrl-C reaches the whole foreground process group
            os.killpg(driver.pid, how) if how == signal.SIGINT else os.kill(driver.pid, how)
            driver.wait(60)
        deadline = time.monotonic() + 20
        while any(_alive(p) for p in family) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not [p for p in family if _alive(p)]
    finally:
        if driver.poll() is None:
            driver.kill()
        _kill_all(family)


def test_ray_errors_are_one_line_before_anything_is_written(demo_dir, tmp_path):
    cmd = [sys.executable, "-m", "lopal_envs.cli.evaluate",
           *_evaluate_args(demo_dir, tmp_path / "out")]
    refused = socket.socket()
    refused.bind(("127.0.0.1", 0))  # bound, not listening: connections are refused
    port = refused.getsockname()[1]
    cases = [(["--backend", "ray", "--address", f"127.0.0.1:{port}"],
              f"nothing answers at 127.0.0.1:{port}"),
             (["--backend", "ray", "--address", "no-port"], "expected 'auto', HOST:PORT"),
             (["--address", "127.0.0.1:6379"], "only with --backend ray")]
    runs = []
    try:  # independent commands: side by side
        runs = [subprocess.Popen([*cmd, *extra], env=_env(), stdout=subprocess.DEVNULL,
                                 stderr=subprocess.PIPE, text=True) for extra, _ in cases]
        for run, (_, message) in zip(runs, cases, strict=True):
            err = run.communicate(timeout=60)[1]
            assert run.returncode == 2, err
            assert message in err and len(err.strip().splitlines()) == 1
        assert not (tmp_path / "out").exists()
    finally:
        for run in runs:
            if run.poll() is None:
                run.kill()
        refused.close()


def test_without_ray_the_local_backend_works_and_ray_says_how_to_install(demo_dir,
                                                                         tmp_path):
    # ``import ray`` fails as where Ray is not installed; --jobs 1: the units run in this
    # process (a pool's spawned workers would not have the block)
    code = ("import sys; sys.modules['ray'] = None; from lopal_envs.cli.evaluate import main;"
            "sys.exit(main(sys.argv[1:]))")
    local = subprocess.run([sys.executable, "-c", code,
                            *_evaluate_args(demo_dir, tmp_path / "local"), "--jobs", "1"],
                           env=_env(), capture_output=True, text=True, timeout=120)
    assert local.returncode == 0, local.stderr
    assert len(leaderboard.read_rows(tmp_path / "local" / "leaderboard.csv")) == 6
    missing = subprocess.run([sys.executable, "-c", code,
                              *_evaluate_args(demo_dir, tmp_path / "ray"), "--backend",
                              "ray"], env=_env(), capture_output=True, text=True, timeout=60)
    assert missing.returncode == 2
    assert missing.stderr.count("\n") == 1
    assert 'pip install -e ".[cluster]"' in missing.stderr
    assert not (tmp_path / "ray").exists()


# ------------------------------------------------------------------ a ray start cluster
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _node_ports() -> list[str]:
    """Every port a node would otherwise take at a fixed default (other clusters may run)."""
    out = []
    for option in ("--dashboard-agent-listen-port", "--dashboard-agent-grpc-port",
                   "--runtime-env-agent-port", "--metrics-export-port",
                   "--node-manager-port", "--object-manager-port"):
        out += [option, str(_free_port())]
    return out


#: Ray >= 2.61 refuses ``ray start`` without a token (docs/cluster.md): every node and
#: every driver of the test cluster shares this one (older releases ignore it).
_TOKEN = secrets.token_hex(32)


def _cluster_env() -> dict:
    return {**_env(), "RAY_ADDRESS": "", "RAY_AUTH_TOKEN": _TOKEN}


@pytest.fixture
def cluster():
    """A head (1 CPU) and one worker node (1 CPU), ``ray start --block`` processes in
    their own sessions: killed with every process they started, even if the test fails.

    Not ``ray stop``: it stops every Ray instance on the machine, other users' too.
    """
    temp = tempfile.mkdtemp(prefix="lr", dir="/tmp")  # short: Ray's socket paths live here
    port = _free_port()
    address = f"127.0.0.1:{port}"
    env = _cluster_env()
    common = ["--block", "--node-ip-address", "127.0.0.1", "--num-cpus", "1",
              "--object-store-memory", str(100 * 1024**2), "--disable-usage-stats"]
    nodes = []
    try:
        nodes.append(subprocess.Popen(
            # no Ray Client server: Ray >= 2.61 starts one only with ray[client]
            ["ray", "start", "--head", "--port", str(port), "--include-dashboard", "false",
             "--temp-dir", temp, *common, *_node_ports()],
            env=env, start_new_session=True, stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL))
        probe = ("import ray, sys, time; ray.init(address=sys.argv[1], logging_level='ERROR');"
                 "t = time.monotonic() + 90\n"
                 "while len([n for n in ray.nodes() if n['Alive']]) < int(sys.argv[2]):\n"
                 "    assert time.monotonic() < t; time.sleep(0.5)")
        deadline = time.monotonic() + 90
        while True:  # the head answers
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                assert nodes[0].poll() is None and time.monotonic() < deadline
                time.sleep(0.3)
        nodes.append(subprocess.Popen(
            ["ray", "start", "--address", address, *common, *_node_ports()],
            env=env, start_new_session=True, stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL))
        subprocess.run([sys.executable, "-c", probe, address, "2"], env=env, check=True,
                       timeout=120, capture_output=True)
        yield address
    finally:
        family = [n.pid for n in nodes] + _descendants(*[n.pid for n in nodes])
        for node in nodes:
            try:
                os.killpg(node.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        _kill_all(family)  # workers that left the sessions (Ray starts them in their own)
        for node in nodes:
            node.wait(30)
        deadline = time.monotonic() + 10
        while any(_alive(p) for p in family) and time.monotonic() < deadline:
            time.sleep(0.2)
        left = [p for p in family if _alive(p)]
        import shutil

        shutil.rmtree(temp, ignore_errors=True)
        assert not left, f"cluster processes left running: {left}"


def test_evaluate_on_a_ray_start_cluster_equals_the_local_backend(cluster, local_rows,
                                                                   demo_dir, tmp_path):
    done = subprocess.run([sys.executable, "-m", "lopal_envs.cli.evaluate",
                           *_evaluate_args(demo_dir, tmp_path / "cluster"),
                           "--backend", "ray", "--address", cluster],
                          env=_cluster_env(), capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""  # no Ray log lines (--no-progress)
    assert "backend ray (2 worker(s))" in done.stdout  # one per CPU of the two nodes
    assert _comparable(tmp_path / "cluster" / "leaderboard.csv") == local_rows


def test_rlpd_seeds_on_ray_equal_the_local_backend(ray_instance, tmp_path):
    from test_rlpd_envs import record_demos
    from test_rlpd_seeds import SEEDS, same_run, seeds_args

    from lopal_baselines.rlpd.cli import main
    from lopal_baselines.rlpd.run import SCHEMA as RLPD

    demos = tmp_path / "demos"
    lopal.save_demos(record_demos(4, seed=0), demos)
    steps = 100  # 50 of them trained on (no kill here: the runs need no later checkpoint)
    assert main(seeds_args(demos, tmp_path / "local", "--seeds", *SEEDS,
                           "--steps", str(steps))) == 0
    assert main(seeds_args(demos, tmp_path / "ray", "--seeds", *SEEDS, "--steps", str(steps),
                           "--backend", "ray", "--jobs", "2")) == 0
    for seed in SEEDS:  # trained in the actors, the same runs to the last weight
        same_run(tmp_path / "ray" / f"seed_{seed}", tmp_path / "local" / f"seed_{seed}",
                 steps)

    def rows(folder):
        return {RLPD.key(r): {k: v for k, v in r.items() if k not in WALL}
                for r in leaderboard.read_rows(folder / "leaderboard.csv")}

    assert len(rows(tmp_path / "local")) == len(SEEDS)
    assert rows(tmp_path / "ray") == rows(tmp_path / "local")
    assert (tmp_path / "ray" / "seeds_summary.csv").read_text() == \
        (tmp_path / "local" / "seeds_summary.csv").read_text()
