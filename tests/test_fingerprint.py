"""The numerical platform recorded with results, and regeneration on another one."""

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import lopal_envs
from lopal_envs.fingerprint import (
    LIBRARIES,
    REGENERATION_TOLERANCE,
    platform_fingerprint,
    platform_summary,
    regeneration_differences,
)

ROOT = Path(__file__).parents[1]


def test_the_fingerprint_names_versions_simd_and_blas():
    fp = platform_fingerprint()
    assert set(fp["versions"]) == set(LIBRARIES)
    assert fp["versions"]["numpy"] == np.__version__
    json.dumps(fp)  # stored in demo meta and CSV cells
    fp["versions"]["numpy"] = "0"  # a copy: the caller may change it
    assert platform_fingerprint()["versions"]["numpy"] == np.__version__
    assert f"numpy{np.__version__}" in platform_summary()


def test_numpy_simd_follows_disabled_cpu_features():
    if not _dispatched_features():
        pytest.skip("numpy dispatches no SIMD target on this CPU")
    out = subprocess.run(
        [sys.executable, "-c", "import json; from lopal_envs.fingerprint import "
         "platform_fingerprint as f; print(json.dumps(f()['numpy_simd']))"],
        env={**os.environ, "NPY_DISABLE_CPU_FEATURES": " ".join(_dispatched_features())},
        capture_output=True, text=True, check=True)
    assert json.loads(out.stdout) == []


def _dispatched_features() -> list[str]:
    """Every CPU feature and dispatch target numpy uses above its compiled baseline here,
    read in a process with none of them switched off."""
    code = ("from numpy._core._multiarray_umath import __cpu_baseline__ as b, "
            "__cpu_features__ as f; print(' '.join(k for k, on in f.items() if on and k "
            "not in b))")
    env = {k: v for k, v in os.environ.items() if k != "NPY_DISABLE_CPU_FEATURES"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, check=True)
    return out.stdout.split()


def test_same_platform_is_bit_exact_another_within_the_tolerance():
    demo = lopal_envs.default_demos("lopal/CarTrack-v0")[0]
    nudged = replace(demo, poses=demo.poses + 1e-12)
    assert regeneration_differences(demo, demo) == []
    assert regeneration_differences(nudged, demo) == ["poses: not bit-identical"]
    elsewhere = replace(nudged, meta={**demo.meta, "platform": {"machine": "other"}})
    assert regeneration_differences(elsewhere, demo) == []
    far = replace(elsewhere, poses=demo.poses + 2 * REGENERATION_TOLERANCE["poses"])
    assert regeneration_differences(far, demo) == [
        f"poses: more than {REGENERATION_TOLERANCE['poses']} apart"]
    flipped = demo.penalties.copy()
    flipped[0] = 1 - flipped[0]
    assert regeneration_differences(replace(elsewhere, penalties=flipped), demo) == [
        "penalties: not bit-identical"]  # a penalty is a decision, never "close"
    other_meta = replace(demo, meta={**demo.meta, "seed": -1})
    assert regeneration_differences(other_meta, demo) == ["meta differs"]


_REGENERATE = """
import importlib.util, json, sys
import lopal_envs
from lopal_envs.car.demonstrator import make_default_demo
from lopal_envs.fingerprint import platform_fingerprint, regeneration_differences
spec = importlib.util.spec_from_file_location("pipe_demos", sys.argv[1])
script = importlib.util.module_from_spec(spec); spec.loader.exec_module(script)
car = lopal_envs.default_demos("lopal/CarTrack-v0")[3]
(pipe,) = script.make_demos(n_sets=1, per_set=1, pipe=0, progress=False)
print(json.dumps({
    "platform_differs": car.meta["platform"] != platform_fingerprint(),
    "car": regeneration_differences(make_default_demo(3), car),
    "pipe": script.compare([pipe], lopal_envs.default_demos("lopal/PipeTrace-v0")[:1]),
}))
"""


def test_shipped_demos_regenerate_within_the_tolerance_on_other_cpu_kernels():
    """The shipped sets, regenerated with numpy's SIMD kernels above its baseline and
    OpenBLAS's own kernel choice switched off: another numerical platform on this
    machine, as on a CPU without AVX-512 (where the bits do differ)."""
    features = _dispatched_features()
    if not features:
        pytest.skip("numpy uses no SIMD above its baseline here: nothing to switch off")
    env = {**os.environ, "NPY_DISABLE_CPU_FEATURES": " ".join(features),
           "OPENBLAS_CORETYPE": "Prescott"}
    out = subprocess.run([sys.executable, "-c", _REGENERATE,
                          str(ROOT / "scripts" / "make_default_pipe_demos.py")],
                         env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.splitlines()[-1])
    assert result == {"platform_differs": True, "car": [], "pipe": []}


def test_the_fingerprint_does_not_depend_on_what_was_imported_first():
    """numpy and scipy ship a BLAS each; the order a process loads them in (torch and
    scikit-learn pull scipy in early) must not change the fingerprint."""
    code = ("import json, sys; [__import__(m) for m in sys.argv[1:]]; "
            "from lopal_envs.fingerprint import platform_fingerprint as f; "
            "print(json.dumps(f()))")
    runs = [subprocess.run([sys.executable, "-c", code, *first], capture_output=True,
                           text=True, check=True).stdout
            for first in ([], ["scipy.linalg", "sklearn"], ["torch"])]
    assert runs[0] == runs[1] == runs[2]
    assert set(json.loads(runs[0])["blas"]) >= {"numpy", "scipy"}
