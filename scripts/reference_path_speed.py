"""Path speed along the generated car references (docs/method.md, docs/fidelity.md).

The reference is timed uniformly in phase (sample m at ``phi_m * duration``), so its
speed ``|twist|`` is constant only where the reference poses are evenly spaced; where
GMR blends or switches between demos they are not. This prints the speed's range along
the reference of each method, fitted on the first n shipped car demos, and the
demonstrations' own speeds for comparison.

    python scripts/reference_path_speed.py [--n 1 2 5 15] [--preset paper]
"""

from __future__ import annotations

import argparse
import sys
import warnings

import numpy as np

import lopal
import lopal_envs
from lopal.methods import METHODS
from lopal_envs._parser import positive_int


def speeds(twist: np.ndarray) -> np.ndarray:
    return np.linalg.norm(twist, axis=1)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, nargs="+", default=[1, 2, 5, 15])
    parser.add_argument("--M", type=positive_int, default=1000)
    parser.add_argument("--preset", default=None)
    args = parser.parse_args(argv)
    demos = lopal_envs.default_demos("lopal/CarTrack-v0")
    demo_speed = np.concatenate([np.linalg.norm(np.diff(d.poses, axis=0), axis=1) / d.dt
                                 for d in demos])
    print(f"demos: speed (m/s) 5th / 50th / 95th percentile "
          f"{np.percentile(demo_speed, 5):.1f} / {np.median(demo_speed):.1f} / "
          f"{np.percentile(demo_speed, 95):.1f}, max {demo_speed.max():.1f}")
    print("reference path speed (m/s): min / 5th pct / median / 95th pct / max "
          f"(M = {args.M}, preset {args.preset})")
    for n in args.n:
        for method in METHODS:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                ref = lopal.fit(demos[:n], method, preset=args.preset).reference(args.M)
            v = speeds(ref.twist)
            print(f"n={n:2d} {method:9s}: {v.min():5.1f} / {np.percentile(v, 5):5.1f} / "
                  f"{np.median(v):5.1f} / {np.percentile(v, 95):5.1f} / {v.max():5.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
