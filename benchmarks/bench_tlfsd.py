"""TLFSD: the exact banded solve against a generic optimizer, and TLFSD on the car track.

Part 1 times :func:`lopal_baselines.tlfsd.solve_trajectory` (one banded Cholesky solve
of the quadratic cost) against ``scipy.optimize.minimize`` (L-BFGS-B with the analytic
gradient) on the same TLFSD cost, measured in the same run, and prints the speed-up and
the cost each reaches. Part 2 fits TLFSD to a car demonstration set (the shipped default
set, or ``--demos DIR``, or, when neither exists, one recorded here with the scripted
demonstrator) and prints the fraction of penalized poses of the generated reference
(``env.unwrapped.pose_penalties``) beside the demonstrations', then runs iterative
generative learning with the same penalty function.

    python benchmarks/bench_tlfsd.py [--points 400] [--repeats 5] [--demos DIR]
                                     [--iterations 5] [--ship]

``--ship`` writes part 1's figures into the script's row of
``docs/results/benchmarks.csv`` (``benchmarks/_ship.py``).
"""

from __future__ import annotations

import argparse
import time
import warnings

import gymnasium as gym
import numpy as np
from _ship import add_options, destination, ship
from scipy.optimize import minimize
from tqdm import tqdm

import lopal
import lopal_envs
from lopal import DemonstrationError, load_demos
from lopal.methods import DegenerateDataWarning
from lopal_baselines import tlfsd
from lopal_envs._parser import positive_int

ENV_ID = "lopal/CarTrack-v0"


def random_problem(n: int, d: int, seed: int) -> dict:
    """A convex TLFSD quadratic of ``n`` points in ``d`` dimensions."""
    rng = np.random.default_rng(seed)

    def spd(scale):
        m = rng.normal(size=(n, d, d))
        return scale * (m @ np.transpose(m, (0, 2, 1)) + d * np.eye(d))
    mu_s = np.cumsum(rng.normal(size=(n, d)), axis=0)
    return dict(mu_s=mu_s, prec_s=spd(1.0), mu_f=mu_s + rng.normal(size=(n, d)),
                metric_f=spd(0.2), w=rng.uniform(0, 1, n), K=10.0, start=mu_s[0],
                end=mu_s[-1])


def lbfgs_solve(p: dict) -> np.ndarray:
    """The same minimum by a generic quasi-Newton method with the analytic gradient."""
    n, d = p["mu_s"].shape

    def full(z):
        return np.vstack([p["start"], z.reshape(n - 2, d), p["end"]])

    def fun(z):
        X = full(z)
        es, ef = X - p["mu_s"], X - p["mu_f"]
        grad = (2 * np.einsum("nij,nj->ni", p["prec_s"], es)
                - 2 * p["w"][:, None] * np.einsum("nij,nj->ni", p["metric_f"], ef))
        diff = np.diff(X, axis=0)
        grad[:-1] -= p["K"] * diff
        grad[1:] += p["K"] * diff
        cost = tlfsd.tlfsd_cost(X, p["mu_s"], p["prec_s"], p["mu_f"], p["metric_f"],
                                p["w"], p["K"])
        return cost, grad[1:-1].ravel()

    z0 = np.linspace(p["start"], p["end"], n)[1:-1].ravel()
    result = minimize(fun, z0, jac=True, method="L-BFGS-B",
                      options=dict(maxiter=100000, maxfun=100000, ftol=1e-15, gtol=1e-9))
    return full(result.x)


