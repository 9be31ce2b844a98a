"""Regenerate the shipped demonstration set of ``lopal/PipeTrace-v0`` (bit-exactly).

Kinesthetic demonstrations in gravity-compensation mode (compliance 0, the paper's GC
teaching): simulated participants P1-P8 each guide the probe along the default pipe and,
being imperfect, lose contact in places. Six sets of four demonstrations (the paper's
"six datasets of four demonstrations"); demo ``i`` is by participant ``P{i % 8 + 1}``
with env seed ``SEED0 + i``.

The env is driven with the constant GC action (the user moves the robot); the recorded
``actions`` are ``PipeTraceEnv.realised_action()`` of every step: the tip twist the
motion realised, scaled to the action space, with compliance 1 (the action that makes
the robot do that motion by itself), so behaviour cloning and offline RL have something
to learn. This script is the single source of the shipped set: rerunning it rewrites
identical files (bit-exact on the platform they were recorded on, see
``lopal_envs.fingerprint``).

    python scripts/make_default_pipe_demos.py            # write lopal_envs/data/pipe_default
    python scripts/make_default_pipe_demos.py --check    # regenerate, compare with shipped
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import lopal_envs
from lopal import load_demos, save_demos
from lopal_envs._parser import positive_int
from lopal_envs.fingerprint import regeneration_differences
from lopal_envs.pipe.user import PARTICIPANTS
from lopal_envs.rollout import rollout

ENV_ID = "lopal/PipeTrace-v0"
SEED0 = 1000
GC_ACTION = np.array([0, 0, 0, 0, 0, 0, -1], dtype=np.float32)  # no twist, compliance 0
ACTIONS_MEANING = ("realised tip twist of each step / (max_speed, max_angular_speed), "
                   "compliance 1 (PipeTraceEnv.realised_action); the env was driven with "
                   "the GC action [0, 0, 0, 0, 0, 0, -1]")


def make_demos(n_sets: int, per_set: int, pipe: int, progress: bool = True):
    """Record ``n_sets * per_set`` GC demonstrations; returns a list of Demonstration."""
    names = sorted(PARTICIPANTS)
    demos = []
    for i in tqdm(range(n_sets * per_set), desc="pipe demos", disable=not progress):
        participant = names[i % len(names)]
        seed = SEED0 + i
        env_kwargs = {"pipe": pipe, "user": participant}
        env = gym.make(ENV_ID, **env_kwargs)
        realised = []

        def record(*_, env=env, realised=realised):
            realised.append(env.unwrapped.realised_action(1.0))

        try:
            demo = rollout(
                env, lambda obs, info: GC_ACTION, seed=seed, on_step=record,
                meta={"demonstrator": "SimulatedUser", "participant": participant,
                      "seed": seed, "pipe": pipe, "env_kwargs": env_kwargs,
                      "mode": "gravity compensation (kinesthetic)",
                      "actions": ACTIONS_MEANING, "set": i // per_set,
                      "generator": "scripts/make_default_pipe_demos.py"})
        finally:
            env.close()
        demo.actions = np.array(realised, dtype=np.float64)
        demos.append(demo.validate())
    return demos


def compare(new, old) -> list[str]:
    """Differences between two demo lists: bit-exact where their platforms match, else
    within :data:`lopal_envs.fingerprint.REGENERATION_TOLERANCE` (empty: they agree)."""
    if len(new) != len(old):
        return [f"{len(new)} demos regenerated, {len(old)} shipped"]
    return [f"demo {i}: {problem}" for i, (a, b) in enumerate(zip(new, old, strict=True))
            for problem in regeneration_differences(a, b)]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=lopal_envs.default_demos_dir(ENV_ID),
                        help="output folder (default: the shipped lopal_envs/data/pipe_default)")
    parser.add_argument("--sets", type=positive_int, default=6, help="number of demo sets (default 6)")
    parser.add_argument("--per-set", type=positive_int, default=4, help="demos per set (default 4)")
    parser.add_argument("--pipe", type=int, default=0, help="pipe seed (default 0, the env default)")
    parser.add_argument("--check", action="store_true",
                        help="regenerate into a temporary folder and compare with --out (the "
                             "first sets*per-set demos): bit by bit on the platform they were "
                             "recorded on, else within the documented tolerance")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    if args.sets < 1 or args.per_set < 1:
        parser.error("--sets and --per-set must be positive")
    demos = make_demos(args.sets, args.per_set, args.pipe, progress=not args.quiet)
    if args.check:
        with tempfile.TemporaryDirectory() as tmp:
            save_demos(demos, tmp)  # round trip through the file format, like the shipped set
            # a smaller --sets / --per-set checks the first demos of the shipped set
            problems = compare(load_demos(tmp), load_demos(args.out)[:len(demos)])
        for p in problems:
            print(p, file=sys.stderr)
        print(f"{len(problems)} difference(s)" if problems else "identical (bit-exact on the "
              "recording platform, else within the documented tolerance)")
        return 1 if problems else 0
    args.out.mkdir(parents=True, exist_ok=True)
    for old in args.out.glob("demo_*.npz"):
        old.unlink()
    paths = save_demos(demos, args.out)
    pen = np.array([d.penalties.mean() for d in demos])
    print(f"wrote {len(paths)} demos to {args.out}; lengths {min(map(len, demos))}-"
          f"{max(map(len, demos))} steps, penalty fraction {pen.min():.2f}-{pen.max():.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
