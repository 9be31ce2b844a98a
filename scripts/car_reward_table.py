"""Returns of six scripted behaviours in lopal/CarTrack-v0 under every reward scheme.

    python scripts/car_reward_table.py [--tracks 7,3,12] [--drivers sloppy:1,sloppy:1,sloppy:1]
        [--ship]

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

``--ship`` writes the rows of the default tracks and drivers into
``docs/results/car_reward.csv``; docs/car_reward.md's table ("Return ordering") is
:func:`ordering_table` of that file's rows (``python scripts/make_tables.py``), and
``tests/test_car_reward.py`` fails when a fresh run's table differs from the file's.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

import lopal_envs  # noqa: F401
from lopal_envs.car.demonstrator import HumanLikeDriver, centerline_controller
from lopal_envs.car.env import DEFAULT_REWARD, REWARDS
from lopal_envs.experiments.leaderboard import write_csv
from lopal_envs.experiments.provenance import RESULT_COLUMNS, rerun_provenance
from lopal_envs.rollout import rollout

BEHAVIOURS = ("clean lap", "lap with penalties", "part of a lap", "standing still",
              "leaving the road and staying there", "leaving the map")
# the schemes in the table's columns, the default first
SCHEMES = (DEFAULT_REWARD, *(r for r in REWARDS if r != DEFAULT_REWARD))
SHIPPED = Path(__file__).resolve().parents[1] / "docs" / "results" / "car_reward.csv"
FILE_COLUMNS = ("track", "behaviour", "steps", "penalised", "lap",
                *(f"return_{r}" for r in SCHEMES), "date", *RESULT_COLUMNS)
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


def ship(rows: list[dict], command: str, path: Path = SHIPPED) -> None:
    """``rows`` as the shipped result file (returns as ``return_<scheme>`` columns)."""
    meta = rerun_provenance("-", command)  # scripted behaviours: no demo set
    write_csv(path, [{**{k: v for k, v in r.items() if k not in SCHEMES},
                      **{f"return_{scheme}": r[scheme] for scheme in SCHEMES}, **meta}
                     for r in rows],
              FILE_COLUMNS)


def from_file(rows: list[dict]) -> list[dict]:
    """The shipped file's rows as :func:`ordering_rows` gives them."""
    return [{"track": int(r["track"]), "behaviour": r["behaviour"], "steps": int(r["steps"]),
             "penalised": int(r["penalised"]), "lap": float(r["lap"]),
             **{scheme: float(r[f"return_{scheme}"]) for scheme in SCHEMES}} for r in rows]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tracks", default=",".join(map(str, TRACKS)))
    parser.add_argument("--drivers", default=",".join(f"{d}:{s}" for d, s in DRIVERS),
                        help="profile:seed of the lap with penalties, one per track")
    parser.add_argument("--ship", action="store_true",
                        help="write the rows into docs/results/car_reward.csv (default "
                             "tracks and drivers; python scripts/make_tables.py then "
                             "regenerates docs/car_reward.md's table)")
    args = parser.parse_args(argv)
    tracks = [int(t) for t in args.tracks.split(",")]
    drivers = [(d, int(s)) for d, s in (p.split(":") for p in args.drivers.split(","))]
    if args.ship and (tuple(tracks), tuple(drivers)) != (TRACKS, DRIVERS):
        parser.error("--ship writes the default tracks and drivers' rows only")
    rows = ordering_rows(tracks, drivers)
    print(ordering_table(rows))
    if args.ship:
        ship(rows, "python scripts/car_reward_table.py")
        print(f"wrote {len(rows)} rows to {SHIPPED}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
