"""Paper-fidelity options (issue 12) against values computed by hand: eq. 3's three
variants, the single-pass Butterworth, global nearest search, the 1 kHz arbitration,
the paper preset and degenerate demonstrations."""

import math
from pathlib import Path

import numpy as np
import pytest

import lopal
from lopal import Demonstration, DemonstrationError, Reference
from lopal.autonomy import TABLE_I, Arbitration
from lopal.ds import DSPolicy
from lopal.gmm import GMM
from lopal.interpolation import lowpass
from lopal.methods import TrajectoryModel, check_params
from lopal.presets import PARAMETERS, PRESETS, preset_table, resolve_preset

DOCS = Path(__file__).resolve().parents[1] / "docs"


# ---------------------------------------------------------------- eq. 2-3
def _normal(x, mean, var):
    return math.exp(-0.5 * (x - mean) ** 2 / var) / math.sqrt(2 * math.pi * var)


@pytest.fixture()
def two_component_gmm():
    # [phase, l, x]; both components have the same phase marginal (so phase drops out
    # of the responsibilities) and no l-x correlation (so each predicts its own x mean).
    # A: perfect samples (l = 1, var 0.01) at x = 0; B: poor and spread (l = 0.5,
    # var 0.09) at x = 5.
    means = np.array([[0.5, 1.0, 0.0], [0.5, 0.5, 5.0]])
    covs = np.array([np.diag([0.1, 0.01, 0.2]), np.diag([0.1, 0.09, 0.2])])
    return GMM(np.array([0.5, 0.5]), means, covs)


def _by_hand_x(l_query, var_a, var_b):
    """x of eq. 3 at l_query: h_B * 5 with h from the l-densities of A and B."""
    p_a, p_b = _normal(l_query, 1.0, var_a), _normal(l_query, 0.5, var_b)
    return 5.0 * p_b / (p_a + p_b)


def test_eq2_l_ref_of_the_mixture_by_hand(two_component_gmm):
    # mean 0.75; var = mean of the variances + spread of the means = 0.05 + 0.0625.
    ref = TrajectoryModel("lp-gmr", two_component_gmm, 1, 1.0).reference(M=3)
    np.testing.assert_allclose(ref.performance, 0.75 + 2 * math.sqrt(0.1125))


def test_eq3_paper_conditions_on_the_unclipped_target_and_follows_the_wide_component(
        two_component_gmm):
    l_ref = 0.75 + 2 * math.sqrt(0.1125)  # 1.4208, beyond every sample's l
    ref = TrajectoryModel("lp-gmr", two_component_gmm, 1, 1.0, eq3="paper").reference(M=3)
    expected = _by_hand_x(l_ref, 0.01, 0.09)
    np.testing.assert_allclose(ref.poses[:, 0], expected, rtol=1e-10)
    assert expected > 4.5  # h_B = 0.954: the literal eq. 3 follows the poor component


def test_eq3_clip_conditions_on_one(two_component_gmm):
    ref = TrajectoryModel("lp-gmr", two_component_gmm, 1, 1.0, eq3="clip").reference(M=3)
    expected = _by_hand_x(1.0, 0.01, 0.09)
    np.testing.assert_allclose(ref.poses[:, 0], expected, rtol=1e-10)
    assert expected < 0.5  # h_A = 0.923
    # eq. 2's target itself is not clipped (the performance the policy reads).
    np.testing.assert_allclose(ref.performance, 0.75 + 2 * math.sqrt(0.1125))


def test_eq3_widen_adds_the_bandwidth_to_every_l_variance(two_component_gmm):
    l_ref = 0.75 + 2 * math.sqrt(0.1125)
    model = TrajectoryModel("lp-gmr", two_component_gmm, 1, 1.0, eq3="widen",
                            performance_bandwidth=0.3)
    expected = _by_hand_x(l_ref, 0.01 + 0.09, 0.09 + 0.09)
    np.testing.assert_allclose(model.reference(M=3).poses[:, 0], expected, rtol=1e-10)
    assert 0.5 < expected < 1.0  # h_A = 0.854


