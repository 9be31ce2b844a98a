"""Fit + reference time of the four methods, and DS control-step latency.

Run ``python benchmarks/bench_methods.py``. Every figure is printed with a ratio against
a baseline measured in the same run, so that a loaded machine shows up in both:

- fit + reference(M) of each method on the 15 shipped car demos, against one bare
  scikit-learn ``GaussianMixture`` fit of the same size (the data LP-GMR fits, K of the
  defaults); goal: LP-GMR+I <= 1 s;
- GMR (``condition``) of M queries against the ``gmr`` package conditioning per query;
- ``DSPolicy.act`` median latency against a bare ``cKDTree.query`` of one point and
  against the 1 ms budget of a 1 kHz loop, with the default forward-window search and
  with eq. 5's global nearest search (``search_window=None``, the paper's, a k-d tree
  query of the whole reference every step); goal <= 20 us (2-D car pose and 6-D pose);
- fit + reference of LP-GMR+I with the paper preset (K = 95 on the demos' own sample
  count), for comparison.

``--ship`` writes the figures into the script's row of ``docs/results/benchmarks.csv``
(``benchmarks/_ship.py``).
"""

from __future__ import annotations

import argparse
import os
import time
import warnings

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from _ship import add_options, destination, ship  # noqa: E402
from _timing import best_of  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402
from sklearn.mixture import GaussianMixture  # noqa: E402

import lopal  # noqa: E402
from lopal.alignment import align_demonstrations  # noqa: E402
from lopal.gmm import condition  # noqa: E402
from lopal.methods import METHODS, default_n_components, default_n_samples  # noqa: E402
from lopal_envs._parser import positive_int


def step_latencies(policy, poses):
    policy.reset()
    out = np.empty(len(poses))
    for i, pose in enumerate(poses):
        start = time.perf_counter()
        policy.act(pose)
        out[i] = time.perf_counter() - start
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=positive_int, default=3,
                        help="repetitions of each fit; the best is reported (default 3)")
    parser.add_argument("--M", type=positive_int, default=1000,
                        help="reference samples (default 1000)")
    parser.add_argument("--steps", type=positive_int, default=5000,
                        help="DS control steps timed (default 5000)")
    add_options(parser)
    args = parser.parse_args(argv)

    import lopal_envs  # the shipped demos; lopal itself never imports the envs
    from lopal_envs.experiments.provenance import demo_set_hash

    demos = lopal_envs.default_demos("lopal/CarTrack-v0")
    n_samples = default_n_samples([len(d) for d in demos])
    k = min(default_n_components(n_samples, demos[0].poses.shape[1]), len(demos) * n_samples)
    aligned = align_demonstrations(demos, n_samples)
    d, n, _ = aligned.poses.shape
    data = np.concatenate([np.broadcast_to(aligned.phase, (d, n))[..., None],
                           aligned.performance[..., None], aligned.poses], -1).reshape(d * n, -1)
    z = (data - data.mean(0)) / data.std(0)

    def sklearn_fit():
        GaussianMixture(k, covariance_type="full", init_params="k-means++", reg_covar=1e-4,
                        random_state=0).fit(z)

    base = best_of(sklearn_fit, args.repeats)
    print(f"15 car demos, {n_samples} samples each, K={k}, M={args.M}")
    print(f"baseline: one sklearn GaussianMixture fit on {data.shape}: {base * 1e3:.0f} ms")
    models, fits = {}, {}
    for method in METHODS:
        def run(method=method):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                models[method] = lopal.fit(demos, method)
                models[method].reference(args.M)
        t = fits[method] = best_of(run, args.repeats)
        goal = "  (goal <= 1 s)" if method == "lp-gmr+i" else ""
        print(f"fit + reference {method:9s}: {t * 1e3:6.0f} ms  = {t / base:4.2f} x sklearn fit"
              f"{goal}")

    model = models["lp-gmr"]
    queries = np.column_stack([np.linspace(0, 1, args.M), np.ones(args.M)])
    t_ours = best_of(lambda: condition(model.gmm, queries, [0, 1], [2, 3]), args.repeats)
    t_gmr = None
    try:
        import gmr

        oracle = gmr.GMM(model.gmm.n_components, model.gmm.weights, model.gmm.means,
                         model.gmm.covariances)
        sub = queries[:50]
        t_gmr = best_of(lambda: [oracle.condition([0, 1], q).to_mvn() for q in sub], 1)
        t_gmr *= len(queries) / len(sub)
        print(f"GMR of {args.M} queries: {t_ours * 1e3:.1f} ms; gmr package per query "
              f"{t_gmr * 1e3:.0f} ms (extrapolated from 50): {t_gmr / t_ours:.0f} x faster")
    except ImportError:
        print(f"GMR of {args.M} queries: {t_ours * 1e3:.1f} ms (gmr package not installed)")

    rng = np.random.default_rng(0)
    steps = {}  # (pose, search): median DS step latency, s
    car_ref = models["lp-gmr+i"].reference(args.M)
    for label, ref in (("2-D car", car_ref), ("6-D pose", _six_d_reference(args.M))):
        # Poses along the reference with noise, in order: a lap as the controller sees it.
        along = np.linspace(0, len(ref) - 1, args.steps).astype(int)
        poses = ref.poses[along] + rng.normal(scale=0.05, size=(args.steps, ref.poses.shape[1]))
        tree = cKDTree(ref.poses)
        tree_lat = np.median([best_of(lambda p=p, tree=tree: tree.query(p), 1) for p in poses[:1000]])
        for search, window in (("window", "auto"), ("global nearest", None)):
            lat = steps[label, search] = np.median(
                step_latencies(lopal.DSPolicy(ref, search_window=window), poses))
            print(f"DS step {label}, {search:14s}: median {lat * 1e6:.1f} us = "
                  f"{lat / tree_lat:.2f} x one cKDTree.query ({tree_lat * 1e6:.1f} us), "
                  f"{lat / 1e-3 * 100:.1f} % of a 1 kHz loop (goal <= 20 us)")

    def paper_fit():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            lopal.fit(demos, "lp-gmr+i", preset="paper").reference(args.M)

    t = best_of(paper_fit, 1)
    print(f"fit + reference lp-gmr+i, paper preset (K=95, {int(np.median([len(x) for x in demos]))}"
          f" samples per demo): {t:.1f} s = {t / base:.0f} x sklearn fit")
    folder = destination(args)
    if folder:
        ship(folder, __file__, argv, summary(fits["lp-gmr+i"], base, t_ours, t_gmr, steps,
                                              len(demos), k, args.M),
             demo_set=demo_set_hash(demos))


