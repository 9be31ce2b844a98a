"""Per-step cost of the shared-autonomy policy (DS of eq. 5-6 + arbitration of eq. 7-9).

The paper runs the controller at 1 kHz, so one step of everything has 1 ms. This times
``SharedAutonomyPolicy.act(pose, wrench)`` on a 6-D reference of M = 1000 samples (the
default of ``model.policy()``) while the pose moves along it and a user pushes, and
prints the median per step beside the bare DS step (``DSPolicy.act``) measured in the
same run, the arbitration alone, and the ratios to the 1 ms budget.

    python benchmarks/bench_shared_autonomy.py [--steps 20000] [--repeats 5] [--ship]

``--ship`` writes the figures into the script's row of ``docs/results/benchmarks.csv``
(``benchmarks/_ship.py``).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _ship import add_options, destination, ship

from lopal.autonomy import Arbitration
from lopal.demonstration import Reference
from lopal.ds import DSPolicy
from lopal.rotations import twist_from_poses
from lopal.shared_autonomy import SharedAutonomyPolicy
from lopal_envs._parser import positive_int

BUDGET_S = 1e-3  # one step of a 1 kHz control loop
GOAL_S = 20e-6


def pipe_like_reference(m: int = 1000, duration: float = 20.0) -> Reference:
    """An inclined helix-like path with a turning probe and one low-performance stretch."""
    phi = np.linspace(0.0, 1.0, m)
    t = 2 * np.pi * phi
    poses = np.column_stack([0.4 + 0.2 * np.cos(t), 0.2 * np.sin(t), 0.3 + 0.1 * phi,
                             np.pi - 0.2 * np.sin(t), 0.1 * np.cos(t), 0.5 * t])
    performance = np.where((phi > 0.4) & (phi < 0.55), 0.3, 1.05)
    return Reference(phase=phi, poses=poses, performance=performance,
                     twist=twist_from_poses(poses, phi * duration))


def trajectory(reference: Reference, steps: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Poses near the reference, moving along it, and a user wrench (pushes of ~0.3 s)."""
    rng = np.random.default_rng(seed)
    idx = np.linspace(0, len(reference) - 1, steps).astype(int)
    poses = reference.poses[idx] + rng.normal(0.0, 2e-3, size=(steps, 6))
    push = (np.sin(np.linspace(0, 40 * np.pi, steps)) > 0.5).astype(float)
    wrenches = rng.normal(0.0, 0.5, size=(steps, 6))
    wrenches[:, 0] += 20.0 * push
    return poses, wrenches


def time_per_step(step, poses, wrenches, reset) -> float:
    """Median over the run of the per-step time (each step timed on its own)."""
    reset()
    times = np.empty(len(poses))
    clock = time.perf_counter
    for i in range(len(poses)):
        start = clock()
        step(poses[i], wrenches[i])
        times[i] = clock() - start
    return float(np.median(times))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=positive_int, default=20000, help="control steps per repeat")
    parser.add_argument("--repeats", type=positive_int, default=5,
                        help="repeats; the best median is reported")
    parser.add_argument("--seed", type=int, default=0, help="seed of the poses and wrenches")
    add_options(parser)
    args = parser.parse_args(argv)

    reference = pipe_like_reference()
    poses, wrenches = trajectory(reference, args.steps, args.seed)
    ds = DSPolicy(reference)
    shared = SharedAutonomyPolicy(DSPolicy(reference))
    arbitration = Arbitration()

    results = {"ds": [], "shared": [], "arbitration": []}
    for _ in range(args.repeats):
        results["ds"].append(time_per_step(lambda p, w: ds.act(p), poses, wrenches, ds.reset))
        results["shared"].append(time_per_step(shared.act, poses, wrenches, shared.reset))
        results["arbitration"].append(time_per_step(lambda p, w: arbitration.step(w), poses,
                                                    wrenches, arbitration.reset))
    best = {k: min(v) for k, v in results.items()}
    print(f"reference M={len(reference)}, {args.steps} steps x {args.repeats} repeats "
          "(median per step, best repeat)")
    print(f"  bare DS step (DSPolicy.act)          {best['ds'] * 1e6:8.2f} us")
    print(f"  arbitration alone (eq. 7-9)          {best['arbitration'] * 1e6:8.2f} us")
    print(f"  shared-autonomy step (DS + eq. 7-9)  {best['shared'] * 1e6:8.2f} us")
    print(f"  ratio shared / bare DS               {best['shared'] / best['ds']:8.3f}")
    print(f"  ratio shared / 1 ms budget (1 kHz)   {best['shared'] / BUDGET_S:8.4f}")
    verdict = "meets" if best["shared"] <= GOAL_S else "misses"
    print(f"  goal {GOAL_S * 1e6:.0f} us per step: {verdict} "
          f"(ratio {best['shared'] / GOAL_S:.2f})")
    folder = destination(args)
    if folder:
        us = {name: t * 1e6 for name, t in best.items()}
        ratio = best["shared"] / best["ds"]
        ship(folder, __file__, argv, {
            "headline": f"shared-autonomy step {us['shared']:.1f} us ({ratio:.2f}x the bare DS "
                        "step)",
            "measured": f"DS + eq. 7-9 step: {us['shared']:.1f} us (the arbitration alone "
                        f"{us['arbitration']:.1f} us)",
            "baseline": f"{ratio:.2f}x the bare DS step ({us['ds']:.1f} us); "
                        f"{100 * best['shared'] / BUDGET_S:.1f} % of a 1 kHz loop"})


if __name__ == "__main__":
    main()
