"""Returns of six scripted behaviours in lopal/CarTrack-v0 under every reward scheme.

    python scripts/car_reward_table.py [--tracks 7,3,12] [--drivers sloppy:1,sloppy:1,sloppy:1]
        [--write-docs]

Behaviours (seed 0 unless stated; every one starts at the start line, at rest):

- clean lap: velocity mode, a controller heading for the centerline 8 m ahead at up to
  14 m/s, slowing for bends (lateral acceleration 7 m/s^2): no penalty;
- lap with penalties: the human-like keyboard driver (raw mode, ``--drivers``
  profile:seed, that seed also the reset's);
- part of a lap: the clean driver up to half the lap, then off the road to the right
  and stopped on the grass (the failure of stock PPO and SAC: lost after part of a lap);
- standing still: raw action (0, 0, 0) until the 5000-step time limit;
- leaving the road and staying there: the same, off the road at the start line;
- leaving the map: the clean driver up to the first point of the centerline on its
  bounding box, then straight out of the playfield at 20 m/s.

:func:`ordering_table` is the table of docs/car_reward.md ("Return ordering"), between the
markers :data:`BEGIN` and :data:`END`; ``--write-docs`` rewrites it there, and
``tests/test_car_reward.py`` fails when the two differ.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

import lopal_envs  # noqa: F401
from lopal_envs.car.demonstrator import HumanLikeDriver, centerline_controller
from lopal_envs.car.env import DEFAULT_REWARD, REWARDS
from lopal_envs.rollout import rollout

BEHAVIOURS = ("clean lap", "lap with penalties", "part of a lap", "standing still",
              "leaving the road and staying there", "leaving the map")
# the schemes in the table's columns, the default first
SCHEMES = (DEFAULT_REWARD, *(r for r in REWARDS if r != DEFAULT_REWARD))
DOC = Path(__file__).resolve().parents[1] / "docs" / "car_reward.md"
BEGIN = "<!-- car_reward_table: begin (python scripts/car_reward_table.py --write-docs) -->"
END = "<!-- car_reward_table: end -->"
TRACKS = (7, 3, 12)
DRIVERS = (("sloppy", 1),) * 3


def leave_road(env, at: float, beyond: float = 8.0, speed: float = 8.0):
    """The clean driver until ``progress >= at``, then to the right of the road at
    ``speed`` m/s until ``beyond`` m past its edge, then a standstill there."""
    clean = centerline_controller(env)
    unwrapped = env.unwrapped
    state = {"out": None}

    def controller(obs, info):
        if state["out"] is None and info["progress"] < at:
            return clean(obs, info)
        if state["out"] is None:
            heading = unwrapped.track.heading[unwrapped.track.nearest_segment(*info["pose"])]
            state["out"] = np.array([math.sin(heading), -math.cos(heading)])
        if info["lateral_offset"] > -(unwrapped.track.half_width + beyond):
            return unwrapped.twist_to_action(speed * state["out"])
        return unwrapped.twist_to_action(np.zeros(2))

    return controller


def leave_map(env):
    """The clean driver up to the first centerline vertex (from the start) on the
    track's bounding box, then straight out across that side at full speed."""
    clean = centerline_controller(env)
    unwrapped = env.unwrapped
    track = unwrapped.track
    points = track.centerline
    sides = [(int(np.argmin(points[:, 0])), (-1.0, 0.0)), (int(np.argmax(points[:, 0])), (1.0, 0.0)),
             (int(np.argmin(points[:, 1])), (0.0, -1.0)), (int(np.argmax(points[:, 1])), (0.0, 1.0))]
    vertex, outward = min(sides, key=lambda side: track.s_vertex[side[0]])
    s_exit, outward = track.s_vertex[vertex], unwrapped.max_speed * np.array(outward)
    state = {"out": False}

    def controller(obs, info):
        state["out"] = state["out"] or info["progress"] * track.length >= s_exit
        return unwrapped.twist_to_action(outward) if state["out"] else clean(obs, info)

    return controller


