"""TLFSD on the car's shipped demonstrations (none penalty-free): penalties and path length.

Fits TLFSD (``lopal_baselines.tlfsd``) on the 15 shipped ``lopal/CarTrack-v0`` demos with
its defaults, with ``on_indefinite="stiffen"`` and with ``failure_metric="covariance"``,
and scores each reproduction (``model.trajectory``: N points, the optimum of TLFSD's cost)
by the fraction of its poses the env penalises (``pose_penalties``) and its path length,
beside the demos' own; then runs TLFSD's iterative generative learning (``tlfsd.iterate``,
at most 10 rounds: each reproduction joins the failures until one is penalty-free) and
scores every round's reproduction the same way.

    python scripts/tlfsd_car_table.py [--ship]

``--ship`` writes the rows into ``docs/results/tlfsd_car.csv``, the file
docs/results.md's TLFSD table is generated from (``python scripts/make_tables.py``).
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np

import lopal
import lopal_baselines
import lopal_envs
from lopal_envs.experiments.leaderboard import write_csv
from lopal_envs.experiments.provenance import RESULT_COLUMNS, demo_set_hash, rerun_provenance

ENV_ID = "lopal/CarTrack-v0"
SHIPPED = Path(__file__).resolve().parents[1] / "docs" / "results" / "tlfsd_car.csv"
#: name: the fit parameters of each TLFSD variant
VARIANTS = {"defaults": {}, '`on_indefinite="stiffen"`': {"on_indefinite": "stiffen"},
            '`failure_metric="covariance"`': {"failure_metric": "covariance"}}
ROUNDS = 10
COLUMNS = ("model", "round", "penalised_poses", "penalised_poses_min", "path_m", "date",
           *RESULT_COLUMNS)


def path_length(poses: np.ndarray) -> float:
    """Length of the planar path through ``poses`` (m)."""
    return float(np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1).sum())


def demo_row(env, demos) -> dict:
    """The demos' mean (and best) penalised pose fraction and their mean path length."""
    fractions = [float(env.pose_penalties(d.poses).mean()) for d in demos]
    return {"model": "demos", "round": "", "penalised_poses": np.mean(fractions),
            "penalised_poses_min": min(fractions),
            "path_m": np.mean([path_length(d.poses) for d in demos])}


def score(env, name: str, poses: np.ndarray, round_: int | str = "") -> dict:
    """A model's row: the penalised fraction of ``poses`` and their path length."""
    return {"model": name, "round": round_, "penalised_poses": float(
        env.pose_penalties(poses).mean()), "penalised_poses_min": "",
        "path_m": path_length(poses)}


def rows(demos) -> list[dict]:
    """The demos', every variant's and every iterative round's rows."""
    env = gym.make(ENV_ID).unwrapped
    out = [demo_row(env, demos)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the margin's and the closed loop's notes
        for name, params in VARIANTS.items():
            out.append(score(env, f"TLFSD, {name}",
                             lopal.fit(demos, "tlfsd", **params).trajectory))
        _, history = lopal_baselines.tlfsd.iterate(demos, env.pose_penalties,
                                                   n_iterations=ROUNDS)
    out += [score(env, "TLFSD, iterative", h.poses, h.iteration + 1) for h in history]
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ship", action="store_true",
                        help=f"write the rows into docs/results/{SHIPPED.name}")
    args = parser.parse_args(argv)
    demos = lopal_envs.default_demos(ENV_ID)
    table = rows(demos)
    for row in table:
        print(f"{row['model']:38s} {row['round']!s:3s} penalised poses "
              f"{row['penalised_poses']:.3f}, path {row['path_m']:.0f} m")
    if args.ship:
        meta = rerun_provenance(demo_set_hash(demos), "python scripts/tlfsd_car_table.py")
        write_csv(SHIPPED, [{**r, **meta} for r in table], COLUMNS)
        print(f"wrote {len(table)} rows to {SHIPPED}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