def best_time(fn, repeats: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def bench_solve(n_points: int, repeats: int) -> dict:
    """Prints and returns, per dimension d, the banded solve's and L-BFGS-B's best times
    and the costs they reach: ``{d: (t_exact, t_generic, j_exact, j_generic)}``."""
    print(f"== exact solve vs L-BFGS-B (N = {n_points}, best of {repeats})")
    out = {}
    for d in (2, 6):
        p = random_problem(n_points, d, seed=d)
        args = {k: p[k] for k in ("mu_s", "prec_s", "mu_f", "metric_f", "w", "K")}
        t_exact, X = best_time(lambda p=p: tlfsd.solve_trajectory(**p), repeats)
        t_generic, Y = best_time(lambda p=p: lbfgs_solve(p), max(1, repeats // 2))
        j_exact, j_generic = tlfsd.tlfsd_cost(X, **args), tlfsd.tlfsd_cost(Y, **args)
        print(f"d={d}: banded solve {t_exact * 1e3:8.2f} ms   L-BFGS-B {t_generic * 1e3:9.1f} ms"
              f"   speed-up x{t_generic / t_exact:7.1f}   J {j_exact:.6f} vs {j_generic:.6f}")
        out[d] = (t_exact, t_generic, j_exact, j_generic)
    return out


def summary(solves: dict, n_points: int) -> dict:
    """The row of ``docs/results/benchmarks.csv`` from :func:`bench_solve`'s figures."""
    exact = " / ".join(f"{t * 1e3:.1f}" for t, _, _, _ in solves.values())
    faster = " / ".join(f"{g / t:.1f}x" for t, g, _, _ in solves.values())
    same = all(np.isclose(j, k, rtol=1e-6) for _, _, j, k in solves.values())
    return {"headline": f"banded solve {exact} ms ({faster} faster than L-BFGS-B)",
            "measured": f"exact banded solve, N={n_points}: " + ", ".join(
                f"{t * 1e3:.1f} ms (d={d})" for d, (t, _, _, _) in solves.items()),
            "baseline": f"{faster} faster than L-BFGS-B, "
                        + ("same minimum" if same else "L-BFGS-B's minimum differs")}


def car_demos(directory: str | None):
    if directory is not None:
        return load_demos(directory), directory
    try:
        return lopal_envs.default_demos(ENV_ID), "shipped default set"
    except (DemonstrationError, FileNotFoundError):
        from lopal_envs.car.demonstrator import DEFAULT_DEMOS, record_demo
        env = gym.make(ENV_ID)
        demos = [record_demo(env, name, seed)
                 for name, seed in tqdm(DEFAULT_DEMOS, desc="recording car demos")]
        env.close()
        return demos, "recorded here (no shipped set yet)"


def path_length(poses: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(poses, axis=0), axis=1).sum())


def bench_car(directory: str | None, n_iterations: int) -> None:
    demos, source = car_demos(directory)
    env = gym.make(ENV_ID)
    penalties = env.unwrapped.pose_penalties
    demo_fraction = np.array([penalties(d.poses).mean() for d in demos])
    n_success = sum(not np.any(d.penalties > 0) for d in demos)
    print(f"== {ENV_ID}: {len(demos)} demos ({source}), {n_success} penalty-free")
    demo_length = np.mean([path_length(d.poses) for d in demos])
    print(f"demos: penalized poses  mean {demo_fraction.mean():.3f}  min "
          f"{demo_fraction.min():.3f}  max {demo_fraction.max():.3f}; "
          f"mean path {demo_length:.0f} m")
    settings = {
        "tlfsd (defaults)": {},
        "tlfsd on_indefinite=stiffen": dict(on_indefinite="stiffen"),
        "tlfsd failure_metric=covariance": dict(failure_metric="covariance"),
    }
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", tlfsd.IndefiniteCostWarning)
        warnings.simplefilter("ignore", DegenerateDataWarning)  # closed loop: said below
        for name, params in settings.items():
            t0 = time.perf_counter()
            model = lopal.fit(demos, "tlfsd", **params)
            elapsed = time.perf_counter() - t0
            poses = model.reference().poses
            fraction = penalties(poses).mean()
            ratio = fraction / demo_fraction.mean()
            print(f"{name:34s} penalized poses {fraction:.3f}  (x{ratio:.2f} the demos' mean)"
                  f"  path {path_length(poses):.0f} m  K {model.K:.3g}  "
                  f"weight scale {model.weight_scale:.3g}  fit {elapsed:.2f} s")
        for name in ("gmr", "lp-gmr+i"):
            poses = lopal.fit(demos, name).reference().poses
            print(f"{name:34s} penalized poses {penalties(poses).mean():.3f}  path "
                  f"{path_length(poses):.0f} m  (same run, for comparison)")
        _, history = tlfsd.iterate(demos, penalties, n_iterations)
    print("iterative generative learning, per iteration: penalized poses / path length")
    print("  " + "  ".join(f"{h.penalties.mean():.3f} / {path_length(h.poses):.0f} m"
                           for h in history)
          + ("  (penalty-free: stopped)" if history[-1].success else ""))
    gap = np.mean([np.linalg.norm(d.poses[-1] - d.poses[0]) for d in demos])
    if n_success == 0 and gap < 0.05 * demo_length:
        print(f"note: failures only and the demos end {gap:.1f} m from where they start "
              f"(a closed lap): the straight-line prior of TLFSD is nearly a point, so a "
              f"short reproduction near the start can be penalty-free without driving the lap")
    env.close()


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--points", type=positive_int, default=400,
                        help="points N of the timed quadratic problems (default 400)")
    parser.add_argument("--repeats", type=positive_int, default=5,
                        help="timing repeats; the best is reported (default 5)")
    parser.add_argument("--demos", default=None,
                        help="folder of car demonstrations (.npz); default: the shipped set")
    parser.add_argument("--iterations", type=positive_int, default=5,
                        help="iterations of iterative generative learning (default 5)")
    add_options(parser)
    args = parser.parse_args(argv)
    if args.points < 3 or args.repeats < 1 or args.iterations < 1:
        parser.error("--points must be >= 3, --repeats and --iterations >= 1")
    solves = bench_solve(args.points, args.repeats)
    bench_car(args.demos, args.iterations)
    folder = destination(args)
    if folder:
        ship(folder, __file__, argv, summary(solves, args.points))


if __name__ == "__main__":
    main()
