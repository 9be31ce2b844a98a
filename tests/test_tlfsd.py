"""TLFSD baseline: the cost and its exact solve, the failures-only case, iterative learning."""

import warnings

import numpy as np
import pytest
from scipy.optimize import minimize

import lopal
import lopal_baselines  # noqa: F401  (registers "tlfsd")
from lopal import Demonstration, DemonstrationError
from lopal.ds import DSPolicy
from lopal.methods import DegenerateDataWarning
from lopal_baselines import tlfsd
from lopal_baselines.tlfsd import (
    IndefiniteCostError,
    IndefiniteCostWarning,
    failure_weights,
    has_curvature_margin,
    line_prior,
    quadratic_system,
    resample,
    solve_trajectory,
    split_by_success,
    tlfsd_cost,
    tlfsd_hessian,
)

# Most fits below meet an indefinite cost (and the car laps are closed) on purpose; the
# tests about those warnings use pytest.warns, which sees them regardless.
pytestmark = [pytest.mark.filterwarnings("ignore::lopal_baselines.tlfsd.IndefiniteCostWarning"),
              pytest.mark.filterwarnings("ignore::lopal.methods.DegenerateDataWarning")]


# ----------------------------------------------------------------------------- helpers
def bump(height, penalty, n=120, length=10.0, dt=0.02):
    """A planar demo from (0, 0) to (length, 0) bulging to ``height`` in the middle."""
    t = np.linspace(0.0, 1.0, n)
    poses = np.column_stack([length * t, height * np.sin(np.pi * t)])
    return Demonstration(poses=poses, penalties=np.full(n, float(penalty)), dt=dt)


def random_problem(rng, n=12, d=2, repulsion=0.3):
    """A random TLFSD quadratic: SPD precisions and metrics, weights in [0, 1]."""
    def spd(scale):
        m = rng.normal(size=(n, d, d))
        return scale * (m @ np.transpose(m, (0, 2, 1)) + d * np.eye(d))
    mu_s = rng.normal(size=(n, d))
    mu_f = mu_s + rng.normal(scale=0.5, size=(n, d))
    return dict(mu_s=mu_s, prec_s=spd(1.0), mu_f=mu_f, metric_f=spd(repulsion),
                w=rng.uniform(0, 1, n), K=2.0, start=mu_s[0], end=mu_s[-1])


def analytic_gradient(X, mu_s, prec_s, mu_f, metric_f, w, K):
    """dJ/dX written from the cost formula (not from the implementation's H)."""
    grad = (2 * np.einsum("nij,nj->ni", prec_s, X - mu_s)
            - 2 * w[:, None] * np.einsum("nij,nj->ni", metric_f, X - mu_f))
    diff = np.diff(X, axis=0)
    grad[:-1] -= K * diff
    grad[1:] += K * diff
    return grad


def dense_hessian_without_failures(prob):
    return tlfsd_hessian(prob["prec_s"], prob["metric_f"], np.zeros_like(prob["w"]),
                         prob["K"]).toarray()


# ----------------------------------------------------------------------------- by hand
def test_cost_equals_hand_computed_value():
    # attraction 0 + 0.5^2 * 4 + 0 = 1; repulsion 0 + 0.5 * 0 * 2 + 1 * 1^2 * 2 = 2;
    # spring 3 / 2 * (1 + 1) = 3; J = 1 - 2 + 3 = 2.
    X = np.array([[0.0], [1.0], [2.0]])
    mu_s = np.array([[0.0], [0.5], [2.0]])
    prec_s = np.array([1.0, 4.0, 1.0])[:, None, None]
    mu_f = np.ones((3, 1))
    metric_f = np.full((3, 1, 1), 2.0)
    w = np.array([0.0, 0.5, 1.0])
    assert tlfsd_cost(X, mu_s, prec_s, mu_f, metric_f, w, K=3.0) == pytest.approx(2.0)


def test_cost_uses_full_matrices():
    # Only the middle point differs from the means: [1, 2] A [1, 2]^T with
    # A = [[2, 1], [1, 3]] is 2 + 2 * 2 + 3 * 4 = 18; the spring is 5 / 2 * (5 + 5) = 25.
    X = np.array([[0.0, 0.0], [1.0, 2.0], [0.0, 0.0]])
    prec_s = np.broadcast_to(np.array([[2.0, 1.0], [1.0, 3.0]]), (3, 2, 2))
    zeros = np.zeros((3, 2))
    cost = tlfsd_cost(X, zeros, prec_s, zeros, np.zeros((3, 2, 2)), np.zeros(3), K=5.0)
    assert cost == pytest.approx(18.0 + 25.0)