def behaviours(track: int, reward: str, driver: str = "sloppy", driver_seed: int = 1) -> dict:
    """The six behaviours' episodes (:class:`lopal.Demonstration`), by name."""
    velocity = gym.make("lopal/CarTrack-v0", track=track, action_mode="velocity", reward=reward)
    raw = gym.make("lopal/CarTrack-v0", track=track, reward=reward)
    episodes = dict(zip(BEHAVIOURS, (
        rollout(velocity, centerline_controller(velocity), seed=0),
        rollout(raw, HumanLikeDriver(raw, driver, driver_seed), seed=driver_seed),
        rollout(velocity, leave_road(velocity, at=0.5), seed=0),
        rollout(raw, lambda obs, info: np.zeros(3, dtype=np.float32), seed=0),
        rollout(velocity, leave_road(velocity, at=0.0), seed=0),
        rollout(velocity, leave_map(velocity), seed=0),
    ), strict=True))
    velocity.close()
    raw.close()
    return episodes


def lap_fraction(episode) -> float:
    """Progress (the last observation's last entry) at the episode's end."""
    return float(episode.observations[-1, -1])


def ordering_rows(tracks=TRACKS, drivers=DRIVERS) -> list[dict]:
    """One row per track and behaviour: steps, penalised steps and lap fraction under
    the default reward, and the return under every scheme of :data:`SCHEMES`."""
    rows = []
    for track, (driver, seed) in zip(tracks, drivers, strict=True):
        runs = {reward: behaviours(track, reward, driver, seed) for reward in SCHEMES}
        for name, episode in runs[DEFAULT_REWARD].items():
            rows.append({"track": track, "behaviour": name, "steps": len(episode),
                         "penalised": int(episode.penalties.sum()),
                         "lap": lap_fraction(episode),
                         **{reward: float(runs[reward][name].rewards.sum())
                            for reward in SCHEMES}})
    return rows


def is_ordered(returns) -> bool:
    """clean > penalised lap > part of a lap > still >= off the road >= off the map."""
    clean, penalised, part, still, stay, leave = returns
    return clean > penalised > part > still >= stay >= leave


def ordering_table(rows: list[dict]) -> str:
    """The markdown table of ``rows`` and, per scheme, whether each track is ordered."""
    lines = ["| track | behaviour | steps | penalised | lap | "
             + " | ".join(f"return `{r}`" for r in SCHEMES) + " |",
             "|---|---|---:|---:|---:|" + "---:|" * len(SCHEMES)]
    for row in rows:
        lines.append(f"| {row['track']} | {row['behaviour']} | {row['steps']} | "
                     f"{row['penalised']} | {100 * row['lap']:.0f} % | "
                     + " | ".join(f"{row[r]:.1f}" for r in SCHEMES) + " |")
    lines.append("")
    tracks = list(dict.fromkeys(row["track"] for row in rows))
    for reward in SCHEMES:
        flags = ["yes" if is_ordered([row[reward] for row in rows if row["track"] == t])
                 else "no" for t in tracks]
        lines.append(f"- ordered (`{reward}`), tracks {', '.join(map(str, tracks))}: "
                     f"{', '.join(flags)}")
    return "\n".join(lines)


def doc_table(text: str) -> str:
    """The table between :data:`BEGIN` and :data:`END` in ``text``."""
    match = re.search(re.escape(BEGIN) + r"\n(.*?)\n" + re.escape(END), text, re.S)
    if match is None:
        raise ValueError(f"{DOC}: no table between {BEGIN!r} and {END!r}")
    return match.group(1)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tracks", default=",".join(map(str, TRACKS)))
    parser.add_argument("--drivers", default=",".join(f"{d}:{s}" for d, s in DRIVERS),
                        help="profile:seed of the lap with penalties, one per track")
    parser.add_argument("--write-docs", action="store_true",
                        help=f"write the table into {DOC.name} (default tracks and drivers)")
    args = parser.parse_args(argv)
    tracks = [int(t) for t in args.tracks.split(",")]
    drivers = [(d, int(s)) for d, s in (p.split(":") for p in args.drivers.split(","))]
    table = ordering_table(ordering_rows(tracks, drivers))
    print(table)
    if args.write_docs:
        if (tuple(tracks), tuple(drivers)) != (TRACKS, DRIVERS):
            parser.error("--write-docs writes the default tracks and drivers' table only")
        text = DOC.read_text()
        if BEGIN not in text or END not in text:
            parser.error(f"{DOC}: the markers {BEGIN!r} and {END!r} are missing")
        start, end = text.index(BEGIN) + len(BEGIN), text.index(END)
        DOC.write_text(text[:start] + "\n" + table + "\n" + text[end:])
        print(f"wrote the table into {DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
