"""The scripts that write a shipped results file from a run: scripts/pipe_lfd.py (the
pipe's LfD protocol), scripts/reproduce_car_figure.py (the car protocol) and
scripts/teaching_check.py (the normalisation teaching checks), on hand-made run outputs;
their shared --ship step (provenance.ship_result, git_revision)."""

import csv
import json
import subprocess
from pathlib import Path

import pytest

import lopal
from lopal_envs.experiments.leaderboard import read_rows, write_csv
from lopal_envs.experiments.provenance import git_revision, ship_result


def test_pipe_lfd_ship_keeps_the_traced_metric_in_method_order(script, tmp_path):
    pipe_lfd = script("pipe_lfd")
    out = tmp_path / "run"
    out.mkdir()
    summary = [{"method": m, "n_demos": n, "metric": metric, "n": 6, "mean": value}
               for n in (2, 1) for m in ("lp-gmr+i", "gmr")
               for metric, value in (("rollout_traced_without_penalty", 10 * n + len(m)),
                                     ("ref_penalty_path_fraction", 0.5))]
    write_csv(out / "summary.csv", summary, list(summary[0]))
    write_csv(out / "leaderboard.csv", [{"demo_set": "b" * 16}, {"demo_set": "a" * 16}],
              ["demo_set"])
    path = tmp_path / "pipe_lfd.csv"
    assert pipe_lfd.ship(out, "python scripts/pipe_lfd.py --out X", path) == 4
    rows = read_rows(path)
    assert [(r["n_demos"], r["method"]) for r in rows] == [
        ("1", "gmr"), ("1", "lp-gmr+i"), ("2", "gmr"), ("2", "lp-gmr+i")]
    assert [float(r["traced_without_penalty"]) for r in rows] == [13, 18, 23, 28]
    assert rows[0]["demo_set"] == f"{'a' * 16} {'b' * 16}" and rows[0]["datasets"] == "6"
    assert rows[0]["toolkit_version"] == lopal.__version__ and rows[0]["source"] == "rerun"



def test_car_figure_ship_names_each_column_once_in_order(script, tmp_path):
    car = script("reproduce_car_figure")
    out = tmp_path / "run"
    out.mkdir()
    summary = [{"method": m, "n_demos": n, "metric": metric, "mean": value}
               for n in (2, 1) for m in ("lp-gmr", "gmr")
               for metric, value in (("ref_penalty_path_fraction", 0.1 * n),
                                     ("demo_penalty_path_fraction_mean", 0.5),
                                     ("rollout_completed", "nan"), ("fit_time_s", 1.0))]
    write_csv(out / "summary.csv", summary, list(summary[0]))
    write_csv(out / "leaderboard.csv", [{"demo_set": "c" * 16}], ["demo_set"])
    path = tmp_path / "car_protocol.csv"
    # per n: the two methods and the demos' mean once (not per method); the closed loop
    # that did not run and metrics the table does not show are left out
    assert car.ship(out, 50, "python scripts/reproduce_car_figure.py", path) == 6
    rows = read_rows(path)
    assert [(r["n_demos"], r["column"]) for r in rows] == [
        ("1", "demos_mean"), ("1", "gmr"), ("1", "lp-gmr"),
        ("2", "demos_mean"), ("2", "gmr"), ("2", "lp-gmr")]
    assert float(rows[-1]["value"]) == pytest.approx(0.2) and rows[0]["sessions"] == "50"
    assert rows[0]["demo_set"] == "c" * 16 and rows[0]["source"] == "rerun"
    assert rows[0]["code"] == git_revision(Path(car.__file__).parent) != ""


def test_ship_result_records_the_command_without_its_ship_options(tmp_path, capsys):
    made, shipped = tmp_path / "made.png", tmp_path / "shipped.png"
    made.write_bytes(b"new plot")
    shipped.write_bytes(b"old plot")
    written = {}

    def write(path, command):
        written.update(path=path, command=command)
        return 3

    ship_result("python scripts/x.py", ["--jobs", "2", "--ship-to", "A.csv", "--ship",
                                        "--ship-to=B.csv", "--", "--preset", "paper"],
                tmp_path / "x.csv", write, figure=(made, shipped))
    assert written == {"path": tmp_path / "x.csv",
                       "command": "python scripts/x.py --jobs 2 -- --preset paper"}
    assert shipped.read_bytes() == b"new plot"
    assert capsys.readouterr().out.splitlines() == [
        f"wrote 3 rows to {tmp_path / 'x.csv'}", f"copied the run's figure to {shipped}"]