def test_hessian_and_rhs_equal_hand_computed_system():
    # N = 4, d = 1: free points 1, 2. Blocks 2 (A_n - w_n P_n) = 2 (2 - 0.5 * 1) = 3 and
    # 2 (3 - 1 * 2) = 2, plus K tridiag(-1, 2, -1) with K = 1.5.
    prec_s = np.array([1.0, 2.0, 3.0, 4.0])[:, None, None]
    metric_f = np.array([9.0, 1.0, 2.0, 9.0])[:, None, None]
    w = np.array([0.0, 0.5, 1.0, 0.0])
    mu_s = np.array([[0.0], [1.0], [2.0], [0.0]])
    mu_f = np.array([[0.0], [4.0], [1.0], [0.0]])
    H, b = quadratic_system(mu_s, prec_s, mu_f, metric_f, w, 1.5, np.array([10.0]),
                            np.array([20.0]))
    np.testing.assert_allclose(H.toarray(), [[3 + 3.0, -1.5], [-1.5, 2 + 3.0]])
    # b_1 = 2 * 2 * 1 - 2 * 0.5 * 1 * 4 + 1.5 * 10 = 15; b_2 = 2 * 3 * 2 - 2 * 1 * 2 * 1
    # + 1.5 * 20 = 38.
    np.testing.assert_allclose(b, [15.0, 38.0])


def test_failure_weights_by_hand():
    mu_s = np.array([[0.0, 0.0], [3.0, 4.0], [1.0, 0.0]])
    np.testing.assert_allclose(failure_weights(mu_s, np.zeros((3, 2))), [0.0, 1.0, 0.2])
    np.testing.assert_array_equal(failure_weights(mu_s, mu_s), np.zeros(3))


def test_line_prior_by_hand():
    # Failures 1 above the line with covariance 0.5 I: E||x - line||^2 = 1 + 1 = 2 per
    # point, / d = 2 -> variance 1.
    mu_f = np.array([[0.0, 1.0], [1.0, 1.0], [2.0, 1.0]])
    mu_line, cov_line = line_prior(np.array([0.0, 0.0]), np.array([2.0, 0.0]), mu_f,
                                   np.broadcast_to(0.5 * np.eye(2), (3, 2, 2)))
    np.testing.assert_allclose(mu_line, [[0, 0], [1, 0], [2, 0]])
    np.testing.assert_allclose(cov_line, np.broadcast_to(np.eye(2), (3, 2, 2)))


def test_resample_by_arc_length_skips_pauses_and_by_time_does_not():
    poses = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [3.0, 0.0]])
    np.testing.assert_allclose(resample(poses, 4, "arc_length")[:, 0], [0, 1, 2, 3])
    np.testing.assert_allclose(resample(poses, 4, "time")[:, 0], [0, 1, 1, 3])
    with pytest.raises(ValueError, match="'by' must be"):
        resample(poses, 4, "phase")


def test_split_by_success_is_global():
    clean, almost = bump(1, 0), bump(1, 0)
    almost.penalties[57] = 0.01  # one slightly penalized sample makes a failure
    successes, failures = split_by_success([clean, almost])
    assert successes == [clean] and failures == [almost]


# ----------------------------------------------------------------------------- exact solve
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sparse_solve_equals_a_generic_optimizer(seed):
    prob = random_problem(np.random.default_rng(seed))
    X = solve_trajectory(**prob)
    n, d = prob["mu_s"].shape
    args = {k: prob[k] for k in ("mu_s", "prec_s", "mu_f", "metric_f", "w", "K")}

    def full(z):
        return np.vstack([prob["start"], z.reshape(n - 2, d), prob["end"]])

    def fun(z):
        return tlfsd_cost(full(z), **args)

    def jac(z):
        return analytic_gradient(full(z), **args)[1:-1].ravel()

    z0 = np.linspace(prob["start"], prob["end"], n)[1:-1].ravel()
    result = minimize(fun, z0, jac=jac, method="BFGS", options=dict(gtol=1e-10))
    # BFGS may stop on "precision loss" short of gtol (it does with OpenBLAS's Haswell
    # kernels, 1e-8 from the minimum): judge where it got, not its success flag
    np.testing.assert_allclose(X, full(result.x), atol=1e-6)
    assert fun(X[1:-1].ravel()) <= result.fun + 1e-12 * abs(result.fun)
    np.testing.assert_array_equal(X[[0, -1]], [prob["start"], prob["end"]])
    np.testing.assert_allclose(analytic_gradient(X, **args)[1:-1], 0.0, atol=1e-8)


