"""The leaderboard CSV: exact values, torn-row repair, clear errors, concurrent appends."""

import math
import multiprocessing

import numpy as np
import pytest
from filelock import FileLock

from lopal_envs.evaluation.leaderboard import (
    LeaderboardError,
    append_rows,
    existing_keys,
    format_value,
    parse_float,
    read_rows,
    write_csv,
)

COLUMNS = ["run", "i", "value", "note"]


def _row(run, i):
    return {"run": run, "i": i, "value": 1.0 / (i + 3), "note": f"{run}-{i}," + "x" * 3000}


def test_values_round_trip_exactly(tmp_path):
    rng = np.random.default_rng(0)
    values = list(rng.normal(size=20) * 10.0 ** rng.integers(-8, 8, size=20))
    rows = [{"run": "r", "i": i, "value": v, "note": "a,b \"quoted\"\nnext"}
            for i, v in enumerate(values)]
    append_rows(tmp_path / "lb.csv", rows, COLUMNS)
    back = read_rows(tmp_path / "lb.csv")
    assert [parse_float(r["value"]) for r in back] == values
    assert back[0]["note"] == 'a,b "quoted" next'  # one row is always one line
    assert existing_keys(tmp_path / "lb.csv", ["run", "i"]) == {("r", str(i)) for i in range(20)}


def test_format_value_conventions():
    assert format_value(True) == "1" and format_value(False) == "0"
    assert format_value(None) == "nan" and format_value(float("nan")) == "nan"
    assert format_value(np.float64(0.1)) == "0.1" and format_value(np.int64(3)) == "3"
    assert format_value({"b": 1, "a": [1, 2]}) == '{"a":[1,2],"b":1}'
    assert math.isnan(parse_float("")) and math.isnan(parse_float("abc"))


def test_missing_file_reads_empty(tmp_path):
    assert read_rows(tmp_path / "none.csv") == []


def test_torn_last_row_is_ignored_then_cut_off(tmp_path):
    path = tmp_path / "lb.csv"
    append_rows(path, [_row("a", 0), _row("a", 1)], COLUMNS)
    with open(path, "ab") as fh:  # a writer killed in the middle of a row
        fh.write(b"a,2,0.2,half a ro")
    assert [r["i"] for r in read_rows(path)] == ["0", "1"]
    append_rows(path, [_row("a", 2)], COLUMNS)
    rows = read_rows(path)
    assert [r["i"] for r in rows] == ["0", "1", "2"]
    assert rows[2]["note"].startswith("a-2,")
    assert path.read_bytes().count(b"\n") == 4  # header + 3 rows, nothing torn left


def test_torn_header_is_replaced(tmp_path):
    path = tmp_path / "lb.csv"
    path.write_bytes(b"run,i,va")
    append_rows(path, [_row("a", 0)], COLUMNS)
    assert [r["i"] for r in read_rows(path)] == ["0"]


def test_corrupt_and_mismatching_files_are_named(tmp_path):
    path = tmp_path / "lb.csv"
    append_rows(path, [_row("a", 0)], COLUMNS)
    with open(path, "a") as fh:
        fh.write("only,two\n")
    with pytest.raises(LeaderboardError, match=r"lb\.csv: line 3 has 2 fields"):
        read_rows(path)
    other = tmp_path / "other.csv"
    append_rows(other, [_row("a", 0)], COLUMNS)
    with pytest.raises(LeaderboardError, match="has columns"):
        append_rows(other, [{"x": 1}], ["x"])
    with pytest.raises(LeaderboardError, match="missing"):
        append_rows(other, [{"run": "a"}], COLUMNS)


def test_write_csv_replaces_whole_file(tmp_path):
    path = tmp_path / "s.csv"
    write_csv(path, [{"a": 1, "b": 0.5}], ["a", "b"])
    write_csv(path, [{"a": 2}], ["a", "b"])
    assert path.read_text() == "a,b\n2,nan\n"


def _append_many(path, run, n, barrier=None):
    if barrier is not None:
        barrier.wait()
    for i in range(n):
        append_rows(path, [_row(run, i)], COLUMNS)


def _context():
    # fork where there is one: the writers need no fresh interpreter, only their own pid
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("fork" if "fork" in methods else "spawn")


def test_an_append_waits_for_another_process_holding_the_lock(tmp_path):
    path = tmp_path / "lb.csv"
    lock = FileLock(str(path) + ".lock")
    with lock:
        writer = _context().Process(target=_append_many, args=(str(path), "w", 1))
        writer.start()
        writer.join(1.0)
        assert writer.is_alive() and not path.exists()  # blocked, nothing written
    writer.join(60)
    assert writer.exitcode == 0
    assert [r["run"] for r in read_rows(path)] == ["w"]


def test_concurrent_appends_leave_every_row_intact(tmp_path):
    path = tmp_path / "lb.csv"
    ctx = _context()
    n, runs = 60, ("p", "q", "r")
    barrier = ctx.Barrier(len(runs))
    procs = [ctx.Process(target=_append_many, args=(str(path), run, n, barrier))
             for run in runs]
    for p in procs:
        p.start()
    for p in procs:
        p.join(120)
        assert p.exitcode == 0
    rows = read_rows(path)
    assert len(rows) == n * len(runs)
    got = {(r["run"], int(r["i"])) for r in rows}
    assert got == {(run, i) for run in runs for i in range(n)}
    for r in rows:  # no row was interleaved with another
        assert r["note"] == _row(r["run"], int(r["i"]))["note"]
        assert parse_float(r["value"]) == 1.0 / (int(r["i"]) + 3)
