"""The learning curve of a train_sb3 run as a small CSV, and its plot.

    python scripts/ppo_curve.py --episodes runs/ppo_seed0/episodes.csv runs/ppo_seed1/episodes.csv
        [--seeds 0 1] [--bin 25000]
    python scripts/ppo_curve.py            # redraw the PNG from the shipped CSV

``--episodes``: bins each run's training episodes (``episodes.csv`` of
``scripts/train_sb3.py``) by the env steps at which they ended and writes, per seed and
bin, the mean return, lap fraction reached and penalised steps, and the share of
completed laps (:data:`CSV`). The plot (:data:`PNG`, one line per seed) is drawn from
that CSV alone, so the shipped figure can be redrawn without the runs.
"""

from __future__ import annotations

import argparse
import csv
import io
import sys
from pathlib import Path

import numpy as np

from lopal.atomic import atomic_write

DOCS = Path(__file__).resolve().parents[1] / "docs"
CSV = DOCS / "data" / "ppo_cartrack_curve.csv"
PNG = DOCS / "images" / "ppo_cartrack_curve.png"
COLUMNS = ("seed", "env_steps", "episodes", "return", "lap_fraction", "penalised_steps",
           "laps_completed")


def read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def curve(episodes: list[dict], bin_steps: int, seed: int = 0) -> list[dict]:
    """Per bin of ``bin_steps`` env steps with episodes: the run's seed, the bin's end,
    the number of episodes that ended in it, their mean return, lap fraction and
    penalised steps, and the share of them that completed the lap."""
    steps = np.array([float(e["timesteps"]) for e in episodes])
    bins = np.ceil(steps / bin_steps).astype(int)
    def mean(rows_b, key):
        return float(np.mean([float(e[key]) for e in rows_b]))

    rows = []
    for b in np.unique(bins):
        rows_b = [e for e, k in zip(episodes, bins, strict=True) if k == b]
        rows.append({"seed": seed, "env_steps": int(b * bin_steps), "episodes": len(rows_b),
                     "return": round(mean(rows_b, "return"), 2),
                     "lap_fraction": round(mean(rows_b, "progress"), 4),
                     "penalised_steps": round(mean(rows_b, "penalised_steps"), 1),
                     "laps_completed": round(float(np.mean(
                         [e["completed"] in ("True", True) for e in rows_b])), 3)})
    return rows


def write_curve(rows: list[dict], path: Path) -> None:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path, "w") as fh:
        fh.write(buf.getvalue())


def plot(rows: list[dict], path: Path, title: str) -> None:
    """Return, lap fraction and penalised steps (episode means per bin) vs env steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    for seed in dict.fromkeys(str(r["seed"]) for r in rows):
        mine = [r for r in rows if str(r["seed"]) == seed]
        x = [float(r["env_steps"]) for r in mine]
        for ax, key in zip(axes, ("return", "lap_fraction", "penalised_steps"), strict=True):
            ax.plot(x, [float(r[key]) for r in mine], "o-", ms=3, label=f"seed {seed}")
    for ax, label in zip(axes, ("mean return", "mean lap fraction", "mean penalised steps"),
                         strict=True):
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[1].set_ylim(0, 1.05)
    axes[0].set_title(title, fontsize=9)
    axes[-1].set_xlabel("env steps")
    fig.tight_layout()
    with atomic_write(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=100)
    plt.close(fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=Path, nargs="+", default=None,
                        help="episodes.csv of train_sb3 runs (default: redraw from --csv)")
    parser.add_argument("--seeds", type=int, nargs="+", default=None,
                        help="the runs' seeds (default: 0, 1, ... in --episodes order)")
    parser.add_argument("--bin", type=int, default=25_000, help="env steps per bin")
    parser.add_argument("--csv", type=Path, default=CSV)
    parser.add_argument("--png", type=Path, default=PNG)
    parser.add_argument("--title", default="stock SB3 PPO, lopal/CarTrack-v0 (default reward), "
                                           "shipped ppo.yml: training episodes")
    args = parser.parse_args(argv)
    if args.episodes is not None:
        seeds = args.seeds or list(range(len(args.episodes)))
        if len(seeds) != len(args.episodes):
            parser.error("--seeds needs one seed per --episodes file")
        write_curve([row for path, seed in zip(args.episodes, seeds, strict=True)
                     for row in curve(read_csv(path), args.bin, seed)], args.csv)
        print(f"wrote {args.csv}")
    plot(read_csv(args.csv), args.png, args.title)
    print(f"wrote {args.png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