def test_cost_at_solution_is_below_random_perturbations():
    rng = np.random.default_rng(5)
    prob = random_problem(rng)
    args = {k: prob[k] for k in ("mu_s", "prec_s", "mu_f", "metric_f", "w", "K")}
    X = solve_trajectory(**prob)
    best = tlfsd_cost(X, **args)
    for scale in (1e-3, 1e-1, 1.0):
        for _ in range(20):
            moved = X.copy()
            moved[1:-1] += rng.normal(scale=scale, size=moved[1:-1].shape)
            assert tlfsd_cost(moved, **args) > best


def test_positive_definiteness_test_agrees_with_dense_eigenvalues():
    rng = np.random.default_rng(3)
    verdicts = set()
    for _ in range(40):
        prob = random_problem(rng, n=8, repulsion=rng.uniform(0.1, 3.0))
        H = tlfsd_hessian(prob["prec_s"], prob["metric_f"], prob["w"], prob["K"]).toarray()
        H_s = dense_hessian_without_failures(prob)
        for delta in (0.0, 0.5):
            expected = np.linalg.eigvalsh(H - delta * H_s).min() > 0
            got = has_curvature_margin(prob["prec_s"], prob["metric_f"], prob["w"],
                                       prob["K"], delta)
            assert got == expected
            verdicts.add(got)
        if np.linalg.eigvalsh(H).min() <= 0:
            with pytest.raises(IndefiniteCostError, match="unbounded below"):
                solve_trajectory(**prob)
    assert verdicts == {True, False}  # both cases were exercised


def test_margin_bounds_how_far_failures_push():
    # With H >= delta H_s: ||x - mu_f||_{H_s} <= ||x_s - mu_f||_{H_s} / delta.
    rng = np.random.default_rng(11)
    checked = 0
    for _ in range(30):
        prob = random_problem(rng, n=10, repulsion=rng.uniform(0.1, 2.0))
        if not has_curvature_margin(prob["prec_s"], prob["metric_f"], prob["w"],
                                    prob["K"], 0.5):
            continue
        H_s = dense_hessian_without_failures(prob)
        X = solve_trajectory(**prob)
        X_s = solve_trajectory(**{**prob, "w": np.zeros_like(prob["w"])})

        v, v_s = ((Y - prob["mu_f"])[1:-1].ravel() for Y in (X, X_s))
        norm, norm_s = np.sqrt(v @ H_s @ v), np.sqrt(v_s @ H_s @ v_s)
        assert norm <= norm_s / 0.5 + 1e-9
        assert norm >= norm_s - 1e-9  # repulsion never pulls towards the failures
        checked += 1
    assert checked >= 5


# ----------------------------------------------------------------------------- fit
def test_only_successes_reproduce_their_mean():
    model = tlfsd.fit([bump(1.0, 0), bump(1.2, 0)], n_points=100)
    assert model.n_successes == 2 and model.n_failures == 0 and model.mu_f is None
    np.testing.assert_array_equal(model.weights, 0.0)
    expected = np.column_stack([np.linspace(0, 10, 100), 1.1 * np.sin(np.linspace(0, np.pi, 100))])
    assert np.abs(model.trajectory - expected).max() < 0.05


def test_one_success_one_failure_stays_near_the_success_and_away_from_the_failure():
    with pytest.warns(IndefiniteCostWarning):
        model = tlfsd.fit([bump(1.0, 0), bump(1.5, 1)], n_points=100)
    success = bump(1.0, 0, n=100).poses
    failure = bump(1.5, 1, n=100).poses
    X = model.trajectory
    d_success = np.linalg.norm(X - success, axis=1)
    d_failure = np.linalg.norm(X - failure, axis=1)
    assert np.all(d_success[5:-5] < d_failure[5:-5])
    assert d_success.max() < 0.5  # half the success-failure gap at most
    # pushed to the side opposite the failure (which lies above the success)
    assert np.all(X[10:-10, 1] < success[10:-10, 1])


