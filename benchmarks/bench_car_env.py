"""Throughput of lopal/CarTrack-v0 against raw pymunk stepping of the same body.

    python benchmarks/bench_car_env.py [--steps N] [--repeats R]

Baseline: a pymunk space holding one body with the car's mass and moment of inertia,
advanced ``substeps`` times per step with nothing else (no forces, no Python tyre
model). The env runs random actions (drawn beforehand, so that sampling is not timed),
without rendering, resetting when a lap ends. Every figure is the best of ``repeats``
rounds in this process (baseline and envs take turns in each round), timed in CPU
time of this process (so other jobs on a shared machine do not count); ratios are env
steps/s over baseline steps/s. ``--ship`` writes the figures into the script's row of
``docs/results/benchmarks.csv`` (``benchmarks/_ship.py``).
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
import pymunk
from _ship import add_options, destination, ship

import lopal_envs  # noqa: F401
from lopal_envs._parser import positive_int
from lopal_envs.car.env import CarTrackEnv


def best_rates(fns, steps: int, repeats: int) -> list[float]:
    """Best steps/s of each function over ``repeats`` rounds; the functions take turns
    within a round, so a busy machine slows all of them alike."""
    best = [0.0] * len(fns)
    for _ in range(repeats):
        for k, fn in enumerate(fns):
            start = time.process_time()
            fn(steps)
            best[k] = max(best[k], steps / (time.process_time() - start))
    return best


def raw_pymunk(env: CarTrackEnv):
    body = env.car.body
    space = pymunk.Space()
    space.add(pymunk.Body(body.mass, body.moment))
    timestep, substeps = env.sim.timestep, env.sim.substeps

    def run(steps):
        step = space.step
        for _ in range(steps):
            for _ in range(substeps):
                step(timestep)

    return run


def env_loop(env, actions):
    def run(steps):
        env.reset(seed=0)
        step, reset = env.step, env.reset
        n = len(actions)
        for k in range(steps):
            _, _, terminated, truncated, _ = step(actions[k % n])
            if terminated or truncated:
                reset()

    return run


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=positive_int, default=100_000, help="steps per timed run")
    parser.add_argument("--repeats", type=positive_int, default=3, help="timed runs (best is kept)")
    add_options(parser)
    args = parser.parse_args(argv)

    raw_env = CarTrackEnv()
    rng = np.random.default_rng(0)
    raw_actions = list(rng.uniform([-1, 0, 0], [1, 1, 1], (4096, 3)).astype(np.float32))
    vel_actions = list(rng.uniform(-1, 1, (4096, 2)).astype(np.float32))

    cases = [
        ("CarTrackEnv raw mode (unwrapped)", raw_env, raw_actions),
        ("CarTrackEnv velocity mode (unwrapped)", CarTrackEnv(action_mode="velocity"),
         vel_actions),
        ("gym.make('lopal/CarTrack-v0') raw (wrappers)", gym.make("lopal/CarTrack-v0"),
         raw_actions),
    ]
    baseline, *rates = best_rates(
        [raw_pymunk(raw_env)] + [env_loop(env, actions) for _, env, actions in cases],
        args.steps, args.repeats)
    print(f"{f'raw pymunk, 1 body, {raw_env.sim.substeps} substeps/step':46s}: "
          f"{baseline:12,.0f} steps/s")
    for (name, _, _), rate in zip(cases, rates, strict=True):
        print(f"{name:46s}: {rate:12,.0f} steps/s  ratio vs raw pymunk {rate / baseline:.3f}")

    from gymnasium.utils.performance import benchmark_step

    rate = benchmark_step(gym.make("lopal/CarTrack-v0"), target_duration=2, seed=0)
    print(f"{'gymnasium benchmark_step (wall clock, samples)':46s}: {rate:12,.0f} steps/s  "
          f"ratio vs raw pymunk {rate / baseline:.3f}")
    folder = destination(args)
    if folder:
        raw, velocity, made = (r / 1e3 for r in rates)
        ratios = f"{raw * 1e3 / baseline:.2f}x / {velocity * 1e3 / baseline:.2f}x raw pymunk"
        ship(folder, __file__, argv, {
            "headline": f"{raw:.0f}k env steps/s raw, {velocity:.0f}k velocity mode ({ratios})",
            "measured": f"{raw:.0f}k env steps/s (raw actions), {velocity:.0f}k (velocity "
                        f"mode), {made:.0f}k raw through gym.make",
            "baseline": f"{ratios} ({baseline / 1e3:.0f}k)"})


if __name__ == "__main__":
    main()
