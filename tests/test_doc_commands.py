"""Every train_sb3 command in the docs' command blocks runs as written (tiny budget)."""

import json
import re
import shlex
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("yaml")

ROOT = Path(__file__).parents[1]
SCRIPT = "scripts/train_sb3.py"
BUDGET = ["--n-timesteps", "200"]


def documented_commands() -> list[tuple[str, str]]:
    """(doc, command) for each line of a fenced block of docs/*.md or README.md that
    runs ``scripts/train_sb3.py`` (continuation lines joined)."""
    found = []
    for doc in sorted([*ROOT.glob("docs/*.md"), ROOT / "README.md"]):
        for block in re.findall(r"^```[^\n]*\n(.*?)^```", doc.read_text(), re.S | re.M):
            for line in block.replace("\\\n", " ").splitlines():
                if SCRIPT in line:
                    found.append((doc.name, line.strip()))
    return found


COMMANDS = documented_commands()


def test_the_docs_show_both_algorithms():
    algos = {shlex.split(c)[shlex.split(c).index("--algo") + 1] for _, c in COMMANDS}
    assert algos == {"ppo", "sac"}


@pytest.mark.filterwarnings("error")  # a tiny run's plot warned of an empty legend once
@pytest.mark.parametrize("doc, command", COMMANDS, ids=[c for _, c in COMMANDS])
def test_documented_command_runs(doc, command, tmp_path, script):
    words = shlex.split(command)
    assert words[:2] == ["python", SCRIPT], command
    out = words.index("--out") + 1  # every documented run names its output folder
    words[out] = str(tmp_path / words[out])
    # in this process: the script's own arguments and code, without a torch start-up each
    assert script("train_sb3").main([*words[2:], *BUDGET]) == 0, f"{doc}: {command}"
    summary = json.loads((Path(words[out]) / "summary.json").read_text())
    assert summary["timesteps"] >= 200 and (Path(words[out]) / "model.zip").is_file()
