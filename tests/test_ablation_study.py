"""scripts/ablation_study.py on the one runner: variants keyed by the parameters each
method uses, resumed, summarised."""

import pytest

from lopal_envs.experiments.leaderboard import read_rows


def test_a_variant_changes_only_the_methods_whose_parameters_it_changes(script):
    ablation = script("ablation_study")
    start = ablation.variant_config("start", (7, 10.0), 1, 1, 0)
    cutoff = ablation.variant_config("start+cutoff-1", (7, 10.0), 1, 1, 0)
    assert cutoff.methods == ("lp-gmr+i",)
    assert cutoff.method_params["lp-gmr+i"]["cutoff_hz"] == 1.0
    # GMR ignores eq. 3 and the low-pass: its parameters (its key) do not name them
    assert "eq3" not in start.method_params["gmr"]
    assert "cutoff_hz" not in start.method_params["p-gmr"]
    # the env's own DS gain wins over Table I's arm gain: not passed as a policy param
    assert "k_ds_translation" not in start.policy_params["lp-gmr+i"]
    assert start.policy_params["gmr"]["search_window"] == "auto"


def test_runs_resumes_and_summarises_on_the_default_track(tmp_path, capsys, script):
    ablation = script("ablation_study")
    argv = ["--out", str(tmp_path), "--sessions", "1", "--max-demos", "1",
            "--variants", "start", "start+eq3-clip", "--tracks", "default"]
    assert ablation.main(argv) == 0
    rows = read_rows(tmp_path / "leaderboard.csv")
    # start: 4 methods; eq3-clip changes LP-GMR and LP-GMR+I only: 2 more rows
    assert len(rows) == 6
    summary = (tmp_path / "summary.md").read_text()
    lines = [ln for ln in summary.splitlines() if ln.startswith("| start")]
    assert len(lines) == 2 and all(ln.count(" / ") >= 4 for ln in lines)
    assert ablation.main(argv) == 0  # everything done: nothing recomputed
    assert len(read_rows(tmp_path / "leaderboard.csv")) == 6


def test_ship_writes_the_held_out_file_the_docs_table_is_made_from(tmp_path, monkeypatch,
                                                                   script):
    """--ship's file: the default variant's held-out means per method and size, LP-GMR+I
    against the best other, the per-track demo-set hashes; make_tables renders it."""
    ablation = script("ablation_study")
    tracks = ((7, 10.0), (101, 8.0), (102, 9.0))
    offset = {"gmr": 0.08, "p-gmr": 0.04, "lp-gmr": 0.05, "lp-gmr+i": 0.01}
    table = {("default", "held-out", m, n): [(((t, w), s), offset[m] + 0.001 * s,
                                               offset[m] + 0.002 * s + 0.001 * t, True)
                                              for t, w in tracks[1:] for s in range(3)]
             for m in ablation.ALL for n in range(1, 6)}
    demo_sets = {101: "a" * 16, 102: "b" * 16}
    monkeypatch.setattr(ablation, "collect", lambda *args: (table, demo_sets))
    results = tmp_path / "results"
    results.mkdir()
    command = "python scripts/ablation_study.py --out runs/h --variants default"
    assert ablation.ship(tmp_path, tracks, 3, 5, 0, command, results / "heldout.csv") == 20
    rows = read_rows(results / "heldout.csv")
    ours = [r for r in rows if r["method"] == "lp-gmr+i"]
    assert {r["best_other"] for r in ours} == {"p-gmr"}
    assert float(ours[0]["closed_minus_best_other"]) == pytest.approx(-0.03)
    assert all(r["source"] == "rerun" and r["command"] == command
               and r["demo_set"] == f"101:{'a' * 16} 102:{'b' * 16}" for r in rows)
    tables = script("make_tables")
    monkeypatch.setattr(tables, "RESULTS", results)
    text = tables.heldout()
    assert "| 1 | 6 (tracks 101, 102) |" in text and "-0.030 vs P-GMR (p = 0.031)" in text


def test_a_shipped_variant_pairs_the_methods_it_changes_with_the_defaults(tmp_path,
                                                                          monkeypatch, script):
    """--ship-variant default+s-min-0.2: LP-GMR and LP-GMR+I (what s_min changes) are
    paired by (track, session) with their rows at the defaults; GMR, P-GMR are not."""
    ablation = script("ablation_study")
    tracks = ((101, 8.0), (102, 9.0))
    variant = "default+s-min-0.2"
    assert ablation.VARIANTS[variant][2] == ("lp-gmr", "lp-gmr+i")

    def units(variant_shift, m):  # the variant completes the laps of sessions 0 and 1 only
        return [(((t, w), s), 0.01, 0.02 + 0.01 * s + variant_shift * (s + 1),
                 variant_shift == 0 or s < 2) for t, w in tracks for s in range(4)]

    table = {}
    for n in range(1, 6):
        for m in ablation.ALL:
            table["default", "held-out", m, n] = units(0.0, m)
            table[variant, "held-out", m, n] = units(-0.001 if m in ("lp-gmr", "lp-gmr+i")
                                                     else 0.0, m)
    monkeypatch.setattr(ablation, "collect", lambda out, variants, *a: (
        {k: v for k, v in table.items() if k[0] in variants}, {101: "a" * 16, 102: "b" * 16}))
    results = tmp_path / "results"
    results.mkdir()
    path = results / "heldout_s_min.csv"
    assert ablation.ship(tmp_path, tracks, 4, 5, 0, "cmd", path, variant) == 20
    rows = {(r["method"], r["n_demos"]): r for r in read_rows(path)}
    # the variant lowers every pair by 0.001 (s + 1): mean -0.0025 over the 8 pairs
    for m in ("lp-gmr", "lp-gmr+i"):
        assert float(rows[m, "1"]["closed_minus_default"]) == pytest.approx(-0.0025)
        assert float(rows[m, "1"]["p_value_vs_default"]) < 0.05  # 8 of 8 pairs lower
        assert float(rows[m, "1"]["completed"]) == 0.5
        assert float(rows[m, "1"]["completed_default"]) == 1.0
    assert rows["gmr", "1"]["closed_minus_default"] == ""
    assert rows["p-gmr", "1"]["p_value_vs_default"] == ""
    tables = script("make_tables")
    monkeypatch.setattr(tables, "RESULTS", results)
    text = tables.heldout("heldout_s_min.csv")
    assert "LP-GMR+I minus the defaults' LP-GMR+I" in text and "-0.0025 (p = 0.0078); laps 50% against 100%" in text
