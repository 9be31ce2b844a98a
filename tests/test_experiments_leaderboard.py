"""The leaderboard CSV: exact values, torn-row repair, clear errors, exactly-once appends."""

import math
import multiprocessing
import time

import numpy as np
import pytest
from filelock import FileLock

from lopal_envs.experiments.leaderboard import (
    Leaderboard,
    LeaderboardError,
    Schema,
    format_value,
    parse_float,
    read_rows,
    write_csv,
)

COLUMNS = ["run", "i", "value", "note"]
KEYS = ["run", "i"]


def _board(path, **kwargs):
    return Leaderboard(path, COLUMNS, KEYS, **kwargs)


def _row(run, i, value=None):
    return {"run": run, "i": i, "value": 1.0 / (i + 3) if value is None else value,
            "note": f"{run}-{i}," + "x" * 3000}


def test_values_round_trip_exactly(tmp_path):
    rng = np.random.default_rng(0)
    values = list(rng.normal(size=20) * 10.0 ** rng.integers(-8, 8, size=20))
    rows = [{"run": "r", "i": i, "value": v, "note": "a,b \"quoted\"\nnext"}
            for i, v in enumerate(values)]
    board = _board(tmp_path / "lb.csv")
    assert board.append(rows) == 20
    back = read_rows(tmp_path / "lb.csv")
    assert [parse_float(r["value"]) for r in back] == values
    assert back[0]["note"] == 'a,b "quoted" next'  # one row is always one line
    assert _board(tmp_path / "lb.csv").keys() == {("r", str(i)) for i in range(20)}


def test_a_key_already_in_the_file_is_not_written_again(tmp_path):
    path = tmp_path / "lb.csv"
    first, second = _board(path), _board(path)  # two writers, each with its own index
    assert first.append([_row("a", 0), _row("a", 1)]) == 2
    # the second writer has never looked at the file: the append re-reads it under the lock
    assert second.append([_row("a", 1, value=9.0), _row("a", 2)]) == 1
    assert first.append([_row("a", 2), _row("a", 2), _row("a", 3)]) == 1
    rows = read_rows(path)
    assert [(r["i"], r["value"]) for r in rows] == [
        ("0", format_value(1 / 3)), ("1", format_value(1 / 4)), ("2", format_value(1 / 5)),
        ("3", format_value(1 / 6))]


def test_format_value_conventions():
    assert format_value(True) == "1" and format_value(False) == "0"
    assert format_value(None) == "nan" and format_value(float("nan")) == "nan"
    assert format_value(np.float64(0.1)) == "0.1" and format_value(np.int64(3)) == "3"
    assert format_value({"b": 1, "a": [1, 2]}) == '{"a":[1,2],"b":1}'
    assert math.isnan(parse_float("")) and math.isnan(parse_float("abc"))


def test_missing_file_reads_empty(tmp_path):
    assert read_rows(tmp_path / "none.csv") == []
    assert _board(tmp_path / "none.csv").keys() == set()


def test_torn_last_row_is_ignored_then_cut_off(tmp_path):
    path = tmp_path / "lb.csv"
    board = _board(path)
    board.append([_row("a", 0), _row("a", 1)])
    with open(path, "ab") as fh:  # a writer killed in the middle of a row
        fh.write(b"a,2,0.2,half a ro")
    assert [r["i"] for r in read_rows(path)] == ["0", "1"]
    assert board.keys() == {("a", "0"), ("a", "1")}
    board.append([_row("a", 2)])
    rows = read_rows(path)
    assert [r["i"] for r in rows] == ["0", "1", "2"]
    assert rows[2]["note"].startswith("a-2,")
    assert path.read_bytes().count(b"\n") == 4  # header + 3 rows, nothing torn left


def test_torn_header_is_replaced(tmp_path):
    path = tmp_path / "lb.csv"
    path.write_bytes(b"run,i,va")
    _board(path).append([_row("a", 0)])
    assert [r["i"] for r in read_rows(path)] == ["0"]


