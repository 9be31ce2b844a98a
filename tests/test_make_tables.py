"""The results tables of README.md and docs/ are the ones scripts/make_tables.py makes from
the CSVs shipped in docs/results/ (rerun or transcribed, each row saying which)."""

import csv
import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def tables():
    spec = importlib.util.spec_from_file_location("make_tables", ROOT / "scripts" / "make_tables.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_doc_table_is_regenerated_from_the_shipped_results(tables):
    assert tables.stale() == [], "stale tables: python scripts/make_tables.py"


def test_every_table_is_shown_and_every_results_file_used(tables):
    assert tables.used_tables() == set(tables.TABLES)
    read = set()
    original = tables.read

    def spy(name):
        read.add(name)
        return original(name)

    tables.read = spy
    try:
        for make in tables.TABLES.values():
            make()
    finally:
        tables.read = original
    assert read == {p.name for p in (ROOT / "docs" / "results").glob("*.csv")}


def test_every_result_row_carries_its_provenance(tables):
    for path in sorted((ROOT / "docs" / "results").glob("*.csv")):
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
        assert rows, path.name
        for row in rows:
            for column in tables.META:
                assert row[column].strip(), f"{path.name}: empty {column}"
            assert row["source"] == "rerun" or row["source"].startswith("transcribed from "), (
                f"{path.name}: source must be 'rerun' or 'transcribed from <doc> (...)'")
        assert path.stat().st_size < 64 * 1024, f"{path.name} is not small"


def test_check_names_the_stale_doc_and_rewriting_fixes_it(tables, tmp_path, monkeypatch, capsys):
    doc = tmp_path / "page.md"
    doc.write_text("intro\n<!-- table:rlpd -->\n| stale |\n<!-- /table -->\n"
                   "<!-- table:pipe_lfd -->\n<!-- /table -->\nend\n")
    monkeypatch.setattr(tables, "docs", lambda: [doc])
    assert tables.main(["--check"]) == 1
    assert "page.md: stale" in capsys.readouterr().err
    assert tables.main([]) == 0
    text = doc.read_text()
    assert text.startswith("intro\n<!-- table:rlpd -->\n| seed |") and text.endswith("end\n")
    assert f"<!-- table:pipe_lfd -->\n{tables.pipe_lfd()}\n<!-- /table -->" in text
    assert tables.main(["--check"]) == 0


def test_an_unknown_table_name_is_refused(tables):
    with pytest.raises(KeyError, match="unknown table nope"):
        tables.sync("<!-- table:nope -->\n<!-- /table -->\n")
