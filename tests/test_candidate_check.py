"""scripts/candidate_check.py: which candidate it checks, and how the teaching check pairs
the participants."""

import csv
import subprocess

import pytest


def test_the_candidate_is_the_params_given_else_030s(script):
    check = script("candidate_check")
    parser = check.OneLineParser()
    assert check.candidate_params(parser, []) == check.CANDIDATE
    assert check.candidate_params(parser, [("s_min", 0.2)]) == {"s_min": 0.2}
    with pytest.raises(SystemExit):
        check.candidate_params(parser, [("s_mim", 0.2)])  # a typo is named, not run
    with pytest.raises(SystemExit):
        check.candidate_params(parser, [("l_th", 0.9)])  # the default itself
    # a policy parameter goes to the benchmark variant's policy, a fit one to its fit
    study = check.benchmark({"s_min": 0.2, "l_th": 0.95})
    default, candidate = study.variants
    assert default.params == {} and default.policy == {}
    assert candidate.params == {"l_th": 0.95} and candidate.policy == {"s_min": 0.2}


def test_the_teaching_check_pairs_each_trial_over_the_participants(script, tmp_path,
                                                                   monkeypatch):
    check = script("candidate_check")
    participants = [f"P{i}" for i in range(1, 9)]
    commands = []

    def fake_teach(cmd, check):  # lopal-teach's rows: the candidate 1 point higher
        commands.append(cmd)
        folder = tmp_path / cmd[cmd.index("--out") + 1]
        folder.mkdir(parents=True)
        lift = 1.0 if "--param" in cmd else 0.0
        given = [a for a in cmd[cmd.index("--participants") + 1:] if a.startswith("P")]
        with open(folder / "leaderboard.csv", "w", newline="") as fh:
            rows = csv.DictWriter(fh, ["participant", "trial", "performance"])
            rows.writeheader()
            for i, p in enumerate(given):
                for trial in (0, 1, 2):
                    rows.writerow({"participant": p, "trial": trial,
                                   "performance": 50 + i + trial + lift})
        return subprocess.CompletedProcess(cmd, 0)

    monkeypatch.setattr(check.subprocess, "run", fake_teach)
    rows = check.teaching_rows(tmp_path / "out", {"s_min": 0.2}, participants)
    assert [c[c.index("--participants") + 1:c.index("--participants") + 9]
            for c in commands] == [participants] * 2
    assert "lp-gmr+i.s_min=0.2" in commands[1] and "--param" not in commands[0]
    assert [r["metric"] for r in rows] == ["after trial 0", "after trial 1", "after trial 2"]
    first = rows[0]
    assert first["check"] == "teaching, lopal mode, P1-P8 (autonomous %)"
    assert first["default"] == pytest.approx(53.5) and first["candidate"] == pytest.approx(54.5)
    assert first["pairs"] == 8 and first["p_value"] == pytest.approx(0.0078125)  # 8 of 8 higher
    few = check.teaching_rows(tmp_path / "few", {"s_min": 0.2}, participants[:4])
    assert few[0]["check"] == "teaching, lopal mode, P1-P4 (autonomous %)"
    assert few[0]["pairs"] == 4 and few[0]["p_value"] == ""  # 4 pairs: no p < 0.05 possible


def test_participant_ranges(script):
    check = script("candidate_check")
    assert check.participant_range(["P3", "P1", "P2"]) == "P1-P3"
    assert check.participant_range(["P1", "P3"]) == "P1, P3"


def test_a_failed_teaching_run_is_one_line_and_ships_nothing(script, tmp_path, monkeypatch,
                                                             capsys):
    check = script("candidate_check")

    def failing_teach(cmd, check):
        raise subprocess.CalledProcessError(1, cmd)

    monkeypatch.setattr(check.subprocess, "run", failing_teach)
    shipped = tmp_path / "teaching_s_min.csv"
    argv = ["--out", str(tmp_path / "out"), "--param", "s_min=0.2", "--checks", "teaching",
            "--ship-to", str(shipped)]
    assert check.main(argv) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "lopal-teach failed (exit 1)" in err
    assert not shipped.exists()
    with pytest.raises(SystemExit):  # a value lopal-teach would refuse: before any run
        check.main([*argv[:3], "s_min=2", *argv[4:]])
    assert "s_min must lie in [0, 1], got 2" in capsys.readouterr().err