def test_corrupt_mismatching_and_misplaced_files_are_named(tmp_path):
    path = tmp_path / "lb.csv"
    _board(path).append([_row("a", 0)])
    with open(path, "a") as fh:
        fh.write("only,two\n")
    with pytest.raises(LeaderboardError, match=r"lb\.csv: line 3 has 2 fields"):
        read_rows(path)
    with pytest.raises(LeaderboardError, match=r"lb\.csv: a line has 2 fields"):
        _board(path).keys()
    other = tmp_path / "other.csv"
    _board(other).append([_row("a", 0)])
    with pytest.raises(LeaderboardError, match="has columns"):
        Leaderboard(other, ["x"], ["x"]).append([{"x": 1}])
    with pytest.raises(LeaderboardError, match="missing"):
        _board(other).append([{"run": "a"}])
    folder = tmp_path / "folder.csv"
    folder.mkdir()
    with pytest.raises(LeaderboardError, match="folder.csv: is not a file"):
        _board(folder)
    with pytest.raises(LeaderboardError, match="is not a file"):
        read_rows(folder)


def test_schema_takes_its_metrics_from_the_registry():
    schema = Schema.for_study("rlpd", ("env", "seed"))
    assert schema.columns[:2] == ["env", "seed"]
    assert "episodes_to_penalty_free" in schema.metric_columns
    assert schema.columns[-3:] == ["lopal_version", "platform", "timestamp"]
    with pytest.raises(KeyError, match="no metric is declared for study 'nope'"):
        Schema.for_study("nope", ())


def test_write_csv_replaces_whole_file(tmp_path):
    path = tmp_path / "s.csv"
    write_csv(path, [{"a": 1, "b": 0.5}], ["a", "b"])
    write_csv(path, [{"a": 2}], ["a", "b"])
    assert path.read_text() == "a,b\n2,nan\n"


def _append_many(path, run, n, barrier=None, same_keys=False):
    if barrier is not None:
        barrier.wait()
    board = _board(path)
    for i in range(n):
        board.append([_row("shared" if same_keys else run, i)])


def _context():
    # fork where there is one: the writers need no fresh interpreter, only their own pid
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("fork" if "fork" in methods else "spawn")


def _hold_lock(path, seconds, ready):
    with FileLock(str(path) + ".lock"):
        ready.set()
        time.sleep(seconds)


def test_a_lock_wait_that_times_out_is_retried_and_the_rows_kept(tmp_path):
    path = tmp_path / "lb.csv"
    ctx = _context()
    ready = ctx.Event()
    holder = ctx.Process(target=_hold_lock, args=(str(path), 1.0, ready))
    holder.start()
    assert ready.wait(30)
    waits = []
    board = _board(path, lock_timeout=0.2, on_wait=waits.append)
    start = time.monotonic()
    assert board.append([_row("a", 0)]) == 1  # the holder is alive: waits, then writes
    assert time.monotonic() - start >= 0.6
    assert len(waits) >= 2 and "held by another process" in waits[0]
    holder.join(30)
    assert [r["i"] for r in read_rows(path)] == ["0"]


@pytest.mark.parametrize("same_keys", [False, True])
def test_concurrent_appends_write_every_row_once_and_intact(tmp_path, same_keys):
    path = tmp_path / "lb.csv"
    ctx = _context()
    n, runs = 60, ("p", "q", "r")
    barrier = ctx.Barrier(len(runs))
    procs = [ctx.Process(target=_append_many, args=(str(path), run, n, barrier, same_keys))
             for run in runs]
    for p in procs:
        p.start()
    for p in procs:
        p.join(120)
        assert p.exitcode == 0
    rows = read_rows(path)
    expected = {("shared", i) for i in range(n)} if same_keys else \
        {(run, i) for run in runs for i in range(n)}
    assert len(rows) == len(expected)
    assert {(r["run"], int(r["i"])) for r in rows} == expected
    for r in rows:  # no row was interleaved with another
        assert r["note"] == _row(r["run"], int(r["i"]))["note"]
        assert parse_float(r["value"]) == 1.0 / (int(r["i"]) + 3)
