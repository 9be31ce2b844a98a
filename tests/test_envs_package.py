"""The lopal_envs package as users meet it: import cost, the `lopal_envs:` id form under
spawn-mode vector envs (the example of docs/car.md, run as written)."""

import re
import subprocess
import sys
from pathlib import Path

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


def test_spawn_vector_env_example_of_the_docs_runs(tmp_path):
    text = (DOCS / "car.md").read_text()
    block = re.search(r"<!-- spawn example, run by tests/test_envs_package.py -->\s*"
                      r"```python\n(.*?)```", text, re.S)
    assert block, "docs/car.md lost its spawn example"
    script = tmp_path / "spawn_example.py"
    script.write_text(block.group(1))
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=300, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    lines = out.stdout.split("\n")
    assert "SubprocVecEnv (2, 16)" in lines and "AsyncVectorEnv (2, 16)" in lines
