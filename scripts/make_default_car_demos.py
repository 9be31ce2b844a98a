"""Regenerate the shipped car demonstrations, lopal_envs/data/car_default/demo_*.npz.

Each file is one lap of the default track (``lopal_envs.car.env.DEFAULT_TRACK``) by the
scripted human-like driver listed in ``lopal_envs.car.demonstrator.DEFAULT_DEMOS``. The
result is bit-exact on the platform the files were recorded on (their ``meta["platform"]``,
``lopal_envs.fingerprint``): rerunning this script there rewrites identical arrays.

    python scripts/make_default_car_demos.py [--out DIR] [--check] [--reward legacy]

``--reward legacy`` records the same laps in ``CarTrack-v0(reward="legacy")``: the
observations and rewards of the set shipped before progress was restricted to the road
(the RLPD baseline's documented runs used it; poses, penalties and actions are the same
in both sets). ``--check`` compares with the files in ``--out``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import gymnasium as gym
from tqdm import tqdm

import lopal_envs
from lopal import load_demos, save_demos
from lopal_envs.car.demonstrator import DEFAULT_DEMOS, make_default_demo
from lopal_envs.car.env import DEFAULT_REWARD, REWARDS
from lopal_envs.fingerprint import regeneration_differences


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path,
                        default=lopal_envs.default_demos_dir("lopal/CarTrack-v0"),
                        help="output folder (default: the shipped data folder)")
    parser.add_argument("--check", action="store_true",
                        help="do not write; fail if a regenerated demo differs from the files")
    parser.add_argument("--reward", choices=list(REWARDS), default=DEFAULT_REWARD,
                        help="reward scheme of the env the laps are recorded in")
    args = parser.parse_args(argv)

    env = gym.make("lopal/CarTrack-v0",
                   **({} if args.reward == DEFAULT_REWARD else {"reward": args.reward}))
    demos = [make_default_demo(i, env)
             for i in tqdm(range(len(DEFAULT_DEMOS)), desc="car demos", unit="demo")]
    env.close()
    for i, demo in enumerate(demos):
        print(f"demo_{i:03d}: {demo.meta['demonstrator']:10s} seed {demo.meta['seed']:2d} "
              f"{len(demo):5d} steps, {int(demo.penalties.sum()):4d} penalised, "
              f"lap complete: {demo.terminated}")
    if args.check:
        shipped = load_demos(args.out)
        problems = ([f"{len(demos)} demos regenerated, {len(shipped)} in {args.out}"]
                    if len(shipped) != len(demos) else
                    [f"demo_{i:03d}: {p}" for i, (a, b) in enumerate(zip(demos, shipped, strict=True))
                     for p in regeneration_differences(a, b)])
        for problem in problems:
            print(problem, file=sys.stderr)
        print(f"DIFFERS from the files in {args.out}" if problems
              else f"identical to the files in {args.out} (bit-exact on their recording "
                   "platform, else within the documented tolerance)")
        return 1 if problems else 0
    for path in save_demos(demos, args.out):
        print(f"wrote {path} ({path.stat().st_size / 1024:.0f} KiB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
