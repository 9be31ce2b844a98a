"""``--ship`` (benchmarks/_ship.py): a benchmark's run replaces exactly its own row of
docs/results/benchmarks.csv and writes its table's CSV, every row with provenance that
scripts/make_tables.py reads."""

import csv
import importlib.util
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import lopal
import lopal_envs
from lopal_envs.experiments.provenance import demo_set_hash

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"


def load(path: Path, name: str):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture
def benchmarks(monkeypatch):
    """Imports a ``benchmarks/<name>.py`` as the scripts run (``benchmarks/`` on sys.path)."""
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    for name in ("_ship", "_timing"):
        monkeypatch.delitem(sys.modules, name, raising=False)
    return lambda name: load(ROOT / "benchmarks" / f"{name}.py", name)


@pytest.fixture
def tables(monkeypatch, tmp_path, script):
    """scripts/make_tables.py reading a copy of docs/results/ in ``tmp_path``."""
    shutil.copytree(RESULTS, tmp_path, dirs_exist_ok=True,
                    ignore=shutil.ignore_patterns("imperfection"))
    module = script("make_tables")
    monkeypatch.setattr(module, "RESULTS", tmp_path)
    return module


def rows(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def assert_only_row_replaced(folder: Path, benchmark: str) -> dict:
    """The shipped rows of every other benchmark are unchanged, in order; returns the
    new row of ``benchmark``."""
    old, new = rows(RESULTS / "benchmarks.csv"), rows(folder / "benchmarks.csv")
    assert [r["benchmark"] for r in new] == [r["benchmark"] for r in old]
    assert [r for r in new if r["benchmark"] != benchmark] == [
        r for r in old if r["benchmark"] != benchmark]
    row = next(r for r in new if r["benchmark"] == benchmark)
    assert row["source"] == "rerun" and row["toolkit_version"] == lopal.__version__
    return row


def test_ship_replaces_exactly_its_row_and_writes_its_table(benchmarks, tables, tmp_path):
    ship = benchmarks("_ship")
    figures = {"headline": "pixel variant 1 steps/s", "measured": "m", "baseline": "b"}
    pixels = [{"env": env, "detail": "", "steps_per_s": "1000", "ratio": "1"}
              for env in ("CarRacing-v3", "lopal/CarTrackPixels-v0", "lopal/CarTrack-v0")]
    ship.ship(tmp_path, "benchmarks/bench_pixels.py", ["--steps", "5", "--ship-to", "X"],
              figures, tables={"bench_pixels.csv": pixels})
    row = assert_only_row_replaced(tmp_path, "bench_pixels.py")
    assert {k: row[k] for k in figures} == figures
    assert row["command"] == "python benchmarks/bench_pixels.py --steps 5"
    assert row["demo_set"] == "-"
    shipped = tables.read("bench_pixels.csv")
    assert [r["env"] for r in shipped] == [r["env"] for r in pixels]
    assert all(r["source"] == "rerun" and r["date"] and r["machine"] for r in shipped)
    assert "| `lopal/CarTrack-v0` | 1,000 | 1.00 |" in tables.bench_pixels()
    assert "pixel variant 1 steps/s" in tables.benchmarks()


def test_a_new_benchmark_is_appended_and_a_short_row_refused(benchmarks, tmp_path):
    ship = benchmarks("_ship")
    shutil.copy(RESULTS / "benchmarks.csv", tmp_path)
    ship.ship(tmp_path, "bench_new.py", [], {"headline": "h", "measured": "m", "baseline": "b"})
    assert rows(tmp_path / "benchmarks.csv")[-1]["benchmark"] == "bench_new.py"
    with pytest.raises(ValueError, match="columns"):
        ship.ship(tmp_path, "bench_new.py", [], {"headline": "h"})


def test_the_command_leaves_out_the_ship_options(benchmarks):
    ship = benchmarks("_ship")
    argv = ["--ship", "-K", "5", "--ship-to", "some dir", "--ship-to=other", "--repeats", "1"]
    assert (ship.command_line("bench_em.py", argv)
            == "python benchmarks/bench_em.py -K 5 --repeats 1")


def test_a_smoke_run_of_bench_em_ships_its_row(benchmarks, tables, tmp_path, capsys):
    bench_em = benchmarks("bench_em")
    assert bench_em.main(["-K", "5", "--repeats", "1", "--ship-to", str(tmp_path)]) == 0
    assert "shipped into" in capsys.readouterr().out
    row = assert_only_row_replaced(tmp_path, "bench_em.py")
    assert row["command"] == "python benchmarks/bench_em.py -K 5 --repeats 1"
    assert row["demo_set"] == demo_set_hash(lopal_envs.default_demos("lopal/CarTrack-v0"))
    assert row["headline"].startswith("batched EM ") and "K = 5 " in row["measured"]
    assert next(r for r in tables.read("benchmarks.csv") if r["benchmark"] == "bench_em.py")


def test_every_benchmark_script_takes_the_ship_options():
    for script in sorted((ROOT / "benchmarks").glob("bench_*.py")):
        text = script.read_text()
        assert "add_options(parser)" in text and "ship(folder, __file__" in text, script.name


def test_bench_suite_ships_the_suite_wall_against_its_tests_summed_time(
        benchmarks, tables, tmp_path, monkeypatch, capsys):
    bench_suite = benchmarks("bench_suite")
    xml = ('<testsuites><testsuite name="pytest">'
           '<testcase classname="tests.test_a" name="test_x" time="3.0"/>'
           '<testcase classname="tests.test_a" name="test_y" time="1.0"/>'
           '<testcase classname="tests.test_b" name="test_z[1]" time="0.5"/>'
           '</testsuite></testsuites>')

    def fake_pytest(argv, cwd):
        report = next(a for a in argv if a.startswith("--junitxml="))
        Path(report.split("=", 1)[1]).write_text(xml)
        return subprocess.CompletedProcess(argv, 0)

    (tmp_path / "r.xml").write_text(xml)
    assert bench_suite.test_times(tmp_path / "r.xml") == {
        "tests/test_a.py::test_x": 3.0, "tests/test_a.py::test_y": 1.0,
        "tests/test_b.py::test_z[1]": 0.5}
    monkeypatch.setattr(bench_suite.subprocess, "run", fake_pytest)
    clock = iter([10.0, 13.6])  # the suite's wall: 3.6 s
    monkeypatch.setattr(bench_suite.time, "perf_counter", lambda: next(clock))
    ticks = iter([(100, 200), (460, 600)])  # 360 of the 400 ticks the cores had: 90 %
    monkeypatch.setattr(bench_suite, "cpu_jiffies", lambda: next(ticks))
    assert bench_suite.main(["--top", "1", "--ship-to", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    # 4.5 s of tests over 2 workers: 2.25 s; 3.6 / 2.25 = 1.60x; the slowest is 67 %
    assert "wall / that = 1.60x" in out and "67 % of the summed time" in out
    assert "cores busy 90 % of the wall time" in out
    old, new = rows(RESULTS / "benchmarks.csv"), rows(tmp_path / "benchmarks.csv")
    others = [r for r in old if r["benchmark"] != "bench_suite.py"]
    assert [r for r in new if r["benchmark"] != "bench_suite.py"] == others
    row, = [r for r in new if r["benchmark"] == "bench_suite.py"]
    assert row["command"] == "python benchmarks/bench_suite.py --top 1"
    assert row["headline"] == ("default suite 4 s wall with -n 2 (1.60x its tests' summed "
                               "time / 2); the 1 slowest 67 % of it; cores busy 90 %")
    clock = iter([0.0, 3.6])
    monkeypatch.setattr(bench_suite, "cpu_jiffies", lambda: None)  # no /proc/stat
    assert bench_suite.main(["--top", "1"]) == 0
    assert "cores busy" not in capsys.readouterr().out
    monkeypatch.setattr(bench_suite.subprocess, "run",
                        lambda argv, cwd: subprocess.CompletedProcess(argv, 1))
    clock = iter([0.0, 1.0])
    assert bench_suite.main([]) == 1
