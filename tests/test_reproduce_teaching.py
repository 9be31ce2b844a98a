"""scripts/reproduce_teaching.py --ship: both conditions' means and claims as the shipped
files docs/teach_results.md's tables are made from (scripts/make_tables.py)."""

from pathlib import Path

import pytest

from lopal_envs.experiments.leaderboard import read_rows, write_csv

EFFORT = ("user_energy", "user_impulse", "user_force_sq_integral", "user_correction_time",
          "user_corrections", "user_peak_force")


def fake_run(out: Path, jobs, seed, extra) -> int:
    """What lopal-teach leaves in ``out``: two participants per mode; every figure of
    participant Pk in trial t is ``k + t`` (plus 10 without friction)."""
    shift = 10.0 if extra else 0.0
    rows = [{"mode": mode, "participant": f"P{k}", "trial": t, "demo_set": "d" * 16,
             "performance": 50.0 + shift + k + t,
             **{m: float("nan") if t == 0 else shift + k + t for m in EFFORT}}
            for mode in ("gc", "sa-gmr", "sa-p-gmr", "lopal") for k in (1, 2) for t in range(4)]
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "leaderboard.csv", rows, list(rows[0]))
    claims = [{"group": "energy", "claim": "user_energy (mean of trials): lopal < gc",
               "trial": "1-T", "median_low": 0.5, "median_high": 1.5, "r": -1.0,
               "p_value": 0.0078125, "holds": int(not extra)}]
    write_csv(out / "claims.csv", claims, list(claims[0]))
    return 0


def test_ship_writes_both_conditions_and_the_tables_read_them(tmp_path, monkeypatch, script):
    teaching, tables = script("reproduce_teaching"), script("make_tables")
    monkeypatch.setattr(teaching, "run", fake_run)
    monkeypatch.setattr(teaching, "RESULTS", tmp_path / "results")
    (tmp_path / "results").mkdir()
    assert teaching.main(["--jobs", "1", "--out", str(tmp_path / "runs"), "--ship"]) == 0
    protocol = read_rows(tmp_path / "results" / "teaching_protocol.csv")
    assert [(r["condition"], r["mode"]) for r in protocol][:2] == [("friction", "gc"),
                                                                   ("friction", "sa-gmr")]
    first = protocol[0]
    # P1 and P2: trial 0 performance 51 and 52; energy per participant mean of 1..3: 3, 4
    assert float(first["performance_t0"]) == 51.5 and float(first["energy_mean"]) == 3.5
    assert float(first["peak_force_t1"]) == 2.5 and first["participants"] == "2"
    assert first["source"] == "rerun" and first["demo_set"] == "d" * 16
    assert protocol[4]["command"].endswith("--env-kwarg joint_friction=false")
    claims = read_rows(tmp_path / "results" / "teaching_claims.csv")
    assert [(c["condition"], c["holds"]) for c in claims] == [("friction", "yes"),
                                                              ("no_friction", "no")]
    monkeypatch.setattr(tables, "RESULTS", tmp_path / "results")
    assert "| gc | 51.5 / 52.5 / 53.5 / 54.5 | 3.50 (3.50) |" in tables.teaching_protocol(
        "friction")
    assert "| no | 0.5 / 1.5, r -1.00, p 0.008 | **yes** |" in tables.teaching_claims()


def test_ship_takes_no_further_lopal_teach_options(capsys, script):
    with pytest.raises(SystemExit):
        script("reproduce_teaching").main(["--ship", "--", "--trials", "1"])
    assert "--ship runs the default protocol only" in capsys.readouterr().err
