"""The start-up of the command lines against a bare Python start, in the same run.

Every CLI call, process-pool worker and Ray actor pays its imports before any work. Runs,
each in a fresh interpreter, ``python -c "import numpy"`` (the baseline: an interpreter
that loads numpy, as every one of ours does), ``python -c "import lopal"`` and the
``--help`` of each command line (``lopal-evaluate``, ``lopal-collect``, ``lopal-teach``,
``lopal-replay``, ``lopal-train-rlpd``: their console scripts' code, ``main()`` with
``--help``), the commands taking turns ``--repeats`` times (a load that drifts during the
run slows them alike), and prints the median wall time of each and its ratio over the
baseline's. scipy's signal, stats, spatial and interpolate, torch and stable-baselines3
are imported where they are used, not at start-up (``tests/test_startup.py``).

Usage: ``python benchmarks/bench_startup.py [--repeats 7] [--ship]`` (``--ship``: the
figures into the script's row of ``docs/results/benchmarks.csv``,
``benchmarks/_ship.py``).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time

from _ship import add_options, destination, ship

from lopal_envs._parser import positive_int

BASELINE = "import numpy"
IMPORT_LOPAL = "import lopal"
#: command line -> the module of its console script (setup.cfg)
CLIS = {
    "lopal-evaluate": "lopal_envs.cli.evaluate",
    "lopal-collect": "lopal_envs.cli.collect",
    "lopal-teach": "lopal_envs.cli.teach",
    "lopal-replay": "lopal_envs.cli.replay",
    "lopal-train-rlpd": "lopal_baselines.rlpd.cli",
}


def commands() -> dict[str, list[str]]:
    """Name -> argv of every command timed, the baseline first."""
    out = {f"python -c '{code}'": [sys.executable, "-c", code]
           for code in (BASELINE, IMPORT_LOPAL)}
    for name, module in CLIS.items():
        # what the console script runs: main() reads sys.argv[1:], here ["--help"]
        out[f"{name} --help"] = [sys.executable, "-c",
                                 f"import sys; from {module} import main; sys.exit(main())",
                                 "--help"]
    return out


def wall_time(argv: list[str]) -> float:
    """Seconds from the start of ``argv`` to its exit (output discarded)."""
    start = time.perf_counter()
    subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
    return time.perf_counter() - start


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=positive_int, default=7,
                        help="runs of each command (the median is kept)")
    add_options(parser)
    args = parser.parse_args(argv)
    runs = commands()
    for command in runs.values():  # warm the file cache and the bytecode
        wall_time(command)
    times: dict[str, list[float]] = {name: [] for name in runs}
    for _ in range(args.repeats):
        for name, command in runs.items():
            times[name].append(wall_time(command))
    median = {name: statistics.median(t) for name, t in times.items()}
    base = median[f"python -c '{BASELINE}'"]
    print(f"median of {args.repeats} runs each, wall time:")
    for name, seconds in median.items():
        print(f"  {name:<32} {seconds:6.3f} s  ratio {seconds / base:5.2f}x  "
              f"(+{seconds - base:.3f} s over the baseline)")
    helps = {n: s for n, s in median.items() if n.endswith("--help")}
    low, high = min(helps.values()), max(helps.values())
    lopal_s = median[f"python -c '{IMPORT_LOPAL}'"]
    print(f"--help of the {len(helps)} command lines: {low:.2f}-{high:.2f} s -> ratio "
          f"{low / base:.2f}-{high / base:.2f}x a bare '{BASELINE}' start ({base:.2f} s); "
          f"'{IMPORT_LOPAL}' {lopal_s / base:.2f}x")
    folder = destination(args)
    if folder:
        ship(folder, __file__, argv, {
            "headline": f"CLI `--help` {low:.2f}-{high:.2f} s ({low / base:.1f}-"
                        f"{high / base:.1f}x a bare `import numpy`)",
            "measured": "; ".join(f"{n} {s:.2f} s" for n, s in median.items()
                                  if n != f"python -c '{BASELINE}'"),
            "baseline": f"python -c '{BASELINE}' {base:.3f} s (median of {args.repeats})"})


if __name__ == "__main__":
    main()