def test_eq3_modes_reach_the_reference_through_fit():
    x = np.linspace(0, 10, 200)
    good = Demonstration(poses=np.column_stack([x, 0 * x + 0.1]), penalties=np.zeros(200))
    bad_pen = ((x > 4) & (x < 6)).astype(float)
    bad = Demonstration(poses=np.column_stack([x, -0.1 + 2 * bad_pen]), penalties=bad_pen)
    # K = 40: a component spans ~5 samples of each demo, one per demo and slot
    refs = {mode: lopal.fit([good, bad], "lp-gmr", eq3=mode, n_components=40
                            ).reference(M=200)
            for mode in ("paper", "clip", "widen")}
    assert {lopal.fit([good], "lp-gmr", eq3=m).eq3 for m in refs} == set(refs)
    # In the middle of the bad demo's penalized detour (y = 1.9) the good demo is at
    # y = 0.1, and eq. 2 asks for l_ref = 1.49 there. The literal eq. 3 follows the
    # detour: the bad demo's component is the wide one in l. clip and widen follow the
    # good demo.
    def middle(ref):
        return ref.poses[(ref.poses[:, 0] > 4.7) & (ref.poses[:, 0] < 5.3), 1]

    np.testing.assert_allclose(middle(refs["paper"]), 1.9, atol=0.01)
    np.testing.assert_allclose(middle(refs["clip"]), 0.1, atol=0.01)
    np.testing.assert_allclose(middle(refs["widen"]), 0.1, atol=0.01)
    with pytest.raises(ValueError, match="eq3"):
        lopal.fit([good], "lp-gmr", eq3="literal")


# ---------------------------------------------------------------- eq. 4's low-pass
def _steady_gain_and_phase(mode, fs=100.0, cutoff=2.0):
    t = np.arange(0, 30, 1 / fs)
    x = np.sin(2 * np.pi * cutoff * t)
    y = lowpass(x[:, None], fs, cutoff, mode=mode)[:, 0]
    inner = slice(int(10 * fs), int(20 * fs))  # away from both ends
    basis = np.column_stack([np.sin(2 * np.pi * cutoff * t), np.cos(2 * np.pi * cutoff * t)])
    (a, b), *_ = np.linalg.lstsq(basis[inner], y[inner], rcond=None)
    return math.hypot(a, b), math.degrees(math.atan2(b, a))


def test_single_pass_butterworth_is_minus_3_db_and_90_degrees_late_at_the_cutoff():
    gain, phase_deg = _steady_gain_and_phase("single-pass")
    assert 20 * math.log10(gain) == pytest.approx(-3.0103, abs=0.01)  # 1 / sqrt(2)
    assert phase_deg == pytest.approx(-90.0, abs=0.5)  # 2nd order at its cutoff


def test_zero_phase_filtfilt_is_minus_6_db_without_lag_at_the_cutoff():
    gain, phase_deg = _steady_gain_and_phase("zero-phase")
    assert 20 * math.log10(gain) == pytest.approx(-6.0206, abs=0.01)  # (1 / sqrt(2))^2
    assert phase_deg == pytest.approx(0.0, abs=0.5)


def test_low_pass_ends():
    fs, cutoff, slope = 100.0, 2.0, 3.0
    t = np.arange(0, 5, 1 / fs)
    ramp = np.column_stack([1.0 + slope * t])
    single = lowpass(ramp, fs, cutoff, mode="single-pass")
    # Start: the filter starts in its steady state at the first sample: the first
    # sample is kept, and a signal at rest at the start has no start-up transient.
    assert single[0, 0] == pytest.approx(ramp[0, 0], abs=1e-12)
    at_rest = np.column_stack([np.r_[np.full(100, 2.0), 2.0 + slope * t[:400]]])
    np.testing.assert_allclose(lowpass(at_rest, fs, cutoff, mode="single-pass")[:100], 2.0,
                               atol=1e-12)
    # End: a ramp lags by the DC group delay of a 2nd-order Butterworth,
    # sqrt(2) / (2 pi f_c) = 0.1125 s, i.e. 0.3376 m short at 3 m/s.
    lag = math.sqrt(2) / (2 * math.pi * cutoff)
    assert ramp[-1, 0] - single[-1, 0] == pytest.approx(slope * lag, rel=0.02)
    # filtfilt keeps both end samples; "none" is the identity.
    np.testing.assert_allclose(lowpass(ramp, fs, cutoff, mode="zero-phase")[[0, -1]],
                               ramp[[0, -1]], atol=1e-6)
    np.testing.assert_array_equal(lowpass(ramp, fs, cutoff, mode="none"), ramp)
    with pytest.raises(ValueError, match="mode"):
        lowpass(ramp, fs, cutoff, mode="causal")


