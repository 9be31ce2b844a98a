"""The lopal_envs package as users meet it: import cost, the `lopal_envs:` id form under
spawn-mode vector envs (the example of docs/sb3.md, run as written)."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

DOCS = Path(__file__).parents[1] / "docs"


def test_import_is_cheap_and_lazy():
    code = ("import sys, time; t = time.process_time(); import lopal_envs; "
            "t = time.process_time() - t; "
            "print(t, *sorted(m for m in ('lopal', 'sklearn', 'scipy', 'pymunk', 'pybullet', "
            "'lopal_envs.car', 'lopal_envs.pipe') if m in sys.modules))")
    runs = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           timeout=60, check=True).stdout.split() for _ in range(3)]
    assert all(run[1:] == [] for run in runs), runs  # nothing heavy imported
    # CPU time of the import (wall time on the shared 2-core machine is mostly waiting)
    assert min(float(run[0]) for run in runs) <= 0.5, runs


def run_docs_example(name: str, tmp_path) -> str:
    text = (DOCS / "sb3.md").read_text()
    block = re.search(rf"<!-- spawn example: {name}, run by tests/test_envs_package.py -->\s*"
                      r"```python\n(.*?)```", text, re.S)
    assert block, f"docs/sb3.md lost its {name} spawn example"
    script = tmp_path / "spawn_example.py"
    script.write_text(block.group(1))
    # the script never imports lopal_envs: the workers must find it by the id alone
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=300, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout


def test_spawn_async_vector_env_example_of_the_docs_runs(tmp_path):
    assert "AsyncVectorEnv (2, 16)" in run_docs_example("AsyncVectorEnv", tmp_path)


@pytest.mark.slow  # every SubprocVecEnv worker imports stable-baselines3 (torch): ~15 s
def test_spawn_subproc_vec_env_example_of_the_docs_runs(tmp_path):
    pytest.importorskip("stable_baselines3")
    assert "SubprocVecEnv (2, 16)" in run_docs_example("SubprocVecEnv", tmp_path)