def summary(fit: float, base: float, t_gmr_ours: float, t_gmr_package: float | None,
            steps: dict, n_demos: int, k: int, m: int) -> dict:
    """The row of ``docs/results/benchmarks.csv``: LP-GMR+I's fit + reference against the
    sklearn fit, GMR against the ``gmr`` package (where installed), the DS step latencies
    (``steps``: by pose and search) against the 1 kHz budget; times in s."""
    us = {key: lat * 1e6 for key, lat in steps.items()}
    window = [us[pose, "window"] for pose in ("2-D car", "6-D pose")]
    found = [us[pose, "global nearest"] for pose in ("2-D car", "6-D pose")]
    versus_gmr = (f"; GMR {t_gmr_package / t_gmr_ours:.0f}x faster per query than the `gmr` "
                  "package" if t_gmr_package else "")
    return {
        "headline": f"LP-GMR+I fit + reference {fit * 1e3:.0f} ms ({fit / base:.2f}x one "
                    f"sklearn EM fit); DS step {min(window):.0f}-{max(window):.0f} us",
        "measured": f"LP-GMR+I fit + reference on {n_demos} car demos (K = {k}): "
                    f"{fit * 1e3:.0f} ms; GMR of {m} queries {t_gmr_ours * 1e3:.1f} ms; DS step "
                    f"{window[0]:.1f} us (2-D), {window[1]:.1f} us (6-D); with eq. 5's global "
                    f"search {found[0]:.1f} / {found[1]:.1f} us",
        "baseline": f"{fit / base:.2f}x one sklearn EM fit ({base * 1e3:.0f} ms); "
                    f"{min(us.values()) / 10:.1f}-{max(us.values()) / 10:.1f} % of a 1 kHz loop"
                    + versus_gmr}


def _six_d_reference(m):
    s = np.linspace(0, 1, m)
    poses = np.column_stack([s, np.sin(3 * s), 0 * s, 0 * s, 0 * s, 2.0 + 2.0 * s])
    twist = np.gradient(poses, s, axis=0)
    return lopal.Reference(phase=s, poses=poses, performance=np.ones(m), twist=twist)


if __name__ == "__main__":
    main()