def test_failures_only_pushes_away_from_the_failures_beyond_the_line():
    demos = [bump(1.0, 1), bump(1.3, 1)]
    distances = []
    for delta in (0.9, 0.5, 0.2):
        with pytest.warns(IndefiniteCostWarning):
            model = tlfsd.fit(demos, n_points=100, min_curvature=delta)
        assert model.failures_only and model.n_successes == 0
        np.testing.assert_allclose(model.mu_s[:, 1], 0.0, atol=1e-12)  # the straight line
        np.testing.assert_allclose(model.mu_s[:, 0], np.linspace(0, 10, 100))
        distances.append(np.linalg.norm(model.trajectory - model.mu_f, axis=1).mean())
        line_distance = np.linalg.norm(model.mu_s - model.mu_f, axis=1).mean()
        assert distances[-1] > line_distance
        assert np.all(model.trajectory[5:-5, 1] < 0)  # the failures bulge upwards
    assert distances[0] < distances[1] < distances[2]  # a weaker margin pushes farther


def test_indefinite_cost_raises_or_is_fixed_as_asked():
    demos = [bump(1.0, 0), bump(1.5, 1)]
    with pytest.raises(IndefiniteCostError, match="unbounded below"):
        tlfsd.fit(demos, on_indefinite="raise")
    for mode in ("stiffen", "scale_weights"):
        with pytest.warns(IndefiniteCostWarning, match="stiffened|scaled") as record:
            model = tlfsd.fit(demos, on_indefinite=mode)
        assert model.adjustment == str(record[0].message)
        prec_s = np.linalg.inv(model.cov_s)
        metric_f = np.linalg.inv(model.cov_f)
        raw_w = failure_weights(model.mu_s, model.mu_f)
        assert has_curvature_margin(prec_s, metric_f, model.weights, model.K, 0.5)
        if mode == "stiffen":
            assert model.K > model.K_requested and model.weight_scale == 1.0
            # the smallest K that works, to within the bisection's 0.1 %
            assert not has_curvature_margin(prec_s, metric_f, raw_w, 0.99 * model.K, 0.5)
        else:
            assert model.K == model.K_requested and 0 < model.weight_scale < 1
            np.testing.assert_allclose(model.weights, model.weight_scale * raw_w)
            assert not has_curvature_margin(prec_s, metric_f, 1.01 * model.weights,
                                            model.K, 0.5)


def test_released_code_metric_is_available():
    demos = [bump(1.0, 0), bump(1.5, 1)]
    with warnings.catch_warnings():
        warnings.simplefilter("error", IndefiniteCostWarning)
        model = tlfsd.fit(demos, n_points=100, failure_metric="covariance")
    # Sigma_f (tiny, in m^2) instead of its inverse barely repels: the success is kept.
    assert np.abs(model.trajectory - bump(1.0, 0, n=100).poses).max() < 0.05


# ----------------------------------------------------------------------------- bad input
def test_degenerate_inputs_give_clear_errors():
    good = bump(1.0, 0)
    with pytest.raises(ValueError, match="at least one demonstration"):
        tlfsd.fit([])
    with pytest.raises(TypeError, match=r"demos\[1\] is a ndarray"):
        tlfsd.fit([good, np.zeros((5, 2))])
    broken = bump(1.0, 1)
    broken.poses[7, 1] = np.nan
    with pytest.raises(DemonstrationError, match=r"demos\[1\].*'poses'.*NaN"):
        tlfsd.fit([good, broken])
    three_d = Demonstration(poses=np.zeros((50, 3)), penalties=np.zeros(50))
    with pytest.raises(ValueError, match=r"different pose dimensions.*demos\[1\]: d=3"):
        tlfsd.fit([good, three_d])
    with pytest.raises(ValueError, match=r"demos\[0\] has 1 pose"):
        tlfsd.fit([Demonstration(poses=np.zeros((1, 2)), penalties=np.zeros(1))])
    for bad, match in ((dict(failure_metric="mahalanobis"), "failure_metric"),
                       (dict(on_indefinite="ignore"), "on_indefinite"),
                       (dict(min_curvature=1.0), "min_curvature"),
                       (dict(n_points=2), "n_points"),
                       (dict(K=-1.0), "K must be"),
                       (dict(endpoints=np.zeros(2)), "endpoints"),
                       (dict(n_points=5, n_components=8), "n_components=8 exceeds")):
        with pytest.raises(ValueError, match=match):
            tlfsd.fit([good], **bad)


