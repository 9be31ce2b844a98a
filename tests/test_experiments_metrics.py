"""The metric registry: one declaration per column, read by schemas, CLIs and the docs."""

from pathlib import Path

import pytest

from lopal_envs.experiments import metrics
from lopal_envs.experiments.leaderboard import INFO_COLUMNS, Schema
from lopal_envs.experiments.metrics import (
    METRICS,
    declare,
    demo_metric_for,
    markdown_table,
    study_metrics,
    sync_markdown,
)

DOCS = Path(__file__).parents[1] / "docs"


@pytest.mark.parametrize("doc, study", [("leaderboard.md", "lfd"), ("teach_outputs.md", "teaching"),
                                        ("rlpd_train.md", "rlpd")])
def test_the_docs_metric_tables_are_the_registry(doc, study):
    text = (DOCS / doc).read_text()
    assert f"<!-- metrics:{study} -->\n{markdown_table(study)}\n<!-- /metrics -->" in text, (
        f"docs/{doc} is out of date: python -m lopal_envs.experiments.metrics --write "
        f"docs/{doc}")
    assert sync_markdown(text) == text


def test_a_metric_is_declared_once(monkeypatch):
    monkeypatch.setattr(metrics, "METRICS", dict(METRICS))
    with pytest.raises(ValueError, match="declared twice"):
        declare("rollout_penalty_path_fraction", "", "again", "lfd")
    declare("my_new_metric", "m", "what it means", ("lfd",), compare=True)
    assert study_metrics("lfd")[-1].name == "my_new_metric"
    columns = Schema.for_study("lfd", ("env",)).columns
    assert columns[-len(INFO_COLUMNS) - 1] == "my_new_metric"
    assert "| `my_new_metric` | m | what it means |" in markdown_table("lfd")


def test_registry_flags_drive_the_cli_defaults():
    from lopal_envs.cli.evaluate import build_parser

    args = build_parser().parse_args([])
    assert args.stat_metrics == ["ref_penalty_path_fraction", "rollout_penalty_path_fraction",
                                 "ref_quality_path_mean"]
    assert all(METRICS[m].compare for m in args.stat_metrics)
    timing = {m.name for m in study_metrics("lfd") if m.timing}
    assert timing == {"fit_time_s", "reference_time_s", "rollout_time_s"}


def test_each_method_metric_names_its_demo_counterpart():
    assert demo_metric_for("ref_penalty_path_fraction") == "demo_penalty_path_fraction"
    assert demo_metric_for("rollout_penalty_path_fraction") == "demo_penalty_path_fraction"
    assert demo_metric_for("rollout_penalty_fraction") == "demo_penalty_fraction"
    assert demo_metric_for("rollout_penalty_count") == "demo_penalty_count"
    assert demo_metric_for("rollout_steps") is None


def test_the_docs_tool_rewrites_stale_tables_and_names_bad_input(tmp_path, capsys):
    doc = tmp_path / "doc.md"
    doc.write_text("intro\n<!-- metrics:rlpd -->\n| stale |\n<!-- /metrics -->\nend\n")
    assert metrics.main(["--write", str(doc)]) == 0
    assert doc.read_text() == (f"intro\n<!-- metrics:rlpd -->\n{markdown_table('rlpd')}\n"
                               "<!-- /metrics -->\nend\n")
    for argv, message in ((["bogus"], "unknown study bogus; studies: lfd"),
                          (["--write", str(tmp_path / "missing.md")], "is not a file")):
        with pytest.raises(SystemExit) as exit_info:
            metrics.main(argv)
        assert exit_info.value.code == 2 and message in capsys.readouterr().err
    assert metrics.main(["teaching"]) == 0
    assert capsys.readouterr().out.startswith("### teaching\n\n| column |")
