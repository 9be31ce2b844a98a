"""The simulated user: force law by hand, delay, fatigue, presets, corrective mode."""

import numpy as np
import pytest

from lopal.autonomy import Arbitration
from lopal_envs.pipe.env import PipeTraceEnv
from lopal_envs.pipe.task import PIPE_RADIUS, TIP_RADIUS, PipeGeometry
from lopal_envs.pipe.user import PARTICIPANTS, SimulatedUser, UserParams

STRAIGHT = PipeGeometry(np.array([[0.5, -0.2, 0.3], [0.5, 0.2, 0.3]]), support_fractions=())
TANGENT = np.array([0.0, 1.0, 0.0])
CONTACT = PIPE_RADIUS + TIP_RADIUS


def calm_user(**kw):
    """No tremor, no lapses: the deterministic part of the force law."""
    return SimulatedUser(UserParams(tremor=0.0, lapse_rate=0.0, **kw))


def hand_only(**kw):
    """The hand's spring and damper alone: no voluntary push or steering, no stiffening."""
    return calm_user(push_gain=0.0, steer_gain=0.0, escalation=1.0, **kw)


def test_force_law_by_hand_with_fatigue():
    user = hand_only(stiffness=200.0, damping=30.0, speed=0.05, press_depth=0.004,
                     fatigue=0.1, max_force=100.0, lookahead=0.03, mode="kinesthetic")
    dt = 0.01
    user.reset(np.random.default_rng(0), STRAIGHT, dt, np.eye(3))
    pos = np.array([0.51, 0.0, 0.3 + CONTACT + 0.01])  # 1 cm to the side, 1 cm high
    w = user.wrench(pos, np.eye(3), np.zeros(6), 0.0, 1.0)
    # intended point: on the axis line, CONTACT - press above it; only the error
    # perpendicular to the pipe is fed back; progress comes from damping at 5 cm/s
    err = np.array([-0.01, 0.0, -0.01 - 0.004])
    strength = 1.0 / (1.0 + 0.1 * dt)
    np.testing.assert_allclose(w[:3], strength * 200.0 * err + 30.0 * 0.05 * TANGENT, atol=1e-9)
    np.testing.assert_allclose(w[3:], 0.0, atol=1e-12)  # upright already
    for _ in range(999):  # 10 s later, tired: gains fall as 1 / (1 + fatigue t)
        w = user.wrench(pos, np.eye(3), np.zeros(6), 0.0, 1.0)
    strength = 1.0 / (1.0 + 0.1 * 10.0)
    np.testing.assert_allclose(w[:3], strength * 200.0 * err + 30.0 * 0.05 * TANGENT, atol=1e-6)


def test_strength_saturates_the_force():
    user = calm_user(stiffness=5000.0, max_force=10.0, fatigue=0.0, mode="kinesthetic")
    user.reset(np.random.default_rng(0), STRAIGHT, 0.01, np.eye(3))
    w = user.wrench(np.array([0.6, 0.0, 0.5]), np.eye(3), np.zeros(6), 0.0, 1.0)
    assert np.linalg.norm(w[:3]) == pytest.approx(10.0)


def test_reaction_delay_in_steps():
    # 5 steps at 100 Hz; corrective: the user notices a lifted probe only after the delay
    user = calm_user(reaction_delay=0.05, speed=0.05, mode="corrective")
    user.reset(np.random.default_rng(0), STRAIGHT, 0.01, np.eye(3))
    on = np.array([0.5, 0.0, 0.3 + CONTACT])
    off = on + [0.0, 0.0, 0.01]
    forces = [user.wrench(on if i < 3 else off, np.eye(3), np.zeros(6), 1.0, 1.0)[2]
              for i in range(12)]
    # the lift at call 3 is seen at call 3 + 5 = 8: hands off until then, then down
    assert not np.any(forces[:8]) and all(f < -1.0 for f in forces[8:])


def test_hand_impedance_acts_on_the_current_state():
    # the hand holds the handle: its spring and damper see where the handle is now,
    # only the choice of the target comes from the delayed percept
    user = hand_only(stiffness=200.0, damping=30.0, reaction_delay=0.05, speed=0.05,
                     press_depth=0.0, fatigue=0.0, max_force=100.0, mode="kinesthetic")
    user.reset(np.random.default_rng(0), STRAIGHT, 0.01, np.eye(3))
    on = np.array([0.5, 0.0, 0.3 + CONTACT])
    user.wrench(on, np.eye(3), np.zeros(6), 0.0, 1.0)
    moving = np.array([0.0, 0.0, 0.2, 0.0, 0.0, 0.0])
    w = user.wrench(on + [0.01, 0.0, 0.0], np.eye(3), moving, 0.0, 1.0)
    np.testing.assert_allclose(w[:3], [-200.0 * 0.01, 30.0 * 0.05, -30.0 * 0.2], atol=1e-9)