def test_single_and_stationary_demos_give_valid_results():
    model = tlfsd.fit([bump(1.0, 1)], n_points=60)  # one failure: the line, pushed away
    assert np.all(np.isfinite(model.trajectory))
    np.testing.assert_allclose(model.trajectory[[0, -1]], [[0, 0], [10, 0]], atol=1e-9)
    still = Demonstration(poses=np.tile([2.0, -1.0], (40, 1)), penalties=np.zeros(40))
    model = tlfsd.fit([still], n_points=20)
    np.testing.assert_allclose(model.trajectory, np.tile([2.0, -1.0], (20, 1)), atol=1e-9)


def test_failures_only_on_a_closed_loop_warns_that_the_line_is_a_point():
    angle = np.linspace(0, 2 * np.pi, 200)
    laps = [Demonstration(poses=r * np.column_stack([np.cos(angle), np.sin(angle)]),
                          penalties=np.ones(200)) for r in (1.0, 1.2)]
    with pytest.warns(DegenerateDataWarning, match="closed loop"):
        model = tlfsd.fit(laps)
    assert np.ptp(model.mu_s, axis=0).max() < 1e-9  # the "line" is one point
    with warnings.catch_warnings():
        warnings.simplefilter("error", DegenerateDataWarning)
        tlfsd.fit(laps[:1] + [Demonstration(poses=laps[1].poses, penalties=np.zeros(200))])


def test_user_endpoints_are_kept():
    model = tlfsd.fit([bump(1.0, 0)], n_points=50, endpoints=[[0.0, 0.5], [10.0, -0.5]])
    np.testing.assert_array_equal(model.trajectory[[0, -1]], [[0.0, 0.5], [10.0, -0.5]])


# ----------------------------------------------------------------------------- registry
def test_registry_round_trip_gives_reference_and_policy():
    # A straight 10 m line in 101 samples at dt = 0.1 s: duration 10.1 s.
    n = 101
    poses = np.column_stack([np.linspace(0, 10, n), np.zeros(n)])
    demo = Demonstration(poses=poses, penalties=np.zeros(n), dt=0.1)
    model = lopal.fit([demo], "tlfsd", n_points=50)
    assert model.method == "tlfsd"
    ref = model.reference(40)
    assert isinstance(ref, lopal.Reference)
    np.testing.assert_allclose(ref.phase, np.linspace(0, 1, 40))
    np.testing.assert_array_equal(ref.performance, np.ones(40))
    np.testing.assert_allclose(ref.twist[:, 0], 10 / 10.1, rtol=1e-3)
    np.testing.assert_allclose(ref.twist[:, 1], 0.0, atol=1e-6)
    policy = model.policy(M=40)
    assert isinstance(policy, DSPolicy) and policy.action_mode == "twist"
    policy.reset()
    twist = policy.act(np.array([0.0, 0.5]))
    assert twist.shape == (2,) and twist[0] > 0 and twist[1] < 0  # forward, back to line
    assert policy.speed_scale == 1.0


def test_reference_twist_of_a_rotation_is_angular_velocity():
    # 6-D poses turning 1 rad about z at a fixed position in 100 samples of 0.02 s.
    n = 100
    poses = np.zeros((n, 6))
    poses[:, 5] = np.linspace(0.0, 1.0, n)
    model = tlfsd.fit([Demonstration(poses=poses, penalties=np.zeros(n), dt=0.02)],
                      n_points=50, n_components=4)
    ref = model.reference(30)
    np.testing.assert_allclose(ref.twist[:, 5], 1.0 / (n * 0.02), rtol=1e-3)
    np.testing.assert_allclose(ref.twist[:, :5], 0.0, atol=1e-6)


def test_rotation_vectors_across_pi_are_unwrapped_before_averaging():
    from scipy.spatial.transform import Rotation

    # Two demos turning about z from 3.0 to 3.3 rad; scipy wraps their rotation vectors
    # to (-pi, pi], so each has a jump of 2 pi, and a raw average would be meaningless.
    n = 80
    angle = np.linspace(3.0, 3.3, n)
    demos = []
    for x_offset in (0.0, 0.02):
        poses = np.zeros((n, 6))
        poses[:, 0] = np.linspace(0, 1, n) + x_offset
        poses[:, 3:] = Rotation.from_rotvec(angle[:, None] * [0, 0, 1]).as_rotvec()
        demos.append(Demonstration(poses=poses, penalties=np.zeros(n)))
    assert np.abs(np.diff(demos[0].poses[:, 5])).max() > 6  # the jump is there
    model = tlfsd.fit(demos, n_points=60, n_components=4)
    expected = Rotation.from_rotvec(np.linspace(3.0, 3.3, 60)[:, None] * [0, 0, 1])
    error = (Rotation.from_rotvec(model.trajectory[:, 3:]) * expected.inv()).magnitude()
    assert error.max() < 0.01


