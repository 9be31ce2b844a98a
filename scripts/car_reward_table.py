"""Returns of four kinds of real rollouts of lopal/CarTrack-v0 under both reward schemes.

    python scripts/car_reward_table.py [--tracks 7,3,12] [--drivers sloppy:1,tired:14]

Rollouts (the first seed of each kind on each track):

- clean lap: velocity mode, a controller heading for the centerline 8 m ahead at up to
  14 m/s, slowing for bends (lateral acceleration 7 m/s^2): no penalty;
- imperfect lap: the human-like keyboard driver (raw mode, ``--drivers`` profile:seed);
- standing still: raw action (0, 0, 0) until the 5000-step time limit;
- leaving the playfield: velocity mode, 15 m/s straight to the right of the start line.

Prints a markdown table (returns, lap complete, penalised steps) for reward="road" (the
default) and reward="legacy" (the reward the RLPD baseline's documented runs used), and
whether the returns are ordered clean > imperfect > still > leaving.
"""

from __future__ import annotations

import argparse
import math

import gymnasium as gym
import numpy as np

import lopal_envs  # noqa: F401
from lopal_envs.car.demonstrator import HumanLikeDriver, centerline_controller
from lopal_envs.rollout import rollout


def rollouts(track: int, reward: str, driver: str, driver_seed: int):
    velocity = gym.make("lopal/CarTrack-v0", track=track, action_mode="velocity", reward=reward)
    raw = gym.make("lopal/CarTrack-v0", track=track, reward=reward)
    heading = velocity.unwrapped.track.heading[0]
    outward = 15.0 * np.array([math.sin(heading), -math.cos(heading)])
    return {
        "clean lap": rollout(velocity, centerline_controller(velocity), seed=0),
        f"imperfect lap ({driver} driver)": rollout(
            raw, HumanLikeDriver(raw, driver, driver_seed), seed=driver_seed),
        "standing still": rollout(raw, lambda obs, info: np.zeros(3, dtype=np.float32), seed=0),
        "leaving the playfield": rollout(
            velocity, lambda obs, info: velocity.unwrapped.twist_to_action(outward), seed=0),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tracks", default="7,3,12")
    parser.add_argument("--drivers", default="sloppy:1,sloppy:1,sloppy:1",
                        help="profile:seed of the imperfect lap, one per track")
    args = parser.parse_args(argv)
    tracks = [int(t) for t in args.tracks.split(",")]
    drivers = [d.split(":") for d in args.drivers.split(",")]
    print("| track | rollout | steps | penalised | lap | return `road` | return `legacy` |")
    print("|---|---|---|---|---|---|---|")
    ordered = {"road": [], "legacy": []}
    for track, (driver, seed) in zip(tracks, drivers, strict=False):
        results = {reward: rollouts(track, reward, driver, int(seed))
                   for reward in ("road", "legacy")}
        for name, demo in results["road"].items():
            legacy = results["legacy"][name]
            assert np.array_equal(demo.poses, legacy.poses)  # the reward changes nothing else
            print(f"| {track} | {name} | {len(demo)} | {int(demo.penalties.sum())} | "
                  f"{'yes' if demo.terminated and demo.observations[-1, -1] >= 1 else 'no'} | "
                  f"{demo.rewards.sum():.1f} | {legacy.rewards.sum():.1f} |")
        for reward, demos in results.items():
            returns = [d.rewards.sum() for d in demos.values()]
            ordered[reward].append(all(a > b for a, b in zip(returns, returns[1:], strict=False)))
    print()
    for reward, flags in ordered.items():
        print(f"reward={reward!r}: clean > imperfect > still > leaving on tracks "
              f"{tracks}: {['yes' if f else 'no' for f in flags]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