def test_voluntary_push_integrates_the_perceived_speed_shortfall():
    # push <- clip(push + dt k_p (speed - v_seen), 0, strength F_max), along the pipe
    user = calm_user(stiffness=0.0, damping=0.0, push_gain=100.0, steer_gain=0.0,
                     escalation=1.0, speed=0.05, fatigue=0.0, max_force=20.0,
                     reaction_delay=0.0, mode="kinesthetic")
    user.reset(np.random.default_rng(0), STRAIGHT, 0.01, np.eye(3))
    on = np.array([0.5, 0.0, 0.3 + CONTACT])
    pushes = []
    for v in (0.0, 0.02, 0.2):
        w = user.wrench(on, np.eye(3), np.array([0.0, v, 0.0, 0.0, 0.0, 0.0]), 0.0, 1.0)
        pushes.append(w[1])
        np.testing.assert_allclose(w[[0, 2]], 0.0, atol=1e-12)
    # 0.01 * 100 * 0.05 = 0.05; + 0.01 * 100 * 0.03; then too fast: - 0.15, clipped at 0
    np.testing.assert_allclose(pushes, [0.05, 0.08, 0.0], atol=1e-12)
    # while stalled it builds up to the user's strength and no further
    for _ in range(1000):
        w = user.wrench(on, np.eye(3), np.zeros(6), 0.0, 1.0)
    assert w[1] == pytest.approx(20.0)
    # corrective: no push on a stiff robot (it drives itself), a push once it has yielded
    user = calm_user(stiffness=0.0, damping=0.0, push_gain=100.0, steer_gain=0.0,
                     speed=0.05, fatigue=0.0, reaction_delay=0.0, mode="corrective")
    user.reset(np.random.default_rng(0), STRAIGHT, 0.01, np.eye(3))
    lifted = on + [0.0, 0.0, 0.01]  # off the pipe: the user corrects
    assert user.wrench(lifted, np.eye(3), np.zeros(6), 1.0, 1.0)[1] == 0.0
    assert user.wrench(lifted, np.eye(3), np.zeros(6), 0.2, 1.0)[1] == pytest.approx(0.05)


def test_voluntary_steering_towards_the_top_of_the_pipe():
    # steer <- steer + dt (k_s e_seen - steer / leak), e_seen from the probe to the pipe's
    # top line perpendicular to the pipe, never lifting the probe
    def steering(pos, calls=2):
        user = calm_user(stiffness=0.0, damping=0.0, push_gain=0.0, steer_gain=300.0,
                         steer_leak=1.0, escalation=1.0, press_depth=0.004, fatigue=0.0,
                         reaction_delay=0.0, mode="kinesthetic")
        user.reset(np.random.default_rng(0), STRAIGHT, 0.01, np.eye(3))
        for _ in range(calls):
            w = user.wrench(pos, np.eye(3), np.zeros(6), 0.0, 1.0)
        return w[:3]
    on = np.array([0.5, 0.0, 0.3 + CONTACT])
    # 1 cm to the side: -0.03 N after one step, then -0.03 + 0.01 (-3 + 0.03) = -0.0597 N
    np.testing.assert_allclose(steering(on + [0.01, 0.0, 0.0]), [-0.0597, 0.0, 0.0],
                               atol=1e-12)
    np.testing.assert_allclose(steering(on + [0.0, 0.0, 0.01]), [0.0, 0.0, -0.0597],
                               atol=1e-12)  # 1 cm above: down
    np.testing.assert_allclose(steering(on - [0.0, 0.0, 0.003]), 0.0, atol=1e-12)  # pressed


def test_kinesthetic_user_stiffens_off_the_pipe_and_relaxes_on_it():
    # co-contraction: + (escalation - 1) / escalation_time per s off the pipe, decaying
    # with relax_time on it; the hand's spring scales with it
    user = calm_user(stiffness=100.0, damping=0.0, press_depth=0.0, fatigue=0.0,
                     reaction_delay=0.0, push_gain=0.0, steer_gain=0.0, escalation=8.0,
                     escalation_time=1.0, relax_time=1.0, mode="kinesthetic")
    user.reset(np.random.default_rng(0), STRAIGHT, 0.01, np.eye(3))
    off = np.array([0.5, 0.0, 0.3 + CONTACT + 0.01])
    for _ in range(50):
        w = user.wrench(off, np.eye(3), np.zeros(6), 0.0, 1.0)
    assert user.cocontraction == pytest.approx(1.0 + 7.0 * 0.5)
    assert w[2] == pytest.approx(-100.0 * 4.5 * 0.01)
    on = off - [0.0, 0.0, 0.01]
    for _ in range(100):
        user.wrench(on, np.eye(3), np.zeros(6), 0.0, 1.0)
    assert user.cocontraction == pytest.approx(1.0 + 7.0 * 0.5 * np.exp(-1.0))


