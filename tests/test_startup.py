"""Start-up: what the command lines import before they do any work.

Every CLI call, process-pool worker and Ray actor pays its imports; scipy's signal, stats,
spatial and interpolate (~0.5 s together), torch and stable-baselines3 (~2 s) are imported
where they are used, not at start-up (benchmarks/bench_startup.py times it). Each case runs in a fresh interpreter and lists the heavy modules loaded
(a test of which modules load, not a timing).
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest

HEAVY = ("scipy.signal", "scipy.stats", "scipy.spatial", "scipy.interpolate", "scipy.sparse",
         "torch", "stable_baselines3", "matplotlib", "sklearn")


def _loaded_after(code: str) -> list[str]:
    """The :data:`HEAVY` modules in ``sys.modules`` once ``code`` has run in a fresh
    interpreter."""
    script = textwrap.dedent(code) + textwrap.dedent(f"""
        import json, sys
        print(json.dumps([m for m in {HEAVY!r} if m in sys.modules]))
        """)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout.strip().splitlines()[-1])


def test_import_lopal_loads_no_scipy_submodule_it_does_not_use_yet():
    assert _loaded_after("import lopal") == []


@pytest.mark.parametrize("cli", ["evaluate", "collect", "teach", "replay"])
def test_env_clis_answer_help_without_scipy_or_torch(cli):
    loaded = _loaded_after(f"""
        import contextlib, io
        from lopal_envs.cli.{cli} import main
        with contextlib.suppress(SystemExit), contextlib.redirect_stdout(io.StringIO()):
            main(["--help"])
        """)
    assert loaded == []


def test_train_rlpd_help_and_a_bad_argument_load_no_torch():
    loaded = _loaded_after("""
        import contextlib, io
        from lopal_baselines.rlpd.cli import main
        with contextlib.suppress(SystemExit), contextlib.redirect_stdout(io.StringIO()):
            main(["--help"])
        err = io.StringIO()
        with contextlib.suppress(SystemExit), contextlib.redirect_stderr(err):
            main(["--out", "unused", "--gamma", "2"])
        assert "--gamma must lie in (0, 1]" in err.getvalue(), err.getvalue()
        """)
    assert not {"torch", "stable_baselines3"} & set(loaded)


def test_train_rlpd_rejects_a_corrupt_resume_folder_without_torch(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text('{"env": "lopal/CarTrack-v0", trunc')
    loaded = _loaded_after(f"""
        import contextlib, io
        from lopal_baselines.rlpd.cli import main
        err = io.StringIO()
        with contextlib.suppress(SystemExit), contextlib.redirect_stderr(err):
            main(["--out", {str(run)!r}, "--resume", "--no-replay-demo-rewards"])
        assert "config.json is corrupt" in err.getvalue(), err.getvalue()
        """)
    assert not {"torch", "stable_baselines3"} & set(loaded)


def test_rlpd_package_exports_load_on_first_use():
    loaded = _loaded_after("""
        import lopal_baselines.rlpd as rlpd
        assert "RLPD" in dir(rlpd) and "torch" not in __import__("sys").modules
        rlpd.RLPD
        """)
    assert {"torch", "stable_baselines3"} <= set(loaded)
