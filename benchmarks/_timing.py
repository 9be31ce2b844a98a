"""Timing helper shared by the benchmarks (run as scripts: ``benchmarks/`` is on sys.path)."""

import time


def best_of(fn, repeats: int) -> float:
    """The fastest of ``repeats`` wall-clock runs of ``fn()``, in seconds (the least
    disturbed by other load)."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)