def test_saturation_serves_the_damper_first():
    sat = SimulatedUser._saturate
    # damper 6 N kept whole, the push gets the rest of 10 N: |(8, 6, 0)| = 10
    np.testing.assert_allclose(sat(np.array([100.0, 0, 0]), np.array([0, 6.0, 0]), 10.0),
                               [8.0, 6.0, 0.0], atol=1e-12)
    # a damper above the limit alone is scaled to it
    np.testing.assert_allclose(sat(np.array([5.0, 0, 0]), np.array([0, 0, -20.0]), 10.0),
                               [0.0, 0.0, -10.0], atol=1e-12)
    # within the limit nothing changes
    np.testing.assert_allclose(sat(np.array([3.0, 0, 0]), np.array([0, 4.0, 0]), 10.0),
                               [3.0, 4.0, 0.0], atol=1e-12)
    # the saturated force of a hand pushing into the deadband of a stiff robot keeps
    # the damping that opposes the handle's velocity
    user = calm_user(stiffness=5000.0, damping=40.0, max_force=10.0, fatigue=0.0,
                     speed=0.05, mode="kinesthetic")
    user.reset(np.random.default_rng(0), STRAIGHT, 0.01, np.eye(3))
    w = user.wrench(np.array([0.5, 0.0, 0.35]), np.eye(3),
                    np.array([0.0, 0.05, 0.1, 0, 0, 0]), 0.0, 1.0)
    assert np.linalg.norm(w[:3]) == pytest.approx(10.0)
    assert w[1] == pytest.approx(0.0, abs=1e-9)  # at the intended speed along the pipe
    assert w[2] < -4.0  # spring and damper both down (-40 * 0.1 from the damper alone)


def test_presets_and_validation():
    assert sorted(PARTICIPANTS) == [f"P{i}" for i in range(1, 9)]
    assert len({(p.speed, p.stiffness, p.fatigue) for p in PARTICIPANTS.values()}) == 8
    assert SimulatedUser("P3").params.max_force == 15
    assert SimulatedUser("P3", mode="corrective").params.mode == "corrective"
    with pytest.raises(ValueError, match="P9"):
        SimulatedUser("P9")
    with pytest.raises(ValueError, match="speed"):
        UserParams(speed=0.0)
    with pytest.raises(ValueError, match="fatigue"):
        UserParams(fatigue=float("nan"))
    with pytest.raises(ValueError, match="mode"):
        UserParams(mode="lazy")
    with pytest.raises(ValueError, match="escalation"):
        UserParams(escalation=0.5)
    with pytest.raises(ValueError, match="steer_leak"):
        UserParams(steer_leak=0.0)
    with pytest.raises(ValueError, match="push_gain"):
        UserParams(push_gain=-1.0)


def _top(env, fraction, gap):
    s = fraction * env.pipe.length
    return env.pipe.at(s) + env.pipe.top_normal(s) * (CONTACT + gap)


def test_corrective_user_is_hands_off_while_all_is_well():
    env = PipeTraceEnv(user=SimulatedUser("P1", mode="corrective"))
    try:
        env.reset(seed=0, options={"tip_position": _top(env, 0.2, 0.0005)})
        hold = np.array([0, 0, 0, 0, 0, 0, 1.0])
        for _ in range(50):
            _, _, _, _, info = env.step(hold)
        assert info["user_correction_time"] == 0.0 and info["user_energy"] == 0.0
        assert np.linalg.norm(info["wrench"][:3]) < 0.05
        # told to correct (red LED): takes over although the probe is in contact
        for _ in range(30):
            _, _, _, _, info = env.step(env.twist_to_action(np.zeros(6), speed_scale=0.4))
        assert info["user_correcting"] == 1.0 and info["user_correction_time"] > 0.0
        assert info["user_energy"] > 0.0
    finally:
        env.close()


def test_corrective_user_pushes_a_lifted_probe_back_onto_the_pipe():
    env = PipeTraceEnv(user=SimulatedUser("P5", mode="corrective"))
    try:
        env.reset(seed=0, options={"tip_position": _top(env, 0.5, 0.012)})
        s = 0.5 * env.pipe.length
        soft = np.array([0, 0, 0, 0, 0, 0, -0.95])  # compliant robot (alpha_h = 0.975)
        wrenches, gaps = [], []
        for _ in range(120):
            _, _, _, _, info = env.step(soft)
            wrenches.append(info["wrench"][:3] @ env.pipe.top_normal(s))
            gaps.append(info["gap"])
        assert min(wrenches) < -1.0  # pushed down, towards the pipe
        assert gaps[0] > 0.01 and gaps[-1] <= env.pipe.contact_tolerance
    finally:
        env.close()


