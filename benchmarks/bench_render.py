"""What rendering and video writing cost, for both envs, each against a baseline
measured in the same run.

    python benchmarks/bench_render.py [--env car|pipe|both] [--steps N] [--demos N]

1. ``rgb_array`` frames per second (``env.render()`` after every step) against the
   env's step rate without rendering, and the step rate of an env made with
   ``render_mode="rgb_array"`` that is never asked for a frame (what video writing
   "off" costs: it must be the same as no render mode).
2. Video writing against one ``lopal-evaluate`` unit (the protocol's
   :func:`~lopal_envs.experiments.lfd.evaluate_unit`: fit, reference and closed loop
   of the 4 default methods on ``--demos`` shipped demonstrations), the same unit with
   and without its videos (``lopal-evaluate --videos``), at a few frame rates and
   playback speeds, and for the pipe both frame details. Besides the wall time, the
   CPU time of this process and of its ffmpeg children: ffmpeg encodes on another
   core, which a run with every core busy (``--workers`` = cores) pays as well.

Wall-clock times, best of ``--repeats`` (a busy machine slows every variant alike only
roughly: run it on a quiet machine for numbers to publish).
"""

from __future__ import annotations

import argparse
import math
import resource
import tempfile
from pathlib import Path

import gymnasium as gym
import numpy as np
from _timing import best_of
from threadpoolctl import threadpool_limits

import lopal_envs
from lopal_envs.experiments.lfd import (
    EnvCache,
    EvaluationConfig,
    LfDStudy,
    VideoOptions,
    evaluate_unit,
)
from lopal_envs.pipe.render import DETAILS
from lopal_envs.video import episode_painter

ENVS = {"car": "lopal/CarTrack-v0", "pipe": "lopal/PipeTrace-v0"}
# (fps, playback speed, pipe frame detail): real time, record_policy_video's default,
# lopal-evaluate's default (and the pipe's full detail at it)
SETTINGS = {"car": [(25, 1.0, "fast"), (20, 4.0, "fast"), (10, 8.0, "fast")],
            "pipe": [(25, 1.0, "fast"), (20, 4.0, "fast"), (10, 8.0, "fast"),
                     (10, 8.0, "full")]}


def _steps(env_id: str, steps: int, render_mode, render: bool):
    kwargs = {"action_mode": "velocity"} if env_id == ENVS["car"] else {}
    env = gym.make(env_id, render_mode=render_mode, **kwargs)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.3, 0.3, (steps, env.action_space.shape[0])).astype(np.float32)

    def run():
        env.reset(seed=0)
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if render:
                env.render()
            if terminated or truncated:
                env.reset(seed=0)
    return env, run


def frame_rates(name: str, steps: int, repeats: int) -> None:
    env_id = ENVS[name]
    plain_env, plain = _steps(env_id, steps, None, False)
    idle_env, idle = _steps(env_id, steps, "rgb_array", False)
    frames_env, frames = _steps(env_id, steps // 10 or 1, "rgb_array", True)
    t_plain, t_idle = best_of(plain, repeats), best_of(idle, repeats)
    t_frames = best_of(frames, repeats)
    step_rate, idle_rate = steps / t_plain, steps / t_idle
    fps = (steps // 10 or 1) / t_frames
    print(f"{env_id}: steps/s without rendering {step_rate:,.0f}; rgb_array env never "
          f"rendered {idle_rate:,.0f} (ratio {idle_rate / step_rate:.3f}); step + "
          f"render() {fps:,.1f} frames/s (ratio {fps / step_rate:.4f} of the step rate)")
    for env in (plain_env, idle_env, frames_env):
        env.close()
    env = gym.make(env_id)
    env.reset(seed=0)
    for detail in DETAILS if name == "pipe" else ("fast",):
        painter = episode_painter(env, detail=detail)
        painter.frame(["a caption"])  # the first builds what later frames reuse
        n = 200 if name == "car" else 40
        t = best_of(lambda p=painter, n=n: [p.frame(["a caption"]) for _ in range(n)],
                    repeats)
        label = f"{detail} detail " if name == "pipe" else ""
        print(f"{env_id}: video frames ({label}lopal_envs.video painter) {n / t:,.0f} "
              f"frames/s (ratio {n / t / fps:.2f} of step + render())")
    env.close()


def _timed(fn, repeats: int) -> tuple[float, float]:
    """Best wall time and its CPU time (this process + finished children), seconds."""
    best = (math.inf, math.inf)
    for _ in range(repeats):
        before = _cpu()
        wall = best_of(fn, 1)
        best = min(best, (wall, _cpu() - before))
    return best


def _cpu() -> float:
    own, children = (resource.getrusage(w) for w in (resource.RUSAGE_SELF,
                                                     resource.RUSAGE_CHILDREN))
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def video_cost(name: str, n_demos: int, repeats: int) -> None:
    env_id = ENVS[name]
    demos = tuple(lopal_envs.default_demos(env_id))
    envs = EnvCache(env_id, {})
    with threadpool_limits(1), tempfile.TemporaryDirectory() as tmp:  # as the workers run
        for fps, speed, detail in SETTINGS[name]:
            videos = VideoOptions(fps=fps, speed=speed, detail=detail)
            study = LfDStudy(EvaluationConfig(env_id=env_id, sessions=1, videos=videos), demos)
            evaluate_unit(study, 0, n_demos, envs=envs, video_dir=Path(tmp))  # warm-up
            off, off_cpu = _timed(lambda s=study: evaluate_unit(s, 0, n_demos, envs=envs),
                                  repeats)
            on, on_cpu = _timed(lambda s=study: evaluate_unit(
                s, 0, n_demos, envs=envs, video_dir=Path(tmp)), repeats)
            sizes = [p.stat().st_size for p in Path(tmp).glob("*.mp4")]
            what = f"{fps:g} fps, {speed:g}x real time" + (f", {detail} detail"
                                                          if name == "pipe" else "")
            print(f"{env_id}: unit (n_demos {n_demos}, 4 methods) {off:.2f} s without videos, "
                  f"{on:.2f} s filming them at {what}: +{100 * (on / off - 1):.0f} % of the "
                  f"unit's wall time (goal <= 20 %), CPU +{100 * (on_cpu / off_cpu - 1):.0f} % "
                  f"(ffmpeg's included); {np.mean(sizes) / 1e6:.2f} MB per video")
    envs.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", choices=["car", "pipe", "both"], default="both")
    parser.add_argument("--steps", type=int, default=2000, help="steps of the step rates")
    parser.add_argument("--demos", type=int, default=5, help="n_demos of the unit")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    names = ["car", "pipe"] if args.env == "both" else [args.env]
    for name in names:
        frame_rates(name, args.steps if name == "car" else args.steps // 4, args.repeats)
    for name in names:
        video_cost(name, args.demos if name == "car" else min(args.demos, 2), args.repeats)


if __name__ == "__main__":
    main()
