"""scripts/ablation_study.py on the one runner: variants keyed by the parameters each
method uses, resumed, summarised."""

import importlib.util
from pathlib import Path

from lopal_envs.experiments.leaderboard import read_rows

SCRIPTS = Path(__file__).parents[1] / "scripts"


def _script():
    spec = importlib.util.spec_from_file_location("ablation_study",
                                                  SCRIPTS / "ablation_study.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_variant_changes_only_the_methods_whose_parameters_it_changes():
    ablation = _script()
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


def test_runs_resumes_and_summarises_on_the_default_track(tmp_path, capsys):
    ablation = _script()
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