def test_git_revision_is_the_checkouts_commit_or_unknown(tmp_path):
    here = subprocess.run(["git", "log", "-1", "--format=%h"], capture_output=True,
                          text=True, cwd=Path(__file__).parent)
    if here.returncode == 0:
        assert git_revision(Path(__file__).parent) == here.stdout.strip()
    assert git_revision(tmp_path) == "unknown"  # no checkout there


def test_pipe_lfd_refuses_a_bad_jobs_in_one_line(script, capsys):
    with pytest.raises(SystemExit):
        script("pipe_lfd").main(["--jobs", "0"])
    assert "--jobs: expected a positive integer, got 0" in capsys.readouterr().err


def test_teaching_check_means_and_spreads_over_the_participants(script, tmp_path,
                                                                monkeypatch):
    check = script("teaching_check")
    calls = []

    def fake_teach(argv):
        """lopal-teach's leaderboard: participant Pk scores 10 k + trial (+ 1 frictionless)."""
        calls.append(argv)
        out = Path(argv[argv.index("--out") + 1])
        out.mkdir(parents=True)
        shift = 1.0 if "joint_friction=false" in argv else 0.0
        rows = [{"participant": f"P{k}", "trial": t, "demo_set": "c" * 16,
                 "performance": 10 * k + t + shift} for k in (1, 2) for t in (0, 1, 2)]
        write_csv(out / "leaderboard.csv", rows, list(rows[0]))
        return subprocess.CompletedProcess(argv, 0)

    monkeypatch.setattr(check.subprocess, "run", fake_teach)
    monkeypatch.setattr(check, "RESULTS", tmp_path)
    monkeypatch.chdir(tmp_path)
    assert check.main(["--out", "runs", "--jobs", "1", "--frictionless"]) == 0
    with open(tmp_path / "teaching_frictionless.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["normalize"], r["eq3"], r["n_components"], r["trial"]) for r in rows] == [
        (n, e, str(k), str(t)) for n, e, k in check.FRICTIONLESS_SETTINGS for t in (0, 1, 2)]
    # P1, P2 after trial 1: 12 and 22 -> mean 17, population std 5
    assert (float(rows[1]["performance_mean"]), float(rows[1]["performance_std"])) == (17, 5)
    assert rows[0]["command"].startswith("lopal-teach --modes lopal --participants P1")
    assert "joint_friction=false" in rows[0]["command"] and rows[0]["demo_set"] == "c" * 16
    assert all("lp-gmr+i.normalize=range" in " ".join(c) or "lp-gmr+i.normalize=all" in
               " ".join(c) for c in calls) and len(calls) == 2
    assert "lp-gmr+i.n_components=30" in check.teach_arguments("range", "widen", 30, False)
    assert not any("n_components" in a for a in check.teach_arguments("all", "widen", "auto",
                                                                       False))


def test_teaching_check_stops_at_a_failed_run_and_leaves_the_shipped_file(script, tmp_path,
                                                                         monkeypatch, capsys):
    check = script("teaching_check")
    shipped = tmp_path / "teaching_check.csv"
    shipped.write_text("as before\n")
    monkeypatch.setattr(check, "RESULTS", tmp_path)
    monkeypatch.setattr(check.subprocess, "run",
                        lambda argv: subprocess.CompletedProcess(argv, 2))
    assert check.main(["--out", str(tmp_path / "runs")]) == 2
    assert "lopal-teach failed for ('all', 'widen', 'auto') (exit 2)" in capsys.readouterr().err
    assert shipped.read_text() == "as before\n"
    (tmp_path / "file").write_text("")
    with pytest.raises(SystemExit):
        check.main(["--out", str(tmp_path / "file")])
    assert "--out" in capsys.readouterr().err


