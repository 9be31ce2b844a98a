"""The batched EM (``lopal.em``) against scikit-learn's ``GaussianMixture``, same run.

Run ``python benchmarks/bench_em.py``. On the data LP-GMR fits from the 15 shipped car
demos (``[phase, l, x, y]``, 200 aligned samples a demo, standardized), K = 95:

- one EM fit, batched vs scikit-learn, from the same seed (the same iterations);
- LP-GMR+I fit + reference (M = 1000) with ``em="batched"`` vs one scikit-learn fit
  (issue goal: <= 0.1x);
- the time per EM iteration and the share of k-means++ seeding
  (``lopal.em.kmeans_plusplus_indices``, the same seeds as scikit-learn's
  ``kmeans_plusplus``, timed against it).

BLAS runs on one thread (``threadpoolctl``), as in the study workers. ``--ship`` writes
the figures into the script's row of ``docs/results/benchmarks.csv`` (``benchmarks/_ship.py``).
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np
from _ship import add_options, destination, ship
from _timing import best_of
from sklearn.cluster import kmeans_plusplus
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture
from threadpoolctl import threadpool_limits

import lopal
import lopal_envs
from lopal.alignment import align_demonstrations
from lopal.em import em_full, kmeans_plusplus_indices
from lopal_envs._parser import positive_int
from lopal_envs.experiments.provenance import demo_set_hash


def lp_data(demos, n_samples: int = 200) -> np.ndarray:
    aligned = align_demonstrations(demos, n_samples, q=3, rotation_length=1.0)
    n, s, _ = aligned.poses.shape
    phase = np.broadcast_to(aligned.phase, (n, s))[..., None]
    data = np.concatenate([phase, aligned.performance[..., None], aligned.poses], axis=-1)
    data = data.reshape(n * s, -1)
    return (data - data.mean(0)) / data.std(0)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=positive_int, default=5, help="best of N (default 5)")
    parser.add_argument("-K", type=positive_int, default=95, help="components (default 95)")
    add_options(parser)
    args = parser.parse_args(argv)
    demos = lopal_envs.default_demos("lopal/CarTrack-v0")
    z = lp_data(demos)
    options = dict(reg_covar=1e-4, max_iter=200, tol=1e-3)

    def sklearn_fit():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            return GaussianMixture(args.K, covariance_type="full", init_params="k-means++",
                                   random_state=0, **options).fit(z)

    with threadpool_limits(1):
        reference = sklearn_fit()
        batched = em_full(z, args.K, random_state=0, **options)
        t_sk = best_of(sklearn_fit, args.repeats)
        t_em = best_of(lambda: em_full(z, args.K, random_state=0, **options), args.repeats)
        t_seed = best_of(lambda: kmeans_plusplus_indices(z, args.K, np.random.RandomState(0)),
                         args.repeats)
        t_seed_sk = best_of(lambda: kmeans_plusplus(z, args.K,
                                                    random_state=np.random.RandomState(0)),
                            args.repeats)
        t_model = best_of(lambda: lopal.fit(demos, "lp-gmr+i").reference(1000),
                          args.repeats)
    iterations = len(batched.lower_bounds)
    assert iterations == len(reference.lower_bounds_)
    print(f"data {z.shape[0]} x {z.shape[1]}, K = {args.K}, {iterations} EM iterations "
          f"(both), 1 BLAS thread, best of {args.repeats}")
    print(f"scikit-learn GaussianMixture.fit : {t_sk * 1e3:8.1f} ms  "
          f"({(t_sk - t_seed_sk) / iterations * 1e3:.2f} ms/iteration)")
    print(f"lopal.em.em_full                 : {t_em * 1e3:8.1f} ms  "
          f"({(t_em - t_seed) / iterations * 1e3:.2f} ms/iteration)  "
          f"{t_em / t_sk:.3f}x scikit-learn")
    print(f"  of which k-means++ seeding     : {t_seed * 1e3:8.1f} ms  "
          f"({t_seed / t_em:.0%} of the batched fit; {t_seed / t_seed_sk:.2f}x "
          f"scikit-learn's kmeans_plusplus, {t_seed_sk * 1e3:.1f} ms)")
    print(f"LP-GMR+I fit + reference(1000)   : {t_model * 1e3:8.1f} ms  "
          f"{t_model / t_sk:.3f}x one scikit-learn fit (goal <= 0.1x)")
    folder = destination(args)
    if folder:
        per_iteration = {"em": (t_em - t_seed) / iterations, "sk": (t_sk - t_seed_sk) / iterations}
        ship(folder, __file__, argv, {
            "headline": f"batched EM {t_em * 1e3:.0f} ms ({t_em / t_sk:.3f}x scikit-learn's "
                        f"GaussianMixture, {t_sk * 1e3:.0f} ms; same {iterations} iterations)",
            "measured": f"K = {args.K} on the {len(demos)} car demos' LP-GMR data "
                        f"({z.shape[0]} x {z.shape[1]}): {t_em * 1e3:.1f} ms, "
                        f"{per_iteration['em'] * 1e3:.1f} ms an iteration, k-means++ seeding "
                        f"{t_seed * 1e3:.1f} ms ({100 * t_seed / t_em:.0f} %)",
            "baseline": f"{t_em / t_sk:.3f}x one scikit-learn fit "
                        f"({per_iteration['sk'] * 1e3:.1f} ms an iteration); LP-GMR+I fit + "
                        f"reference {t_model / t_sk:.3f}x"}, demo_set=demo_set_hash(demos))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
