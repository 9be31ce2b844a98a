"""P-GMR over a sweep of pruning thresholds against LP-GMR(+I), on continuous quality.

The paper (Sec. II-A, IV-C) lets ``p`` be a continuous rating and argues that local
performance then beats pruning: P-GMR needs a threshold nobody can choose in a
principled way, and keeps every sample above it with equal weight. This study tests it
on the car: the rating is the env's continuous quality (``pose_quality``, 1 = perfect;
``docs/quality.md``), P-GMR prunes aligned samples of quality below each threshold
(``performance_source="quality"``, ``prune_threshold = 1 - threshold``), LP-GMR and
LP-GMR+I compute eq. 1's ``l`` from ``p = 1 - quality``. Units: sessions of ``N_DEMOS``
demos, on the shipped car demos (track 7) and on laps recorded afresh on held-out tracks;
each reference (M = 1000) is scored by its penalised path fraction and its mean quality
along the path. Wilcoxon signed-rank tests (``lopal_envs.experiments.statistics``)
compare LP-GMR+I with every other method over the units.

``python scripts/quality_threshold_study.py run`` writes ``docs/results/quality_threshold.csv``
(one row per unit and method, with the toolkit version, the hash of the demo set the
unit's demos come from and the command), the file docs/quality.md's table is generated
from (``python scripts/make_tables.py``); ``figure`` draws
``docs/images/quality_threshold.png`` from it.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CSV = ROOT / "docs" / "results" / "quality_threshold.csv"
FIGURE = ROOT / "docs" / "images" / "quality_threshold.png"
THRESHOLDS = (0.2, 0.4, 0.6, 0.8, 0.9)
METHODS = (*(f"p-gmr@{t}" for t in THRESHOLDS), "lp-gmr", "lp-gmr+i")
N_DEMOS = 2
SHIPPED_SESSIONS = 6
HELD_OUT_TRACKS = (11, 23)  # never tuned on (the defaults were chosen on track 7)
HELD_OUT_DRIVERS = 3  # laps per held-out track (sessions: every pair of them)
M = 1000
COLUMNS = ("track", "session", "n_demos", "method", "ref_penalty_path_fraction",
           "ref_quality_path_mean", "date", "toolkit_version", "demo_set", "command", "source")
COMMAND = "python scripts/quality_threshold_study.py run"


def _fit_params(method: str) -> tuple[str, dict]:
    """LOPAL method and fit parameters of a study method (``p-gmr@t``: threshold t)."""
    if method.startswith("p-gmr@"):
        threshold = float(method.split("@")[1])
        return "p-gmr", {"performance_source": "quality", "prune_threshold": 1.0 - threshold}
    return method, {"performance_source": "quality"}


def _units():
    """``(track, session, env, demos, demo_set)`` of every unit; demos carry their
    quality, ``demo_set`` is the hash of the track's set they are drawn from."""
    import dataclasses
    from itertools import combinations

    import gymnasium as gym

    import lopal_envs
    from lopal_envs.car.demonstrator import DRIVERS, record_demo
    from lopal_envs.experiments.provenance import demo_set_hash

    env = gym.make("lopal/CarTrack-v0").unwrapped
    shipped = lopal_envs.default_demos("lopal/CarTrack-v0")
    shipped_set = demo_set_hash(shipped)
    shipped = [dataclasses.replace(d, quality=env.pose_quality(d.poses)) for d in shipped]
    for session in range(SHIPPED_SESSIONS):
        order = np.random.default_rng([0, session]).permutation(len(shipped))[:N_DEMOS]
        yield 7, session, env, [shipped[i] for i in order], shipped_set
    for track in HELD_OUT_TRACKS:
        held = gym.make("lopal/CarTrack-v0", track=track)
        laps = [record_demo(held, name, seed)  # rollout records info["quality"]
                for seed, name in enumerate(list(DRIVERS)[:HELD_OUT_DRIVERS])]
        for session, pair in enumerate(combinations(range(len(laps)), N_DEMOS)):
            yield track, session, held.unwrapped, [laps[i] for i in pair], demo_set_hash(laps)


def run() -> list[dict]:
    """Every unit's rows (one per method)."""
    import warnings

    import lopal
    from lopal_envs.experiments.metrics import path_penalty_fraction
    from lopal_envs.experiments.provenance import rerun_provenance

    rows = []
    for track, session, env, demos, demo_set in _units():
        for method in METHODS:
            name, params = _fit_params(method)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # EM's convergence notes
                ref = lopal.fit(demos, name, **params).reference(M)
            rows.append({
                "track": track, "session": session, "n_demos": len(demos), "method": method,
                "ref_penalty_path_fraction": path_penalty_fraction(
                    ref.poses, env.pose_penalties(ref.poses)),
                # the path-weighted mean of any per-point value, here the quality
                "ref_quality_path_mean": path_penalty_fraction(
                    ref.poses, env.pose_quality(ref.poses)),
                **rerun_provenance(demo_set, COMMAND),
            })
        print(f"track {track} session {session}: done", file=sys.stderr)
    return rows


def write_csv(rows, path: Path = CSV) -> None:
    """The study's rows as the shipped result file."""
    from lopal_envs.experiments.leaderboard import write_csv as write

    path.parent.mkdir(parents=True, exist_ok=True)
    write(path, [{k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()}
                 for row in rows], COLUMNS)


def read_csv(path: Path = CSV) -> list[dict]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def figure(rows, path: Path = FIGURE) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    for ax, metric, label in zip(axes, ("ref_penalty_path_fraction", "ref_quality_path_mean"),
                                 ("penalised path fraction", "mean quality along the path"),
                                 strict=True):
        means = [np.mean([float(r[metric]) for r in rows if r["method"] == f"p-gmr@{t}"])
                 for t in THRESHOLDS]
        ax.plot(THRESHOLDS, means, "o-", color="gray", label="P-GMR (pruning threshold)")
        for method, color in (("lp-gmr", "tab:green"), ("lp-gmr+i", "tab:orange")):
            ax.axhline(np.mean([float(r[metric]) for r in rows if r["method"] == method]),
                       color=color, label=method.upper())
        ax.set_xlabel("P-GMR: prune samples of quality below")
        ax.set_ylabel(label)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("what", choices=("run", "figure"),
                        help=f"run: the study, into {CSV.relative_to(ROOT)}; figure: "
                             f"{FIGURE.relative_to(ROOT)} from it (the table: python "
                             "scripts/make_tables.py --print quality_threshold)")
    args = parser.parse_args(argv)
    if args.what == "run":
        write_csv(run())
    else:
        figure(read_csv())
    return 0


if __name__ == "__main__":
    sys.exit(main())
