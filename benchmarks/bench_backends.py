"""The runner's Ray backend against the local process pool, on the same car protocol.

Runs the shipped car demos' protocol (``--sessions`` sessions x 15 training-set sizes x
the four default methods, open and closed loop, as ``lopal-evaluate --sessions 2``) with

- ``--backend local --jobs N``: the spawned process pool (its start included), and
- ``--backend ray`` with N workers on a private local Ray instance of N CPUs,

alternating the two ``--repeats`` times in ABBA order (the best of each is kept: the
machine may be shared, and its load drift must favour neither), and prints the throughput ratio (units/s of Ray over the pool's; the goal on 2
cores: >= 0.9), the time to start the Ray instance (paid once per command, before the
first unit, reported apart), and Ray's shutdown time. Both runs must write the same rows
(wall-time columns aside): checked, a mismatch is an error.

Usage: ``python benchmarks/bench_backends.py [--sessions 2] [--jobs 2] [--repeats 1]
[--ship]`` (``--ship``: the figures into the script's row of
``docs/results/benchmarks.csv``, ``benchmarks/_ship.py``).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from _ship import add_options, destination, ship

import lopal_envs
from lopal_envs._parser import positive_int
from lopal_envs.experiments.leaderboard import read_rows
from lopal_envs.experiments.lfd import SCHEMA, EvaluationConfig, LfDStudy
from lopal_envs.experiments.local_backend import ProcessPoolBackend
from lopal_envs.experiments.metrics import METRICS
from lopal_envs.experiments.provenance import demo_set_hash
from lopal_envs.experiments.runner import run_study

ENV = "lopal/CarTrack-v0"
WALL = {m.name for m in METRICS.values() if m.timing} | {"timestamp"}


def _compute_seconds(path: Path) -> float:
    """Seconds the workers spent fitting, scoring and driving (the rows' timing columns)."""
    return sum(float(r[c]) for r in read_rows(path)
               for c in ("fit_time_s", "reference_time_s", "rollout_time_s")
               if r[c] not in ("", "nan"))


def _rows(path: Path) -> dict:
    return {SCHEMA.key(r): {k: v for k, v in r.items() if k not in WALL}
            for r in read_rows(path)}


def _local(study, jobs: int, folder: Path) -> float:
    start = time.perf_counter()
    run_study(study, folder / "leaderboard.csv", backend=ProcessPoolBackend(jobs),
              progress=False)
    return time.perf_counter() - start


def _ray(study, jobs: int, folder: Path) -> tuple[float, float, float]:
    from lopal_envs.experiments.ray_backend import RayBackend

    backend = RayBackend(jobs)
    start = time.perf_counter()
    backend.connect()
    started = time.perf_counter()
    run_study(study, folder / "leaderboard.csv", backend=backend, progress=False)
    done = time.perf_counter()
    backend.shutdown()
    return started - start, done - started, time.perf_counter() - done


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sessions", type=positive_int, default=2)
    parser.add_argument("--jobs", type=positive_int, default=2, help="workers of either backend")
    parser.add_argument("--repeats", type=positive_int, default=1, help="runs of each (best kept)")
    add_options(parser)
    args = parser.parse_args(argv)
    demos = tuple(lopal_envs.default_demos(ENV))
    study = LfDStudy(EvaluationConfig(env_id=ENV, sessions=args.sessions), demos)
    units = len(study.plan())
    local, ray_start, ray_run, ray_stop = [], [], [], []
    reference = None
    with tempfile.TemporaryDirectory() as tmp:
        # ABBA order (local, ray, ray, local, ...): a load that drifts during the run
        # (a shared machine) favours neither backend
        order = [b for i in range(args.repeats)
                 for b in (("local", "ray") if i % 2 == 0 else ("ray", "local"))]
        for i, name in enumerate(order):
            folder = Path(tmp) / f"{name}_{i}"
            if name == "local":
                local.append(_local(study, args.jobs, folder))
                print(f"local pool, {args.jobs} processes: {units} units in {local[-1]:.1f} s"
                      f" (compute in the workers "
                      f"{_compute_seconds(folder / 'leaderboard.csv'):.1f} s)", flush=True)
            else:
                s, r, e = _ray(study, args.jobs, folder)
                ray_start.append(s)
                ray_run.append(r)
                ray_stop.append(e)
                print(f"ray, {args.jobs} actors: start {s:.1f} s, {units} units in {r:.1f} s"
                      f" (compute in the workers "
                      f"{_compute_seconds(folder / 'leaderboard.csv'):.1f} s), shutdown "
                      f"{e:.1f} s", flush=True)
            rows = _rows(folder / "leaderboard.csv")
            reference = rows if reference is None else reference
            if rows != reference:
                raise SystemExit(f"run {i} ({name}) wrote other rows than run 0")
    best_local, best_ray = min(local), min(ray_run)
    print(f"\nthroughput: local pool {units / best_local:.3f} units/s, Ray "
          f"{units / best_ray:.3f} units/s -> Ray / local ratio {best_local / best_ray:.2f}x "
          f"(goal >= 0.9); with Ray's start-up counted: "
          f"{best_local / (best_ray + min(ray_start)):.2f}x")
    print(f"Ray start-up (ray.init of a private local instance, {args.jobs} CPUs): "
          f"{min(ray_start):.1f} s; shutdown {min(ray_stop):.1f} s; rows identical")
    folder = destination(args)
    if folder:
        ratio, started = best_local / best_ray, best_local / (best_ray + min(ray_start))
        ship(folder, __file__, argv, {
            "headline": f"Ray {ratio:.2f}x the local pool with {args.jobs} workers, rows identical",
            "measured": f"the {args.sessions}-session car protocol on Ray ({args.jobs} actors): "
                        f"{units / best_ray:.2f} units/s, rows identical",
            "baseline": f"{ratio:.2f}x the local pool ({units / best_local:.2f} units/s); "
                        f"{started:.2f}x with Ray's {min(ray_start):.1f} s start-up"},
             demo_set=demo_set_hash(demos))


if __name__ == "__main__":
    main()
