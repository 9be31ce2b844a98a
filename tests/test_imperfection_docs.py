"""The imperfection pages' tables are what the shipped CSVs of docs/results/imperfection/
give (scripts/imperfection_tables.py)."""


def test_doc_tables_are_generated_from_the_shipped_csvs(script):
    tables = script("imperfection_tables")
    texts = [doc.read_text(encoding="utf-8") for doc in tables.DOCS]
    for text in texts:
        assert tables.sync(text) == text, "run python scripts/imperfection_tables.py"
    for name in tables.TABLES:
        assert any(f"<!-- imperfection:{name} -->" in text for text in texts)


def test_a_changed_csv_cell_shows_in_the_doc(tmp_path, monkeypatch, script):
    tables = script("imperfection_tables")
    source = tables.RESULTS / "lofo.csv"
    text = source.read_text(encoding="utf-8")
    changed = text.replace(",widen,", ",clip,", 1)
    assert changed != text  # a cell the table shows was changed
    for name in (p.name for p in tables.RESULTS.glob("*.csv")):
        (tmp_path / name).write_text((tables.RESULTS / name).read_text(encoding="utf-8"))
    (tmp_path / "lofo.csv").write_text(changed, encoding="utf-8")
    monkeypatch.setattr(tables, "RESULTS", tmp_path)
    text = tables.DOCS[0].read_text(encoding="utf-8")
    assert tables.sync(text) != text


def test_a_changed_effect_shows_in_the_fidelity_benchmark_page(tmp_path, monkeypatch, script):
    import csv

    tables = script("imperfection_tables")
    for name in (p.name for p in tables.RESULTS.glob("*.csv")):
        (tmp_path / name).write_text((tables.RESULTS / name).read_text(encoding="utf-8"))
    with open(tables.RESULTS / "effects.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    changed = next(r for r in rows if r["is_default"] == "0" and r["changed_pairs"] != "0")
    changed["difference"] = "0.5"
    with open(tmp_path / "effects.csv", "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    monkeypatch.setattr(tables, "RESULTS", tmp_path)
    page = next(d for d in tables.DOCS if d.name == "fidelity_benchmark.md")
    text = page.read_text(encoding="utf-8")
    assert "+0.5000" in tables.sync(text) and "+0.5000" not in text
