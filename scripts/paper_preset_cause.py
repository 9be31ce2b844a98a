"""Why ``preset="paper"`` fails on the car: the normalisation and eq. 3 separated.

``preset="paper"`` is fitted on three pairs of the shipped car demos (demo_000 + 001,
002 + 003, 004 + 005) with every combination of ``normalize`` and ``eq3`` overriding
it, everything else the paper's; the table is LP-GMR's and LP-GMR+I's reference
penalised path fraction on the default track (the env's ``pose_penalties``), and, to
show where the responsibility goes, the mean ``l`` variance of the components EM
returns. ``docs/imperfection.md`` quotes it.

    python scripts/paper_preset_cause.py [--out docs/results/imperfection/paper_cause.csv]
"""

from __future__ import annotations

import argparse
import itertools
from pathlib import Path

import gymnasium as gym
import numpy as np

import lopal
import lopal_envs  # noqa: F401  (registers the env ids)
from lopal.gmm import shared_fits
from lopal.methods import EQ3_MODES, NORMALIZE_MODES
from lopal_envs.experiments import leaderboard
from lopal_envs.experiments.metrics import path_penalty_fraction
from lopal_envs.experiments.provenance import demo_set_hash

PAIRS = ((0, 1), (2, 3), (4, 5))
COLUMNS = ["pair", "normalize", "eq3", "lp_gmr", "lp_gmr_i", "l_std_median", "toolkit_version",
           "demo_set", "command"]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path,
                        default=Path("docs/results/imperfection/paper_cause.csv"))
    args = parser.parse_args(argv)
    demos = lopal.load_demos(Path(lopal_envs.__file__).parent / "data" / "car_default")
    env = gym.make("lopal/CarTrack-v0").unwrapped
    rows = []
    for pair, norm, eq3 in itertools.product(PAIRS, NORMALIZE_MODES, EQ3_MODES):
        subset = [demos[i] for i in pair]
        row = {"pair": f"{pair[0]:03d}+{pair[1]:03d}", "normalize": norm, "eq3": eq3,
               "toolkit_version": lopal.__version__, "demo_set": demo_set_hash(subset),
               "command": "python scripts/paper_preset_cause.py"}
        with shared_fits():
            for method, column in (("lp-gmr", "lp_gmr"), ("lp-gmr+i", "lp_gmr_i")):
                model = lopal.fit(subset, method, preset="paper", normalize=norm, eq3=eq3)
                ref = model.reference(1000)
                row[column] = path_penalty_fraction(ref.poses, env.pose_penalties(ref.poses))
        row["l_std_median"] = float(np.median(np.sqrt(model.gmm.covariances[:, 1, 1])))
        rows.append(row)
    env.close()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    leaderboard.write_csv(args.out, rows, COLUMNS)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
