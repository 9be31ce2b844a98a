"""The simulated user: force law by hand, delay, fatigue, presets, corrective mode."""

import numpy as np
import pytest

from lopal_envs.pipe.env import PipeTraceEnv
from lopal_envs.pipe.task import PIPE_RADIUS, TIP_RADIUS, PipeGeometry
from lopal_envs.pipe.user import PARTICIPANTS, SimulatedUser, UserParams

STRAIGHT = PipeGeometry(np.array([[0.5, -0.2, 0.3], [0.5, 0.2, 0.3]]), support_fractions=())
TANGENT = np.array([0.0, 1.0, 0.0])
CONTACT = PIPE_RADIUS + TIP_RADIUS


def calm_user(**kw):
    """No tremor, no lapses: the deterministic part of the force law."""
    return SimulatedUser(UserParams(tremor=0.0, lapse_rate=0.0, **kw))


def test_force_law_by_hand_with_fatigue():
    user = calm_user(stiffness=200.0, damping=30.0, speed=0.05, press_depth=0.004,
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
    user = calm_user(reaction_delay=0.05, speed=0.05, mode="kinesthetic")  # 5 steps at 100 Hz
    user.reset(np.random.default_rng(0), STRAIGHT, 0.01, np.eye(3))
    on = np.array([0.5, 0.0, 0.3 + CONTACT])
    off = on + [0.01, 0, 0]
    forces = [user.wrench(on if i < 3 else off, np.eye(3), np.zeros(6), 0.0, 1.0)[0]
              for i in range(12)]
    # the jump at call 3 is seen at call 3 + 5 = 8
    assert np.allclose(forces[:8], forces[0]) and forces[8] < forces[0] - 1.0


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