def test_lowpass_options_reach_the_lp_gmr_i_reference():
    x = np.linspace(0, 10, 300)
    demo = Demonstration(poses=np.column_stack([x, np.sin(x)]), penalties=np.zeros(300))
    none = lopal.fit([demo], "lp-gmr+i", lowpass="none").reference(M=300)
    single = lopal.fit([demo], "lp-gmr+i", lowpass="single-pass").reference(M=300)
    zero = lopal.fit([demo], "lp-gmr+i", lowpass="zero-phase").reference(M=300)
    rate = 299 / 6.0  # (M - 1) / duration: 300 samples at 1/50 s
    np.testing.assert_allclose(single.poses, lowpass(none.poses, rate, 2.0,
                                                     mode="single-pass"))
    np.testing.assert_allclose(zero.poses, lowpass(none.poses, rate, 2.0))
    # A declared rate: the reference of 300 samples filtered as if sampled at 1 kHz
    # (a 2 Hz cutoff then removes almost nothing of this slow path).
    fast = lopal.fit([demo], "lp-gmr+i", lowpass="single-pass",
                     lowpass_rate=1000.0).reference(M=300)
    np.testing.assert_allclose(fast.poses, lowpass(none.poses, 1000.0, 2.0,
                                                   mode="single-pass"))
    with pytest.raises(ValueError, match="lowpass_rate"):
        lopal.fit([demo], "lp-gmr+i", lowpass_rate=-1.0)


# ---------------------------------------------------------------- eq. 5's search
def test_global_nearest_search_jumps_where_the_window_does_not():
    s = np.linspace(0, 10, 1001)
    poses = np.column_stack([s, 0 * s])
    ref = Reference(phase=s / 10, poses=poses, performance=np.ones(1001),
                    twist=np.tile([1.0, 0.0], (1001, 1)))
    window = DSPolicy(ref, search_window=50)
    paper = DSPolicy(ref, search_window=None)
    for policy in (window, paper):
        policy.act([1.0, 0.2])
        assert policy.index == 100
        policy.act([8.0, 0.2])  # pushed far ahead (a user's correction, say)
    assert paper.index == 800  # the nearest of the whole reference (k-d tree)
    assert window.index == 149  # the window's last sample
    paper.act([2.0, 0.0])  # and back: the paper's rule has no monotonic progress
    assert paper.index == 200


# ---------------------------------------------------------------- eq. 8-9 at 1 kHz
def test_arbitration_at_1_khz_gives_0_204_after_100_ms_of_held_wrench():
    arbitration = Arbitration(substeps=1)
    wrench = np.array([40.0, 0, 0, 0, 0, 0])  # far above a + b: alpha_w = 1 in floats
    alpha_h = [arbitration.step(wrench) for _ in range(100)]
    assert arbitration.alpha_w == 1.0
    # Step 1 is a rise (alpha_w from 0 to 1): r+ = 0.03. Steps 2-100 see alpha_w
    # unchanged: r- + r_q- (1 - 1)^2 = 0.002. So 1 - alpha_h = 0.97 * 0.998^99.
    assert alpha_h[0] == pytest.approx(0.03, abs=1e-12)
    by_hand = 1 - (1 - TABLE_I["r_plus"]) * (1 - TABLE_I["r_minus"]) ** 99
    assert alpha_h[-1] == pytest.approx(by_hand, abs=1e-12)
    assert alpha_h[-1] == pytest.approx(0.204, abs=5e-4)