def test_corrective_user_pushes_harder_against_a_stiff_robot():
    user = calm_user(stiffness=250.0, escalation=4.0, escalation_time=0.5, fatigue=0.0,
                     max_force=50.0, mode="corrective", reaction_delay=0.0)
    on = np.array([0.5, 0.0, 0.3 + CONTACT])
    user.reset(np.random.default_rng(0), STRAIGHT, 0.01, np.eye(3))
    lifted = np.array([0.5, 0.0, 0.3 + CONTACT + 0.01])  # the robot holds it 1 cm too high
    fz = [user.wrench(lifted, np.eye(3), np.zeros(6), 1.0, 1.0)[2] for _ in range(80)]
    # gain 250 N/m rises linearly to 1000 N/m over 0.5 s; error 1 cm + 4 mm press
    assert fz[0] == pytest.approx(-250.0 * (1 + 3 * 0.01 / 0.5) * 0.014)
    assert fz[-1] == pytest.approx(-1000.0 * 0.014)  # beyond eq. 7's deadzone b = 3 N
    assert user.correcting
    # back in contact: the effort holds (gain 1000 N/m on the 4 mm press) ...
    f_on = user.wrench(on, np.eye(3), np.zeros(6), 1.0, 1.0)[2]
    assert f_on == pytest.approx(-1000.0 * 0.004)
    # ... until the user lets go after release_time (0.4 s) in contact
    for _ in range(40):
        w = user.wrench(on, np.eye(3), np.zeros(6), 1.0, 1.0)
    assert not user.correcting and not w.any()


def test_kinesthetic_demos_lose_contact_in_different_places():
    env = PipeTraceEnv(user="P8")
    gc = np.array([0, 0, 0, 0, 0, 0, -1.0])
    try:
        patterns = []
        for seed in (0, 1):
            env.reset(seed=seed)
            pen = []
            for _ in range(500):
                _, _, _, _, info = env.step(gc)
                pen.append(info["penalty"])
            assert info["progress"] > 0.3  # the user moves along the pipe by itself
            patterns.append(np.array(pen))
        assert sum(p.sum() for p in patterns) > 0
        assert not np.array_equal(patterns[0], patterns[1])
    finally:
        env.close()


def _guide_lifting_robot(env, lift, n_steps):
    """A robot whose DS wants the probe ``lift`` above the pipe while it moves along it at
    3 cm/s (a low-performance region: red LED), arbitrated by eq. 7-9 (Table I), with the
    user correcting it. Returns the gaps and compliances per step."""
    s0 = 0.3 * env.pipe.length
    start = env.pipe.at(s0) + env.pipe.top_normal(s0) * (CONTACT + 0.0005)
    _, info = env.reset(seed=0, options={"tip_position": start})
    arbitration = Arbitration(substeps=env.n_substeps)
    gaps, compliances = [], []
    for k in range(n_steps):
        arbitration.step(info["wrench"])
        s = min(s0 + 0.03 * k * env.dt, env.pipe.length)
        goal = env.pipe.at(s) + env.pipe.top_normal(s) * (CONTACT + lift)
        twist = np.concatenate([np.clip(3.0 * (goal - info["pose"][:3]), -0.1, 0.1),
                                np.zeros(3)])
        _, _, _, _, info = env.step(env.twist_to_action(
            twist, speed_scale=0.4, compliance=arbitration.compliance))
        gaps.append(info["gap"])
        compliances.append(arbitration.compliance)
    return np.array(gaps), np.array(compliances), info


@pytest.mark.parametrize("participant", ["P4", "P7"])
def test_corrective_user_on_a_compliant_arm_stays_near_the_pipe(participant):
    # the robot pulls the probe 3 cm up; the user pushes it back, escalates until the
    # arm yields (alpha_h -> 1), and must then hold it like a person would: no growing
    # oscillation that carries the probe far off the pipe (it used to reach 10-50 cm)
    env = PipeTraceEnv(user=SimulatedUser(participant, mode="corrective"))
    try:
        gaps, compliances, info = _guide_lifting_robot(env, 0.03, 400)  # 4 s
    finally:
        env.close()
    assert compliances.min() < 0.2  # the user did take over
    assert gaps.max() < 0.025  # never as far off as the robot wanted (3 cm)
    assert np.median(gaps[100:]) < 0.005  # held within a few mm of the pipe
    assert info["user_peak_force"] <= PARTICIPANTS[participant].max_force + 1e-9
