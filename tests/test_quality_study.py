"""The threshold study's shipped result: its docs table is generated from its CSV."""

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _study():
    spec = importlib.util.spec_from_file_location(
        "quality_threshold_study", ROOT / "scripts" / "quality_threshold_study.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_docs_table_is_regenerated_from_the_shipped_csv():
    study = _study()
    rows = study.read_csv()
    assert {r["method"] for r in rows} == set(study.METHODS)
    doc = (ROOT / "docs" / "quality.md").read_text()
    block = doc.split("<!-- quality-table -->\n")[1].split("\n<!-- /quality-table -->")[0]
    assert block == study.table(rows)
    assert len(doc.encode()) <= 8192
    header = (ROOT / "docs" / "quality_threshold.csv").read_text().splitlines()
    assert header[0].startswith("# lopal ") and "quality_threshold_study.py run" in header[1]


def test_study_methods_map_thresholds_to_pruning_of_one_minus_quality():
    study = _study()
    assert study._fit_params("p-gmr@0.8") == (
        "p-gmr", {"performance_source": "quality", "prune_threshold": 1.0 - 0.8})
    assert study._fit_params("lp-gmr+i") == ("lp-gmr+i", {"performance_source": "quality"})
