"""Shared-autonomy policy: a push takes over, a release hands back (synthetic wrenches)."""

import numpy as np
import pytest

from lopal.autonomy import TABLE_I, AutonomyFilter, wrench_autonomy
from lopal.shared_autonomy import SharedAutonomyPolicy


class LineDS:
    """A stand-in DS: attraction to the x-axis plus feed-forward along it, slowed to
    s = 0.4 on 0.4 < x < 0.6 (a low-performance stretch)."""

    action_mode = "twist"

    def __init__(self):
        self.speed_scale = 1.0
        self.resets = 0

    def reset(self):
        self.resets += 1
        self.speed_scale = 1.0

    def act(self, pose):
        self.speed_scale = 0.4 if 0.4 < pose[0] < 0.6 else 1.0
        return np.array([0.1 * self.speed_scale, -5.0 * pose[1]])


def push_profile(steps_ramp=100, steps_hold=400, steps_release=1500, peak=20.0):
    """A human push along +y: 0.1 s ramp, held with 0.2 N tremor, then released."""
    rng = np.random.default_rng(1)
    ramp = np.linspace(0.0, peak, steps_ramp)
    hold = peak + 0.2 * rng.standard_normal(steps_hold)
    norms = np.concatenate([ramp, hold, np.zeros(steps_release)])
    wrenches = np.zeros((norms.size, 6))
    wrenches[:, 1] = norms
    return wrenches


def test_push_takes_over_and_release_hands_back():
    ds = LineDS()
    policy = SharedAutonomyPolicy(ds)
    policy.reset()
    wrenches = push_profile()
    pose = np.array([0.0, 0.0])
    compliance, twists = [], []
    for w in wrenches:
        twist = policy.act(pose, w)
        twists.append(twist)
        compliance.append(policy.compliance)
        # the DS keeps its own command: the arbitration acts on stiffness only
        np.testing.assert_array_equal(twist, ds.act(pose))
    compliance = np.array(compliance)
    assert compliance[0] > 0.99  # no force yet: the robot holds full stiffness
    push_end = 500
    assert compliance[push_end - 1] < 0.01  # user in control
    assert np.argmax(compliance < 0.1) < 250  # within 0.25 s at 1 kHz
    released = compliance[push_end:]
    assert np.all(np.diff(released) >= -1e-12)  # stiffness only comes back
    assert released[-1] > 0.999  # the robot resumes full autonomy
    # released: r = r- + r_q (1 - ~0)^2 = 0.022, alpha_h ~ 0.978^n: 1 - alpha_h > 0.9
    # after n = ln(0.1) / ln(0.978) = 103.5 steps
    assert np.argmax(released > 0.9) == pytest.approx(103.5, abs=2)


def test_policy_matches_eq_7_to_9_step_by_step():
    policy = SharedAutonomyPolicy(LineDS())
    policy.reset()
    reference = AutonomyFilter(TABLE_I["r_plus"], TABLE_I["r_minus"], TABLE_I["r_q_minus"])
    rng = np.random.default_rng(3)
    wrenches = rng.normal(0.0, 6.0, size=(300, 6))
    for w in wrenches:
        policy.act(np.zeros(2), w)
        alpha_w = float(wrench_autonomy(np.linalg.norm(w), TABLE_I["a"], TABLE_I["b"],
                                        TABLE_I["c"]))
        assert policy.alpha_w == pytest.approx(alpha_w, rel=1e-12, abs=1e-15)
        assert policy.alpha_h == pytest.approx(reference.update(alpha_w), rel=1e-12)
        assert policy.compliance == pytest.approx(1.0 - reference.alpha_h, rel=1e-12)


def test_no_wrench_keeps_full_stiffness_and_reset_restarts():
    ds = LineDS()
    policy = SharedAutonomyPolicy(ds)
    policy.reset()
    for _ in range(50):
        policy.act(np.zeros(2))
    assert policy.compliance > 0.9999
    policy.reset()
    # a wrench held exactly constant (eq. 9 compares alpha_w with its previous value):
    # one r+ step, then r- steps: 1 - alpha_h = (1 - 0.03) * 0.998^199 = 0.65125
    for _ in range(200):
        policy.act(np.zeros(2), np.array([0, 30.0, 0, 0, 0, 0]))
    assert policy.compliance == pytest.approx(0.97 * 0.998 ** 199, rel=1e-6)
    # the "state" variant keeps r+ while alpha_w > alpha_h: 0.97^200 = 0.00226
    state = SharedAutonomyPolicy(LineDS(), rise_on="state")
    state.reset()
    for _ in range(200):
        state.act(np.zeros(2), np.array([0, 30.0, 0, 0, 0, 0]))
    assert state.compliance == pytest.approx(0.97 ** 200, rel=1e-6)
    policy.reset()
    assert policy.compliance == 1.0 and policy.alpha_w == 0.0 and ds.resets == 3


def test_speed_scale_is_the_user_feedback():
    ds = LineDS()
    policy = SharedAutonomyPolicy(ds)
    policy.reset()
    policy.act(np.array([0.1, 0.0]))
    assert policy.speed_scale == 1.0 and not policy.feedback
    policy.act(np.array([0.5, 0.0]))
    assert policy.speed_scale == pytest.approx(0.4) and policy.feedback
    silent = SharedAutonomyPolicy(LineDS(), speed_feedback=False)
    silent.reset()
    twist = silent.act(np.array([0.5, 0.0]))
    # the DS still slows down; only the feedback to the user is off
    assert twist[0] == pytest.approx(0.04)
    assert silent.speed_scale == 1.0 and not silent.feedback


def test_bad_inputs():
    with pytest.raises(TypeError, match="reset"):
        SharedAutonomyPolicy(object())

    class RawPolicy(LineDS):
        action_mode = "raw"

    with pytest.raises(TypeError, match="twist"):
        SharedAutonomyPolicy(RawPolicy())
    policy = SharedAutonomyPolicy(LineDS())
    policy.reset()
    with pytest.raises(ValueError, match="wrench"):
        policy.act(np.zeros(2), np.array([np.nan, 0, 0, 0, 0, 0]))
    with pytest.raises(ValueError, match="'c'"):
        SharedAutonomyPolicy(LineDS(), c=0.0)
