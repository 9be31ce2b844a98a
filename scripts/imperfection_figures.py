"""The figure of docs/imperfection.md: one demo set (session 0, three demos) of every
family of the imperfection benchmark, from the generators, penalised samples in red.

    python scripts/imperfection_figures.py [--out docs/images/imperfection_families.png]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from lopal_envs.experiments.imperfection.families import (  # noqa: E402
    CAR_ENV,
    FAMILIES,
    family_env,
    generate,
)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path,
                        default=Path("docs/images/imperfection_families.png"))
    args = parser.parse_args(argv)
    names = list(FAMILIES)
    cols = 4
    rows = -(-len(names) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(2.6 * cols, 2.4 * rows))
    for ax, name in zip(axes.flat, names, strict=False):
        env = family_env(name)
        demos = generate(name, 0, 3, env)
        car = FAMILIES[name].env_id == CAR_ENV
        if car:  # top view of the road
            road = np.vstack([env.track.centerline, env.track.centerline[:1]])
            ax.plot(road[:, 0], road[:, 1], color="0.85", lw=env.track.track_width * 0.35)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
        else:  # the tip's gap to the pipe (mm) along the pipe (m)
            ax.axhline(1e3 * env.pipe.contact_tolerance, color="0.6", lw=0.8, ls="--")
            ax.tick_params(labelsize=6)
        for k, demo in enumerate(demos):
            if car:
                xy = demo.poses[:, :2]
            else:
                _, arc = env.pipe.project(demo.poses[:, :3])
                xy = np.column_stack([arc, 1e3 * env.pipe.gap(demo.poses[:, :3])])
            ax.plot(xy[:, 0], xy[:, 1], lw=0.6, color=f"C{k}")
            bad = demo.penalties > 0
            ax.scatter(xy[bad, 0], xy[bad, 1], s=1.5, color="red", zorder=3)
        env.close()
        ax.set_title(name, fontsize=8)
    for ax in list(axes.flat)[len(names):]:
        ax.axis("off")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=70)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
