"""Where the time of ``lopal-evaluate`` units goes, and what the runner's safety costs.

Prints, each as a ratio against a baseline measured in the same run:

1. fitting with one BLAS thread (what the protocol does) vs the library default;
2. the share of fit / reference / rollout in one unit on the shipped car demos, and the
   same unit with scikit-learn's EM (``em="sklearn"``, the engine of toolkit 0.2.0) vs
   the batched EM (``lopal.em``, the default);
3. the runner's overhead: the same units through :func:`run_study` (claims, key index,
   locked and fsynced appends, progress bar) vs calling ``evaluate_unit`` directly;
4. a locked, fsynced, exactly-once leaderboard append vs a plain ``csv`` append;
5. the compute time (the rows' fit + reference + rollout columns) of pipe units in a
   pool worker vs in this process: a worker must not be slower (a thread of the
   process that wakes up slows PyBullet's steps).

Usage: ``python benchmarks/bench_evaluate.py [--demos 5] [--repeats 3] [--ship]``
(``--ship``: the figures into the script's row of ``docs/results/benchmarks.csv``,
``benchmarks/_ship.py``).
"""

from __future__ import annotations

import argparse
import csv
import tempfile
import time
from pathlib import Path

from _ship import add_options, destination, ship
from _timing import best_of
from threadpoolctl import threadpool_limits

import lopal
import lopal_envs
from lopal.methods import METHODS
from lopal_envs._parser import positive_int
from lopal_envs.experiments.leaderboard import Leaderboard, read_rows
from lopal_envs.experiments.lfd import SCHEMA, EnvCache, EvaluationConfig, LfDStudy, evaluate_unit
from lopal_envs.experiments.local_backend import InProcessBackend, ProcessPoolBackend
from lopal_envs.experiments.provenance import demo_set_hash
from lopal_envs.experiments.runner import run_study

ENV = "lopal/CarTrack-v0"
PIPE = "lopal/PipeTrace-v0"
COMPUTE = ("fit_time_s", "reference_time_s", "rollout_time_s")


