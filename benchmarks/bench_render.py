"""What rendering and video writing cost, for both envs, each against a baseline
measured in the same run.

    python benchmarks/bench_render.py [--env car|pipe|both] [--steps N] [--demos N] [--ship]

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
roughly: run it on a quiet machine for numbers to publish). ``--ship`` (both envs) writes
the video costs into ``docs/results/bench_render.csv`` and the script's row of
``docs/results/benchmarks.csv`` (``benchmarks/_ship.py``).
"""

from __future__ import annotations

import argparse
import math
import resource
import tempfile
from pathlib import Path

import gymnasium as gym
import numpy as np
from _ship import add_options, destination, ship
from _timing import best_of
from threadpoolctl import threadpool_limits

import lopal_envs
from lopal_envs._parser import positive_int
from lopal_envs.experiments.lfd import (
    EnvCache,
    EvaluationConfig,
    LfDStudy,
    VideoOptions,
    evaluate_unit,
)
from lopal_envs.experiments.provenance import demo_set_hash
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


def frame_rates(name: str, steps: int, repeats: int) -> dict:
    """Prints and returns the env's step rates and frame rates: ``idle_ratio`` (an
    ``rgb_array`` env never rendered over one without a render mode), ``render_fps``
    (step + ``render()``) and ``video_fps`` (painter frames/s by detail)."""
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
    video_fps = {}
    for detail in DETAILS if name == "pipe" else ("fast",):
        painter = episode_painter(env, detail=detail)
        painter.frame(["a caption"])  # the first builds what later frames reuse
        n = 200 if name == "car" else 40
        t = best_of(lambda p=painter, n=n: [p.frame(["a caption"]) for _ in range(n)],
                    repeats)
        label = f"{detail} detail " if name == "pipe" else ""
        print(f"{env_id}: video frames ({label}lopal_envs.video painter) {n / t:,.0f} "
              f"frames/s (ratio {n / t / fps:.2f} of step + render())")
        video_fps[detail] = n / t
    env.close()
    return {"idle_ratio": idle_rate / step_rate, "render_fps": fps, "video_fps": video_fps}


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


def video_cost(name: str, n_demos: int, repeats: int) -> list[dict]:
    """Prints and returns, per video setting, the unit's wall time without videos
    (``unit_s``) and what filming adds to it, in wall and CPU time (``wall_pct``,
    ``cpu_pct``): the rows of ``docs/results/bench_render.csv``."""
    env_id = ENVS[name]
    rows = []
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
            rows.append({"env": name, "n_demos": n_demos, "detail": detail, "fps": f"{fps:g}",
                         "speed": f"{speed:g}", "run": 1, "unit_s": f"{off:.2f}",
                         "wall_pct": f"{100 * (on / off - 1):.1f}",
                         "cpu_pct": f"{100 * (on_cpu / off_cpu - 1):.1f}"})
    envs.close()
    return rows


def percent_span(values) -> str:
    """The range of the percentages ``values``: ``10-14``, or ``-3 to 12`` below 0."""
    low, high = f"{min(values):.0f}", f"{max(values):.0f}"
    return low if low == high else f"{low}{' to ' if low.startswith('-') else '-'}{high}"


def summary(frames: dict, costs: list[dict]) -> dict:
    """The row of ``docs/results/benchmarks.csv`` from both envs' :func:`frame_rates`
    (``frames``, by env) and :func:`video_cost` rows (``costs``): the cost at
    ``lopal-evaluate``'s video defaults headlines."""
    default = VideoOptions()
    at_default = {r["env"]: float(r["wall_pct"]) for r in costs
                  if (float(r["fps"]), float(r["speed"]), r["detail"])
                  == (default.fps, default.speed, default.detail)}
    idle = [f["idle_ratio"] for f in frames.values()]
    car, pipe = frames["car"], frames["pipe"]
    pipe_details = ", ".join(f"{rate:,.0f}/s `{d}`" for d, rate in pipe["video_fps"].items())
    return {
        "headline": f"`--videos` adds {percent_span(at_default.values())} % to a unit at its "
                    f"defaults (an rgb_array env never rendered: {min(idle):.3f}-"
                    f"{max(idle):.3f}x the step rate)",
        "measured": f"`rgb_array` frames: car {car['render_fps']:,.0f}/s, pipe "
                    f"{pipe['render_fps']:,.0f}/s; video frames car "
                    f"{car['video_fps']['fast']:,.0f}/s, pipe {pipe_details}; `--videos` at "
                    f"its defaults ({default.fps:g} fps, {default.speed:g}x real time) adds "
                    f"{at_default['car']:.0f} % (car) / {at_default['pipe']:.0f} % (pipe) to a "
                    "unit's wall time",
        "baseline": "the unit without videos (goal <= 20 %: "
                    f"{'met' if max(at_default.values()) <= 20 else 'missed'})"}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", choices=["car", "pipe", "both"], default="both")
    parser.add_argument("--steps", type=positive_int, default=2000, help="steps of the step rates")
    parser.add_argument("--demos", type=positive_int, default=5, help="n_demos of the unit")
    parser.add_argument("--repeats", type=positive_int, default=3)
    add_options(parser)
    args = parser.parse_args(argv)
    folder = destination(args)
    if folder and args.env != "both":
        parser.error("--ship writes both envs' rows: leave --env at both")
    names = ["car", "pipe"] if args.env == "both" else [args.env]
    frames = {name: frame_rates(name, args.steps if name == "car" else args.steps // 4,
                                args.repeats) for name in names}
    costs = [row for name in names for row in
             video_cost(name, args.demos if name == "car" else min(args.demos, 2), args.repeats)]
    if folder:
        demo_sets = " ".join(demo_set_hash(lopal_envs.default_demos(ENVS[n])) for n in names)
        ship(folder, __file__, argv, summary(frames, costs), demo_set=demo_sets,
             tables={"bench_render.csv": costs})


if __name__ == "__main__":
    main()
