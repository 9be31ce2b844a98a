"""What a run's floating-point results depend on, beside its inputs: versions and CPU paths.

Bit-identical results hold on one machine and one set of library versions only: numpy
picks SIMD kernels (its trigonometric and reduction loops) by the CPU at import, OpenBLAS
picks its matrix kernels by the CPU (or ``OPENBLAS_CORETYPE``), and pymunk, PyBullet and
scipy are compiled code whose releases change rounding. :func:`platform_fingerprint`
records all of that; every recorded demonstration carries it in ``meta["platform"]``
(:func:`lopal_envs.rollout.rollout`) and every leaderboard row in its ``platform``
column, so a test or a reader can tell whether two results should agree to the bit.
"""

from __future__ import annotations

import copy
import functools
import os
import platform
from importlib import metadata

import numpy as np

from lopal.demonstration import SAMPLE_FIELDS

__all__ = ["LIBRARIES", "REGENERATION_TOLERANCE", "platform_fingerprint", "platform_summary",
           "regeneration_differences"]

#: Distributions whose compiled code or algorithms shape the toolkit's numbers.
LIBRARIES = ("numpy", "scipy", "scikit-learn", "pymunk", "pybullet", "gymnasium")


def _version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def _numpy_simd() -> list[str]:
    """numpy's dispatch targets that this process uses (after ``NPY_DISABLE_CPU_FEATURES``)."""
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    return [target for target in __cpu_dispatch__ if __cpu_features__.get(target)]


def _blas() -> dict:
    """The BLAS libraries of numpy and scipy as ``{package: "<library> <version> <kernel>"}``
    (threadpoolctl, a scikit-learn dependency), e.g. ``{"numpy": "openblas 0.3.31.188.0
    SkylakeX", "scipy": "openblas 0.3.30 SkylakeX"}``: each wheel ships its own, and the
    order the process loaded them in must not matter."""
    import scipy.linalg  # noqa: F401  (loads scipy's BLAS, so that it is always listed)
    from threadpoolctl import threadpool_info

    out = {}
    for pool in threadpool_info():
        if pool.get("user_api") == "blas":
            owner = os.path.basename(os.path.dirname(pool["filepath"])).split(".")[0]
            out[owner] = " ".join(str(pool.get(k)) for k in ("internal_api", "version",
                                                               "architecture"))
    return dict(sorted(out.items()))


@functools.lru_cache(maxsize=1)
def _fingerprint() -> dict:
    return {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "versions": {name: _version(name) for name in LIBRARIES},
        "numpy_simd": _numpy_simd(),
        "blas": _blas(),
    }


def platform_fingerprint() -> dict:
    """This process's numerical platform, JSON-ready.

    Returns
    -------
    dict
        ``python``, ``machine`` (e.g. ``"x86_64"``), ``versions`` (of :data:`LIBRARIES`,
        None where not installed), ``numpy_simd`` (the SIMD dispatch targets numpy uses
        here, e.g. ``["X86_V3", "X86_V4", "AVX512_ICL", "AVX512_SPR"]``) and ``blas``
        (numpy's and scipy's BLAS with their kernels).
        A fresh copy each call: the caller may keep or change it.
    """
    return copy.deepcopy(_fingerprint())


def platform_summary(fingerprint: dict | None = None) -> str:
    """One line for a CSV cell or a log, e.g. ``"x86_64 py3.11.7 simd:AVX512_SPR
    blas:numpy=openblas 0.3.31.188.0 SkylakeX,scipy=openblas 0.3.30 SkylakeX numpy2.4.6
    ..."``."""
    fp = platform_fingerprint() if fingerprint is None else fingerprint
    simd = fp["numpy_simd"][-1] if fp["numpy_simd"] else "baseline"
    blas = ",".join(f"{owner}={lib}" for owner, lib in fp["blas"].items())
    versions = " ".join(f"{name}{v}" for name, v in fp["versions"].items() if v)
    return f"{fp['machine']} py{fp['python']} simd:{simd} blas:{blas} {versions}"


#: How closely a demonstration regenerated on *another* platform must agree with the
#: recorded one: episode length, end and penalties exactly, poses to ``poses`` metres,
#: every other array to ``rtol`` / ``atol``. Measured with numpy's AVX-512 kernels and
#: OpenBLAS's SkylakeX kernels switched off (``NPY_DISABLE_CPU_FEATURES``,
#: ``OPENBLAS_CORETYPE=Haswell``): car poses 2.3e-13 m apart, pipe poses 2.1e-7 m,
#: pipe rewards 5.8e-6, with the same actions and penalties.
REGENERATION_TOLERANCE = {"poses": 1e-5, "rtol": 1e-4, "atol": 1e-4}


def regeneration_differences(new, old) -> list[str]:
    """How a regenerated demonstration differs from the recorded one (empty: it agrees).

    Bit-exact where both carry the same ``meta["platform"]``, else within
    :data:`REGENERATION_TOLERANCE`. ``meta`` other than ``platform`` must be equal.

    Parameters
    ----------
    new, old : lopal.Demonstration

    Returns
    -------
    list of str
        One line per differing field, naming the comparison made.
    """
    exact = new.meta.get("platform") == old.meta.get("platform")
    problems = []
    for name in SAMPLE_FIELDS:
        a, b = getattr(new, name), getattr(old, name)
        if (a is None) != (b is None):
            problems.append(f"{name}: present in one demo only")
            continue
        if a is None:
            continue
        if a.shape != b.shape:
            problems.append(f"{name}: shape {a.shape} vs {b.shape}")
        elif exact or name == "penalties":
            if not np.array_equal(a, b):
                problems.append(f"{name}: not bit-identical")
        elif name == "poses":
            if not np.allclose(a, b, rtol=0.0, atol=REGENERATION_TOLERANCE["poses"]):
                problems.append(f"poses: more than {REGENERATION_TOLERANCE['poses']} apart")
        elif not np.allclose(a, b, rtol=REGENERATION_TOLERANCE["rtol"],
                             atol=REGENERATION_TOLERANCE["atol"]):
            problems.append(f"{name}: outside rtol/atol {REGENERATION_TOLERANCE['rtol']}")
    if (new.terminated, new.truncated, new.dt) != (old.terminated, old.truncated, old.dt):
        problems.append("terminated/truncated/dt differ")
    if _without_platform(new.meta) != _without_platform(old.meta):
        problems.append("meta differs")
    return problems


def _without_platform(meta: dict) -> dict:
    return {k: v for k, v in meta.items() if k != "platform"}