def _compute_seconds(study, backend) -> float:
    """Fit + reference + rollout seconds of every unit of ``study`` run on ``backend``."""
    with tempfile.TemporaryDirectory() as tmp:
        run_study(study, Path(tmp) / "leaderboard.csv", backend=backend, progress=False)
        return sum(float(r[c]) for r in read_rows(Path(tmp) / "leaderboard.csv")
                   for c in COMPUTE if r[c] not in ("", "nan"))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--demos", type=positive_int, default=5, help="training-set size")
    parser.add_argument("--repeats", type=positive_int, default=3, help="repeats (best is kept)")
    add_options(parser)
    args = parser.parse_args(argv)
    all_demos = lopal_envs.default_demos(ENV)
    demos = all_demos[:args.demos]

    fit = lambda: lopal.fit(demos, "lp-gmr")  # noqa: E731
    default = best_of(fit, args.repeats)
    with threadpool_limits(1):
        single = best_of(fit, args.repeats)
    print(f"lp-gmr fit on {len(demos)} demos: default BLAS threads {default:.2f} s, "
          f"1 thread {single:.2f} s -> ratio {default / single:.2f}x")

    study = LfDStudy(EvaluationConfig(env_id=ENV, sessions=1, max_demos=args.demos),
                     tuple(all_demos))
    envs = EnvCache(ENV, {})
    with threadpool_limits(1):
        start = time.perf_counter()
        rows, _ = evaluate_unit(study, 0, args.demos, envs=envs)
        unit = time.perf_counter() - start
    parts = {c: sum(r[c] for r in rows) for c in ("fit_time_s", "reference_time_s",
                                                  "rollout_time_s")}
    shares = ", ".join(f"{k[:-7]} {v:.2f} s ({v / unit:.0%})" for k, v in parts.items())
    print(f"one unit ({len(rows)} methods, n_demos {args.demos}): {unit:.2f} s = {shares}; "
          f"evaluate_unit overhead ratio {unit / sum(parts.values()):.3f}")

    engines = {}
    for em in ("sklearn", "batched"):
        config = EvaluationConfig(env_id=ENV, sessions=1, max_demos=args.demos,
                                  method_params={m: {"em": em} for m in METHODS})
        with threadpool_limits(1):
            engines[em] = best_of(lambda c=config: evaluate_unit(
                LfDStudy(c, tuple(all_demos)), 0, args.demos, envs=envs), args.repeats)
    print(f"one unit, n_demos {args.demos}: em='sklearn' (0.2.0) {engines['sklearn']:.2f} s, "
          f"em='batched' {engines['batched']:.2f} s -> ratio "
          f"{engines['batched'] / engines['sklearn']:.3f}x")

    # the same units with and without the runner (warm caches for both: the env is made)
    with threadpool_limits(1):
        start = time.perf_counter()
        for n in range(1, args.demos + 1):
            evaluate_unit(study, 0, n, envs=envs)
        direct = time.perf_counter() - start
    envs.close()
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        run_study(study, Path(tmp) / "leaderboard.csv", backend=InProcessBackend(),
                  progress=True)
        through_runner = time.perf_counter() - start
    print(f"{args.demos} units: direct {direct:.2f} s, through run_study {through_runner:.2f} s "
          f"-> runner overhead {through_runner / direct - 1:+.1%} of the units' time "
          "(goal <= 3 %)")

    row = rows[0]
    with tempfile.TemporaryDirectory() as tmp:
        n = 200
        board = Leaderboard.of(Path(tmp) / "locked.csv", SCHEMA)
        plain = Path(tmp) / "plain.csv"
        start = time.perf_counter()
        for i in range(n):
            board.append([{**row, "session": i}])
        t_locked = (time.perf_counter() - start) / n
        start = time.perf_counter()
        for _ in range(n):
            with open(plain, "a", newline="") as fh:
                csv.writer(fh).writerow([row[c] for c in SCHEMA.columns])
        t_plain = (time.perf_counter() - start) / n
    print(f"leaderboard append: locked + exactly-once + fsync {t_locked * 1e3:.2f} ms/row, "
          f"plain csv {t_plain * 1e3:.3f} ms/row -> ratio {t_locked / t_plain:.1f}x "
          f"({t_locked / unit:.2%} of a unit)")

    pipe_demos = tuple(lopal_envs.default_demos(PIPE))
    pipe = LfDStudy(EvaluationConfig(env_id=PIPE, sessions=1, max_demos=2), pipe_demos)
    with threadpool_limits(1):  # as the workers
        local = min(_compute_seconds(pipe, InProcessBackend()) for _ in range(args.repeats))
    pooled = min(_compute_seconds(pipe, ProcessPoolBackend(1)) for _ in range(args.repeats))
    print(f"pipe units (n_demos 1-2, 4 methods): compute {local:.2f} s in this process, "
          f"{pooled:.2f} s in a pool worker -> ratio {pooled / local:.3f} (goal ~1)")
    folder = destination(args)
    if folder:
        overhead = f"{100 * (through_runner / direct - 1):+.1f} %"
        shares = ", ".join(f"{100 * parts[c] / unit:.0f} % {what}" for c, what in (
            ("fit_time_s", "fits"), ("reference_time_s", "references"),
            ("rollout_time_s", "rollouts")))
        ratio = engines["batched"] / engines["sklearn"]
        ship(folder, __file__, argv, {
            "headline": f"{unit:.2f} s a car protocol unit ({ratio:.2f}x with 0.2.0's "
                        f"scikit-learn EM); runner overhead {overhead}",
            "measured": f"one car unit ({len(rows)} methods, {args.demos} demos): {unit:.2f} s, "
                        + shares,
            "baseline": f"{ratio:.3f}x the same unit with em='sklearn' "
                        f"({engines['sklearn']:.2f} s); runner overhead {overhead} of a unit; "
                        f"exactly-once append {t_locked * 1e3:.2f} ms/row; pipe units in a "
                        f"pool worker {pooled / local:.2f}x in-process"},
            demo_set=f"{demo_set_hash(all_demos)} {demo_set_hash(pipe_demos)}")


if __name__ == "__main__":
    main()
