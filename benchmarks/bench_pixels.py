"""Throughput of lopal/CarTrackPixels-v0 against CarRacing-v3 and the state variant.

    python benchmarks/bench_pixels.py [--steps N] [--repeats R]

All three envs take the same kind of action (steer, throttle, brake: drawn uniformly
beforehand, so sampling is not timed) and return 96x96x3 uint8 frames (the pixel
variant, CarRacing) or the 16-float state (lopal/CarTrack-v0); an env is reset where
an episode ends. Each figure is the best of ``repeats`` rounds in this process, in CPU
time of this process (other jobs on a shared machine do not count), the envs taking
turns within every round; the ratios are over CarRacing-v3's steps/s. CarRacing-v3
needs Box2D: ``pip install box2d`` (``gymnasium[box2d]`` would also install pygame-ce,
which overwrites pygame's files); without it CarRacing is left out, and the ratios are
over the pixel variant's.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # CarRacing draws through pygame

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import lopal_envs  # noqa: F401, E402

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
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    env_ids = list(ENVS)
    try:
        import Box2D  # noqa: F401
    except ImportError:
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
    for env_id, rate in zip(env_ids, best, strict=True):
        print(f"{env_id:26s} {rate:10,.0f} steps/s   ratio {rate / best[0]:6.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