@pytest.mark.parametrize("name, argv", [("reproduce_car_figure", ["--sessions", "0"]),
                                        ("reproduce_car_figure", ["--jobs", "-1"])])
def test_car_figure_refuses_a_count_below_one(script, capsys, name, argv):
    with pytest.raises(SystemExit):
        script(name).main(argv)
    assert f"{argv[0]}: expected a positive integer, got {argv[1]}" in capsys.readouterr().err


def _seeds_run(tmp_path, seeds):
    """A ``lopal-train-rlpd --seeds`` folder as the script reads it: the leaderboard's
    rows and each seed's config.json (as the run writes it)."""
    from lopal_baselines.rlpd.cli import build_parser
    from lopal_baselines.rlpd.run import config

    run = tmp_path / "seeds"
    rows = []
    for seed, first in seeds.items():
        folder = run / f"seed_{seed}"
        folder.mkdir(parents=True)
        args = build_parser().parse_args([
            "--out", str(folder), "--seed", str(seed), "--steps", "150000",
            "--env-kwargs", '{"reward": "legacy", "terminate_on_penalty": true}',
            "--stop-at-penalty-free", "--net-arch", "64", "64"])
        args.demos = str(Path(__file__).resolve().parents[1] / "lopal_envs/data/car_default")
        (folder / "config.json").write_text(json.dumps(config(args)))
        if first:  # the last checkpoint's state, as the run writes it
            step = folder / "checkpoints" / f"step_{first[1]:09d}"
            step.mkdir(parents=True)
            (step / "state.json").write_text(json.dumps({"trainer": {"train_time_s": 3000.0}}))
            (folder / "checkpoints" / "latest").write_text(step.name)
        rows.append({"seed": seed, "episodes_to_penalty_free": first[0] if first else "nan",
                     "steps_to_penalty_free": first[1] if first else "nan",
                     "steps": first[1] if first else 150000, "demo_set": "d" * 16,
                     "lopal_version": "9.9.9"})
    write_csv(run / "leaderboard.csv", rows, list(rows[0]))
    return run


def test_rlpd_seeds_table_merges_the_runs_seeds_into_the_shipped_rows(script, tmp_path,
                                                                       capsys):
    table = script("rlpd_seeds_table")
    run = _seeds_run(tmp_path, {3: (25, 70000), 2: (31, 80500), 4: None})
    shipped = tmp_path / "rlpd.csv"
    write_csv(shipped, [{"seed": s, "episode": 1, "env_steps": 1, "budget_steps": 1,
                         "wall_min": 1, "toolkit_version": "0.2.0", "demo_set": "x",
                         "command": "old", "source": "transcribed"} for s in (0, 1, 2)],
              table.COLUMNS)
    assert table.main(["--run", str(run), "--ship-to", str(shipped)]) == 0
    assert "seed 4: no penalty-free complete episode in 150000 steps" in capsys.readouterr().err
    rows = read_rows(shipped)
    assert [r["seed"] for r in rows] == ["0", "1", "2", "3"]
    assert [r["source"] for r in rows] == ["transcribed", "transcribed", "rerun", "rerun"]
    two = rows[2]  # seed 2's old row replaced by the run's
    assert (two["episode"], two["env_steps"], two["budget_steps"], two["wall_min"]) == (
        "31", "80500", "80500", "50")
    assert two["toolkit_version"] == "9.9.9" and two["demo_set"] == "d" * 16
    # the seed's own command: its non-default options, the demos relative to the checkout
    assert two["command"] == (
        "lopal-train-rlpd --env-kwargs '{\"reward\": \"legacy\", \"terminate_on_penalty\": "
        "true}' --demos lopal_envs/data/car_default --steps 150000 --stop-at-penalty-free "
        "--seed 2")


def test_rlpd_seeds_table_refuses_a_folder_without_seeds(script, tmp_path, capsys):
    with pytest.raises(SystemExit):
        script("rlpd_seeds_table").main(["--run", str(tmp_path)])
    assert "holds no leaderboard.csv" in capsys.readouterr().err