# ----------------------------------------------------------------------------- iterate
def test_iterate_stops_at_the_first_penalty_free_reproduction():
    calls = []

    def evaluate(poses):
        calls.append(poses)
        return np.zeros(len(poses))
    model, history = tlfsd.iterate([bump(1.0, 1)], evaluate, n_iterations=5, n_points=40)
    assert len(history) == 1 and len(calls) == 1 and history[0].success
    assert history[0].model is model
    np.testing.assert_array_equal(calls[0], model.trajectory)


def test_iterate_adds_failed_reproductions_to_the_failures_and_refits():
    def evaluate(poses):
        return (poses[:, 1] > -0.05).astype(float)  # only a dip below y = -0.05 is safe

    demos = [bump(1.0, 1)]
    model, history = tlfsd.iterate(demos, evaluate, n_iterations=3, n_points=40)
    assert len(history) == 3 and not any(h.success for h in history)
    assert [h.model.n_failures for h in history] == [1, 2, 3]
    assert model is history[-1].model
    # iteration 1 is exactly a fit on the demos plus reproduction 0 (as a failure)
    first = Demonstration(poses=history[0].poses, penalties=history[0].penalties)
    refit = tlfsd.fit(demos + [first], n_points=40)
    np.testing.assert_allclose(history[1].poses, refit.trajectory)
    assert not np.allclose(history[1].poses, history[0].poses)


def test_iterate_puts_the_penalty_free_reproduction_in_the_successes():
    verdicts = iter([1.0, 0.0])  # the first reproduction fails, the second succeeds

    def evaluate(poses):
        return np.full(len(poses), next(verdicts))

    model, history = tlfsd.iterate([bump(1.0, 1)], evaluate, n_iterations=5, n_points=40)
    assert [h.success for h in history] == [False, True]
    assert model is history[1].model and model.n_failures == 2


def test_iterate_checks_the_evaluation():
    with pytest.raises(ValueError, match=r"shape \(40,\)"):
        tlfsd.iterate([bump(1.0, 1)], lambda p: np.zeros(3), n_points=40)
    with pytest.raises(ValueError, match=r"in \[0, 1\]"):
        tlfsd.iterate([bump(1.0, 1)], lambda p: np.full(len(p), np.nan), n_points=40)
    with pytest.raises(ValueError, match="n_iterations"):
        tlfsd.iterate([bump(1.0, 1)], lambda p: np.zeros(len(p)), n_iterations=0)


# ----------------------------------------------------------------------------- envs
def test_policy_drives_the_car_through_the_twist_interface():
    import gymnasium as gym

    import lopal_envs  # noqa: F401  (registers the envs)
    from lopal_envs.rollout import rollout, twist_controller

    env = gym.make("lopal/CarTrack-v0", action_mode="velocity")
    track = env.unwrapped.track
    length = 0.25 * track.length  # a quarter lap along the centerline at 10 m/s
    demo = Demonstration(poses=track.point_at(np.linspace(0, length, 250)),
                         penalties=np.zeros(250), dt=length / 10.0 / 250)
    model = lopal.fit([demo], "tlfsd")
    assert not np.any(env.unwrapped.pose_penalties(model.reference().poses))
    steps = int(length / 10.0 / env.unwrapped.dt)
    record = rollout(env, twist_controller(env, model.policy()), seed=0, max_steps=steps)
    env.close()
    assert not np.any(record.penalties)
    assert record.observations[-1][-1] > 0.05  # progress: the car followed the road


def test_shipped_car_demos_reproduce_the_papers_finding():
    import gymnasium as gym

    import lopal_envs

    try:
        demos = lopal_envs.default_demos("lopal/CarTrack-v0")
    except (DemonstrationError, FileNotFoundError):
        pytest.skip("the shipped car demonstrations are not there yet")
    env = gym.make("lopal/CarTrack-v0")
    penalties = env.unwrapped.pose_penalties
    model = lopal.fit(demos, "tlfsd")
    generated = penalties(model.reference().poses).mean()
    env.close()
    if model.failures_only:
        # Sec. IV-C: with failed demos only, TLFSD gets more penalties than the demos.
        assert generated > np.mean([penalties(d.poses).mean() for d in demos])
    else:
        # a successful demo exists: TLFSD can replicate it without penalties
        assert generated < 0.05
