"""The threshold study's shipped result file (docs/quality.md's table is made from it by
scripts/make_tables.py, tested in tests/test_make_tables.py)."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_shipped_file_holds_every_method_of_every_unit_and_its_command(script):
    study = script("quality_threshold_study")
    rows = study.read_csv()
    assert study.CSV.parent == ROOT / "docs" / "results"
    units = {(r["track"], r["session"]) for r in rows}
    assert len(rows) == len(units) * len(study.METHODS)
    for unit in units:
        assert [r["method"] for r in rows if (r["track"], r["session"]) == unit] == list(
            study.METHODS)
    assert {r["command"] for r in rows} == {study.COMMAND}
    assert len((ROOT / "docs" / "quality.md").read_text().encode()) <= 8192


def test_study_methods_map_thresholds_to_pruning_of_one_minus_quality(script):
    study = script("quality_threshold_study")
    assert study._fit_params("p-gmr@0.8") == (
        "p-gmr", {"performance_source": "quality", "prune_threshold": 1.0 - 0.8})
    assert study._fit_params("lp-gmr+i") == ("lp-gmr+i", {"performance_source": "quality"})
