"""Throughput of lopal/CarTrackPixels-v0 against CarRacing-v3 and the state variant.

    python benchmarks/bench_pixels.py [--steps N] [--repeats R] [--ship]

All three envs take the same kind of action (steer, throttle, brake: drawn uniformly
beforehand, so sampling is not timed) and return 96x96x3 uint8 frames (the pixel
variant, CarRacing) or the 16-float state (lopal/CarTrack-v0); an env is reset where
an episode ends. Each figure is the best of ``repeats`` rounds in this process, in CPU
time of this process (other jobs on a shared machine do not count), the envs taking
turns within every round; the ratios are over CarRacing-v3's steps/s. CarRacing-v3
needs Box2D: ``pip install box2d`` (``gymnasium[box2d]`` would also install pygame-ce,
which overwrites pygame's files); without it CarRacing is left out, and the ratios are
over the pixel variant's. ``--ship`` (which needs CarRacing-v3) writes the figures into
``docs/results/bench_pixels.csv`` and the script's row of ``docs/results/benchmarks.csv``
(``benchmarks/_ship.py``).
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # CarRacing draws through pygame

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
from _ship import add_options, destination, ship  # noqa: E402

import lopal_envs  # noqa: F401, E402
from lopal_envs._parser import positive_int

ENVS = ("CarRacing-v3", "lopal/CarTrackPixels-v0", "lopal/CarTrack-v0")


def runner(env_id: str, steps: int, seed: int = 0):
    """A function stepping ``env_id`` ``steps`` times with pre-drawn random actions."""
    env = gym.make(env_id)
    env.reset(seed=seed)
    actions = np.random.default_rng(seed).uniform(
        [-1, 0, 0], [1, 1, 1], (steps, 3)).astype(np.float32)

    def run(n: int) -> None:
        for action in actions[:n]:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()

    run(min(steps, 200))  # warm-up: the renderers draw their backgrounds
    return run


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=positive_int, default=2000, help="steps a round (default 2000)")
    parser.add_argument("--repeats", type=positive_int, default=3, help="rounds, best kept (default 3)")
    add_options(parser)
    args = parser.parse_args(argv)
    env_ids = list(ENVS)
    try:
        import Box2D
    except ImportError:
        if destination(args):
            parser.error("--ship needs CarRacing-v3, the shipped ratios' baseline: "
                         "pip install box2d")
        print("CarRacing-v3 left out: Box2D is not installed (pip install box2d)")
        env_ids.remove("CarRacing-v3")
    runs = [runner(env_id, args.steps) for env_id in env_ids]
    best = [0.0] * len(runs)
    for _ in range(args.repeats):
        for k, run in enumerate(runs):
            start = time.process_time()
            run(args.steps)
            best[k] = max(best[k], args.steps / (time.process_time() - start))
    base = env_ids[0]
    print(f"{args.steps} steps x best of {args.repeats}, CPU time; ratio over {base}")
    rates = dict(zip(env_ids, best, strict=True))
    for env_id, rate in rates.items():
        print(f"{env_id:26s} {rate:10,.0f} steps/s   ratio {rate / best[0]:6.2f}")
    folder = destination(args)
    if folder:
        ship(folder, __file__, argv, summary(rates), tables={
            "bench_pixels.csv": table_rows(rates, f"Box2D {Box2D.__version__}")})
    return 0


def summary(rates: dict) -> dict:
    """The row of ``docs/results/benchmarks.csv`` from the steps/s of :data:`ENVS`."""
    racing, pixels, state = (rates[env_id] for env_id in ENVS)
    return {"headline": f"pixel variant {pixels:,.0f} steps/s ({pixels / racing:.0f}x "
                        "CarRacing-v3)",
            "measured": f"`lopal/CarTrackPixels-v0` {pixels:,.0f} steps/s, state variant "
                        f"{state:,.0f}",
            "baseline": f"{pixels / racing:.1f}x / {state / racing:.0f}x CarRacing-v3 "
                        f"({racing:,.0f})"}


def table_rows(rates: dict, box2d: str) -> list[dict]:
    """The rows of ``docs/results/bench_pixels.csv``: each env's steps/s and its ratio
    over CarRacing-v3's; ``box2d``: the Box2D CarRacing ran on."""
    detail = {"CarRacing-v3": box2d, "lopal/CarTrack-v0": "state"}
    racing = rates["CarRacing-v3"]
    return [{"env": env_id, "detail": detail.get(env_id, ""), "steps_per_s": f"{rate:.0f}",
             "ratio": f"{rate / racing:.4g}"} for env_id, rate in rates.items()]


if __name__ == "__main__":
    raise SystemExit(main())