def test_arbitration_at_100_hz_substeps_10_gives_0_384_after_100_ms():
    arbitration = Arbitration(substeps=10)
    wrench = np.array([40.0, 0, 0, 0, 0, 0])
    for _ in range(10):  # 10 env steps of 10 ms
        arbitration.step(wrench)
    # The first update applies the rise's r+ for all 10 ms: 1 - 0.97^10; then 9 x 10 ms
    # of r-: 1 - alpha_h = 0.97^10 * 0.998^90 (about twice the early rise of 1 kHz).
    by_hand = 1 - 0.97 ** 10 * 0.998 ** 90
    assert arbitration.alpha_h == pytest.approx(by_hand, abs=1e-12)
    assert arbitration.alpha_h == pytest.approx(0.384, abs=5e-4)


# ---------------------------------------------------------------- presets
def straight(n=300, offset=0.0, penalized=(4, 6)):
    x = np.linspace(0, 10, n)
    pen = ((x > penalized[0]) & (x < penalized[1])).astype(float)
    return Demonstration(poses=np.column_stack([x, offset + pen]), penalties=pen)


def test_paper_preset_is_table_i_and_the_literal_equations():
    paper = PRESETS["paper"]
    assert (paper["q"], paper["n_components"], paper["l_th"]) == (3, 95, 0.7)
    assert (paper["delta"], paper["s_min"]) == (45, 0.4)
    assert (paper["k_ds_translation"], paper["k_ds_rotation"]) == (47.0, 27.0)
    assert (paper["cutoff_hz"], paper["lowpass"], paper["eq3"]) == (2.0, "single-pass",
                                                                    "paper")
    assert paper["search_window"] is None
    assert set(PRESETS["default"]) == set(paper) == set(PARAMETERS)


def test_fit_with_the_paper_preset():
    demos = [straight(), straight(offset=0.2, penalized=(1, 2))]
    model = lopal.fit(demos, "lp-gmr+i", preset="paper")
    assert model.gmm.n_components == 95
    assert (model.eq3, model.lowpass) == ("paper", "single-pass")
    assert model.policy().search_window is None
    # Explicit parameters override the preset, and policy() overrides the model's.
    clipped = lopal.fit(demos, "lp-gmr+i", preset="paper", eq3="clip", n_components=10)
    assert (clipped.eq3, clipped.gmm.n_components, clipped.lowpass) == ("clip", 10,
                                                                        "single-pass")
    assert model.policy(search_window=20).search_window == 20
    # None and "default" are the project defaults.
    default = lopal.fit(demos, "lp-gmr+i")
    assert default.eq3 == PRESETS["default"]["eq3"]
    assert lopal.fit(demos, "lp-gmr+i", preset="default").eq3 == default.eq3
    np.testing.assert_array_equal(
        default.reference(100).poses,
        lopal.fit(demos, "lp-gmr+i", preset="default").reference(100).poses)
    with pytest.raises(ValueError, match="preset"):
        lopal.fit(demos, "gmr", preset="paper2026")
    with pytest.raises(TypeError, match="n_component"):
        lopal.fit(demos, "gmr", n_component=5)


def test_n_samples_median_keeps_the_demo_resolution():
    demos = [straight(n=90), straight(n=90, offset=0.1)]
    # "auto": median 90 clipped up to 100 samples -> K = 100 // 5 = 20;
    # "median": 90 samples -> K = 18.
    # 6-D poses: "auto" is clip(n_samples // 5, 4, 40)
    six = [Demonstration(poses=np.column_stack([d.poses, np.zeros((len(d), 4))]),
                         penalties=d.penalties) for d in demos]
    assert lopal.fit(six, "gmr").gmm.n_components == 20
    assert lopal.fit(six, "gmr", n_samples="median").gmm.n_components == 18
    # planar poses: Table I's 95, at most the 2 x 100 aligned samples
    assert lopal.fit(demos, "gmr").gmm.n_components == 95
    assert lopal.fit(demos[:1], "gmr", n_samples=60).gmm.n_components == 60
    with pytest.raises(ValueError, match="n_samples"):
        lopal.fit(demos, "gmr", n_samples="all")


