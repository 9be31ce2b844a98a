"""The default test suite's time against its tests' own time, in the same run.

Runs the README's test selection (``pytest -n JOBS``, the default markers of setup.cfg)
in a subprocess with a JUnit report, and prints

- its wall time (the goal on 2 cores: <= 120 s);
- the baseline from the same run: the tests' summed time (setup, call and teardown, as
  the report gives it) over the workers, the wall time a perfect split would take; their
  ratio is what collection, the workers' start and an uneven split add;
- the slowest tests and their share of the summed time;
- how busy the machine's cores were over the run (Linux ``/proc/stat``, every process:
  measure on a quiet machine): near 100 %, the wall time is the tests' own work, which
  no scheduling shortens.

Usage: ``python benchmarks/bench_suite.py [--jobs 2] [--top 10] [--ship]`` (``--ship``:
the figures into the script's row of ``docs/results/benchmarks.csv``,
``benchmarks/_ship.py``).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ElementTree
from pathlib import Path

from _ship import add_options, destination, ship

from lopal_envs._parser import positive_int

ROOT = Path(__file__).resolve().parents[1]
GOAL_S = 120.0


def test_times(report: Path) -> dict[str, float]:
    """Seconds per test id (``file::name``) of a JUnit XML ``report``."""
    times = {}
    for case in ElementTree.parse(report).iter("testcase"):
        name = f"{case.get('classname', '').replace('.', '/')}.py::{case.get('name')}"
        times[name] = times.get(name, 0.0) + float(case.get("time") or 0.0)
    return times


def cpu_jiffies() -> tuple[int, int] | None:
    """(busy, total) CPU time of all cores since boot, in clock ticks; None off Linux."""
    try:
        fields = [int(v) for v in Path("/proc/stat").read_text().split("\n")[0].split()[1:]]
    except (OSError, ValueError):
        return None
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0)  # idle + iowait
    return sum(fields[:8]) - idle, sum(fields[:8])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--jobs", type=positive_int, default=2, help="pytest-xdist workers (-n)")
    parser.add_argument("--top", type=positive_int, default=10, help="slowest tests listed")
    add_options(parser)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        report = Path(tmp) / "junit.xml"
        start, cpu_start = time.perf_counter(), cpu_jiffies()
        done = subprocess.run([sys.executable, "-m", "pytest", "-n", str(args.jobs), "-q",
                               f"--junitxml={report}"], cwd=ROOT)
        wall, cpu_end = time.perf_counter() - start, cpu_jiffies()
        if done.returncode != 0:
            print(f"bench_suite: the suite failed (exit {done.returncode}); no figures",
                  file=sys.stderr)
            return 1
        times = test_times(report)
    summed = sum(times.values())
    ideal = summed / args.jobs
    slowest = sorted(times.items(), key=lambda item: -item[1])[: args.top]
    top_share = sum(t for _, t in slowest) / summed
    print(f"{len(times)} tests, -n {args.jobs}: wall {wall:.0f} s (goal <= {GOAL_S:.0f} s)")
    print(f"baseline, the same run: tests' summed time {summed:.0f} s / {args.jobs} workers "
          f"= {ideal:.0f} s; wall / that = {wall / ideal:.2f}x")
    busy = ""
    if cpu_start is not None and cpu_end is not None and cpu_end[1] > cpu_start[1]:
        share = (cpu_end[0] - cpu_start[0]) / (cpu_end[1] - cpu_start[1])
        busy = f"; cores busy {100 * share:.0f} %"
        print(f"cores busy {100 * share:.0f} % of the wall time (all processes)")
    print(f"the {args.top} slowest: {100 * top_share:.0f} % of the summed time")
    for name, seconds in slowest:
        print(f"  {seconds:6.1f} s  {name}")
    folder = destination(args)
    if folder is not None:
        ship(folder, __file__, argv, {
            "headline": (f"default suite {wall:.0f} s wall with -n {args.jobs} "
                         f"({wall / ideal:.2f}x its tests' summed time / {args.jobs}); "
                         f"the {args.top} slowest {100 * top_share:.0f} % of it{busy}"),
            "measured": f"{wall:.1f} s wall",
            "baseline": f"{ideal:.1f} s = {summed:.0f} s of tests / {args.jobs}"})
    return 0


if __name__ == "__main__":
    sys.exit(main())
