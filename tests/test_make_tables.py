"""The results tables of README.md and docs/ are the ones scripts/make_tables.py makes from
the CSVs shipped in docs/results/ (rerun or transcribed, each row saying which)."""

import csv
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def tables(script):
    return script("make_tables")


def test_every_doc_table_is_regenerated_from_the_shipped_results(tables):
    assert tables.stale() == [], "stale tables: python scripts/make_tables.py"


def files_read(tables) -> dict:
    """The results files each table reads, by table name."""
    read: dict = {}
    original = tables.read
    for table, make in tables.TABLES.items():
        def spy(name, table=table):
            read.setdefault(table, set()).add(name)
            return original(name)

        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(tables, "read", spy)
            make()
    return read


def test_every_table_is_shown_and_every_results_file_used(tables):
    assert tables.used_tables() == set(tables.TABLES)
    used = set().union(*files_read(tables).values())
    assert used == {p.name for p in (ROOT / "docs" / "results").glob("*.csv")}


#: per results file, a figure its table shows: (column, value put in its first row)
CHANGED_FIGURE = {
    "bench_pixels.csv": ("steps_per_s", "1"),
    "bench_render.csv": ("wall_pct", "1"),
    "bench_rlpd.csv": ("steps_per_s", "1"),
    "bench_rlpd_breakdown.csv": ("share_pct", "1"),
    "benchmarks.csv": ("headline", "changed"),
    "car_protocol.csv": ("value", "0.5"),
    "car_reward.csv": ("steps", "1"),
    "heldout.csv": ("ref", "0.5"),
    "heldout_normalize_range.csv": ("ref", "0.5"),
    "heldout_candidate.csv": ("ref", "0.5"),
    "heldout_lofo_pick.csv": ("ref", "0.5"),
    "heldout_s_min.csv": ("ref", "0.5"),
    "candidate_check.csv": ("default", "0.5"),
    "car_protocol_normalize_range.csv": ("value", "0.5"),
    "paper_preset.csv": ("value", "0.5"),
    "normalize_check.csv": ("all", "0.5"),
    "pipe_lfd.csv": ("traced_without_penalty", "50"),
    "pipe_lfd_030.csv": ("traced_without_penalty", "50"),
    "pipe_lfd_candidate.csv": ("traced_without_penalty", "50"),
    "pipe_lfd_s_min.csv": ("traced_without_penalty", "50"),
    "quality_threshold.csv": ("ref_penalty_path_fraction", "0.5"),
    "rlpd.csv": ("episode", "99"),
    "rlpd_closed_loop.csv": ("lap_time_min_s", "1"),
    "sb3_ppo.csv": ("first_training_lap_steps", "1"),
    "sb3_tuning.csv": ("outcome", "changed"),
    "teaching_claims.csv": ("median_low", "9"),
    "teaching_protocol.csv": ("performance_t0", "9"),
    "teaching_protocol_030.csv": ("performance_t0", "9"),
    "tlfsd_car.csv": ("path_m", "1"),
}


def test_a_changed_figure_in_any_results_file_makes_its_doc_stale(tables, tmp_path,
                                                                   monkeypatch):
    """Every results file's figures reach a doc: change one, and a doc disagrees."""
    results = ROOT / "docs" / "results"
    assert set(CHANGED_FIGURE) == {p.name for p in results.glob("*.csv")}
    showing = {}
    for table, names in files_read(tables).items():
        for name in names:
            showing.setdefault(name, set()).add(table)
    docs = {t: [d for d in tables.docs() if f"<!-- table:{t} -->" in d.read_text()]
            for t in tables.TABLES}
    for name, (column, value) in CHANGED_FIGURE.items():
        folder = tmp_path / name.removesuffix(".csv")
        shutil.copytree(results, folder, ignore=shutil.ignore_patterns("imperfection"))
        with open(folder / name, newline="") as fh:
            rows = list(csv.DictReader(fh))
        assert rows[0][column] != value, name
        rows[0][column] = value
        with open(folder / name, "w", newline="") as fh:
            writer = csv.DictWriter(fh, list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
        monkeypatch.setattr(tables, "RESULTS", folder)
        paths = sorted({d for t in showing[name] for d in docs[t]})
        assert paths, name
        assert tables.stale(paths) == [tables.shown(d) for d in paths], name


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


def test_check_covers_the_imperfection_benchmarks_blocks(tables, tmp_path, monkeypatch):
    """The imperfection pages' blocks (scripts/imperfection_tables.py) are rewritten and
    checked by the same command."""
    doc = tmp_path / "page.md"
    doc.write_text("<!-- imperfection:families -->\n| stale |\n<!-- /imperfection -->\n")
    monkeypatch.setattr(tables, "docs", lambda: [doc])
    assert tables.main(["--check"]) == 1
    assert tables.main([]) == 0
    assert "| stale |" not in doc.read_text() and "| family |" in doc.read_text()
    assert tables.main(["--check"]) == 0


def test_an_unknown_table_name_is_refused(tables):
    with pytest.raises(KeyError, match="unknown table nope"):
        tables.sync("<!-- table:nope -->\n<!-- /table -->\n")