def test_performance_bandwidth_auto_is_0_1_for_planar_and_0_3_for_6d_poses():
    demos = [straight(), straight(offset=0.2, penalized=(1, 2))]
    six = [Demonstration(poses=np.column_stack([d.poses, np.zeros((len(d), 4))]),
                         penalties=d.penalties) for d in demos]
    assert lopal.fit(demos, "lp-gmr", n_components=10).performance_bandwidth == 0.1
    assert lopal.fit(six, "lp-gmr", n_components=10).performance_bandwidth == 0.3
    assert lopal.fit(six, "lp-gmr", n_components=10,
                     performance_bandwidth=0.2).performance_bandwidth == 0.2
    # The fit resolves "auto" to the same reference as the number it stands for.
    model = lopal.fit(demos, "lp-gmr", n_components=10)
    unresolved = TrajectoryModel("lp-gmr", model.gmm, 2, model.duration,
                                 performance_bandwidth="auto")
    np.testing.assert_array_equal(unresolved.reference(50).poses, model.reference(50).poses)
    assert PRESETS["paper"]["performance_bandwidth"] == 0.3  # unused: eq3="paper"
    with pytest.raises(ValueError, match="performance_bandwidth"):
        lopal.fit(demos, "lp-gmr", performance_bandwidth="wide")


def test_resolve_preset_splits_fit_and_policy_parameters():
    fit_params, policy_params = resolve_preset("paper", {"search_window": 7, "q": 2})
    assert policy_params["search_window"] == 7 and fit_params["q"] == 2
    assert "search_window" not in fit_params and "q" not in policy_params


def test_fidelity_doc_shows_the_declared_preset_table():
    # docs/fidelity.md shows lopal.presets.PARAMETERS as it is (regenerate it with
    # `python -c "from lopal.presets import preset_table; print(preset_table())"`).
    assert preset_table() in (DOCS / "fidelity.md").read_text()
    assert all(f"| `{name}` |" in preset_table() for name in PARAMETERS)


# ---------------------------------------------------------------- degenerate demos
def test_too_short_demo_names_its_file(tmp_path):
    path = Demonstration(poses=np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]),
                         penalties=np.zeros(3)).save(tmp_path / "short.npz")
    demos = [straight(), lopal.load_demos([path])[0]]
    with pytest.raises(DemonstrationError, match=r"short\.npz.*3 samples.*at least 7"):
        lopal.fit(demos, "lp-gmr+i")
    # A smaller eq. 1 window needs fewer samples: q = 1 needs 3.
    assert lopal.fit(demos, "gmr", q=1).reference(10).poses.shape == (10, 2)


def test_motionless_demo_is_an_error_naming_its_file(tmp_path):
    Demonstration(poses=np.ones((500, 2)), penalties=np.zeros(500)).save(
        tmp_path / "still.npz")
    for method in ("gmr", "lp-gmr+i"):
        with pytest.raises(DemonstrationError, match=r"still\.npz.*zero path length"):
            lopal.fit(lopal.load_demos(tmp_path), method)
    # In memory (no file), the index names it.
    with pytest.raises(DemonstrationError, match=r"demos\[1\].*zero path length"):
        lopal.fit([straight(), Demonstration(poses=np.ones((50, 2)),
                                             penalties=np.zeros(50))], "gmr")


@pytest.mark.parametrize("params, message", [
    ({"s_min": 2}, "s_min must lie in"), ({"delta": -1}, "delta"),
    ({"search_window": 0}, "search_window"), ({"l_th": 1.5}, "l_th must lie in"),
    ({"reg_covar": 0}, "reg_covar must be a positive number"),
    ({"n_init": 0}, "n_init must be an integer"), ({"prune_threshold": np.nan}, "prune_threshold"),
    ({"rotation_length": -0.1}, "rotation_length"), ({"q": 0}, "q must be"),
    ({"eq3": "literal"}, "eq3 must be one of"), ({"preset": "table-i"}, "preset")])
def test_check_params_refuses_what_fit_or_its_policy_would_without_data(params, message):
    with pytest.raises(ValueError, match=message):
        check_params(**params)
    x = np.linspace(0, 10, 60)
    demos = [Demonstration(poses=np.column_stack([x, 0 * x]), penalties=np.zeros(60))]
    with pytest.raises(ValueError, match=message):  # fit (or its policy) says the same
        lopal.fit(demos, "lp-gmr+i", **params).policy()


def test_check_params_passes_both_presets_and_names_an_unknown_parameter():
    check_params()
    check_params(preset="paper", s_min=0.0, l_th=1.0)
    with pytest.raises(TypeError, match="s_mim"):
        check_params(s_mim=0.2)
