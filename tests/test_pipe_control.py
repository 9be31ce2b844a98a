"""Impedance controller, energy tank, joint/torque limits and the wrist F/T sensor."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lopal_envs.pipe.env import PipeTraceEnv
from lopal_envs.pipe.robot import (
    JOINT_LOWER,
    JOINT_UPPER,
    JOINT_VELOCITY_MAX,
    TANK_MAX,
    TANK_MIN,
    TORQUE_MAX,
    limit_torques,
    quat_error,
    stiffness_damping,
    tank_gain,
    tank_update,
)


# ---------------------------------------------------------------- pure laws, by hand
def test_variable_impedance_by_hand():
    k, d = stiffness_damping(0.25)
    np.testing.assert_allclose(k, [625, 625, 625, 3.75, 3.75, 3.75])
    np.testing.assert_allclose(d, [50, 50, 50, 2 * np.sqrt(3.75)] + [2 * np.sqrt(3.75)] * 2)
    k0, d0 = stiffness_damping(0.0)  # gravity compensation
    assert not k0.any() and not d0.any()
    with pytest.raises(ValueError, match="compliance"):
        stiffness_damping(1.5)


def test_tank_gain_by_hand():
    assert tank_gain(1.0, 100.0, 0.0, 1e-3) == 1.0  # 0.95 J budget >= 0.1 J needed
    assert tank_gain(0.1, 100.0, 0.0, 1e-3) == pytest.approx(0.5)  # 0.05 J of 0.1 J
    assert tank_gain(0.1, 100.0, 20.0, 1e-3) == pytest.approx(0.7)  # + 0.02 J dissipated
    assert tank_gain(TANK_MIN, 100.0, 0.0, 1e-3) == 0.0
    assert tank_gain(0.06, -5.0, 0.0, 1e-3) == 1.0  # a passive action is always allowed


def test_tank_update_by_hand():
    assert tank_update(1.0, -50.0, 1e-3) == (pytest.approx(1.05), 1.0)  # stores 0.05 J
    assert tank_update(TANK_MAX, -50.0, 1e-3) == (TANK_MAX, 1.0)  # full: stores nothing
    assert tank_update(TANK_MAX - 0.01, -50.0, 1e-3)[0] == TANK_MAX  # capped
    assert tank_update(1.0, 100.0, 1e-3) == (pytest.approx(0.9), 1.0)
    level, scale = tank_update(0.1, 100.0, 1e-3)  # only 0.05 J available of 0.1 J
    assert scale == pytest.approx(0.5) and level == pytest.approx(TANK_MIN)


def test_quat_error_is_the_minimal_rotation():
    half = 0.15
    q_d = (0.0, 0.0, np.sin(half), np.cos(half))
    np.testing.assert_allclose(quat_error(q_d, (0, 0, 0, 1)), [0, 0, 0.3], atol=1e-12)
    neg = tuple(-x for x in q_d)  # same rotation, other hemisphere
    np.testing.assert_allclose(quat_error(neg, (0, 0, 0, 1)), [0, 0, 0.3], atol=1e-12)
    rng = np.random.default_rng(0)
    for _ in range(20):
        a, b = Rotation.random(2, random_state=rng)
        expected = (a * b.inv()).as_rotvec()  # scipy as the oracle
        np.testing.assert_allclose(quat_error(a.as_quat(), b.as_quat()), expected, atol=1e-9)


def test_limit_torques_by_hand():
    q = 0.5 * (JOINT_LOWER + JOINT_UPPER)
    qd = np.zeros(7)
    q[0] = JOINT_LOWER[0] + 0.05  # 0.10 rad inside the 0.15 rad margin
    qd[0] = -1.0  # moving towards the limit: damped
    q[3] = JOINT_UPPER[3] - 0.10  # 0.05 rad inside
    qd[3] = 0.5
    q[5] = JOINT_UPPER[5] - 0.10
    qd[5] = -0.5  # moving away from the limit: not damped
    qd[1] = 2.5  # above 0.8 * 2.62 rad/s: braked by 20 Nms/rad per rad/s of excess
    qd[6] = -4.0  # below 0.8 * 5.26: free
    tau = limit_torques(q, qd)
    np.testing.assert_allclose(
        tau, [60 * 0.10 + 2.0, -20 * (2.5 - 0.8 * 2.62), 0, -60 * 0.05 - 1.0, 0, -3.0, 0],
        atol=1e-9)


# ---------------------------------------------------------------- in the simulation
class ScriptedWrenchUser:
    """Applies ``wrench_fn(step, rng, twist)`` at the handle (duck-types SimulatedUser)."""

    correcting = True

    def __init__(self, wrench_fn):
        self.wrench_fn = wrench_fn

    def reset(self, rng, pipe, dt, upright):
        self.step = 0
        self.rng = rng

    def wrench(self, position, rotation, twist, compliance, speed_scale):
        self.step += 1
        return np.asarray(self.wrench_fn(self.step, self.rng, twist), dtype=np.float64)


def test_wrist_sensor_measures_the_user_wrench():
    applied = np.array([3.0, -2.0, -4.0, 0.2, -0.1, 0.3])
    env = PipeTraceEnv(user=ScriptedWrenchUser(lambda step, rng, twist: applied))
    try:
        env.reset(seed=0)
        action = np.array([0, 0, 0, 0, 0, 0, 1.0])  # stiff: the robot holds, the user pushes
        for _ in range(60):
            _, _, _, _, info = env.step(action)
        np.testing.assert_allclose(info["wrench"], applied, atol=0.05)
        assert info["user_peak_force"] == pytest.approx(np.linalg.norm(applied[:3]))
        assert info["user_correction_time"] == pytest.approx(60 * env.dt)
    finally:
        env.close()


def _record_torques(env):
    """Wrap the robot's torque command to record every 1 kHz torque vector."""
    fast = env.robot._fast
    original = fast["setJointMotorControlArray"]
    record = []

    def recording(uid, joints, mode, forces):
        record.append(np.array(forces))
        return original(uid, joints, mode, forces=forces)

    fast["setJointMotorControlArray"] = recording
    return record


def _energy_sink(step, rng, twist):
    """Brakes the robot hard (a 200 Ns/m damper at the handle) and jerks it at random."""
    kick = rng.normal(0, 15, 3) if step % 7 == 0 else np.zeros(3)
    return np.concatenate([-200.0 * twist[:3] + kick, -2.0 * twist[3:]])


@pytest.mark.parametrize("control_steps", [10_000])
def test_tank_never_negative_under_an_adversarial_user(control_steps):
    # the user soaks up every joule the controller spends driving the robot along random
    # twists, while the policy toggles the stiffness 0 <-> 1: without the tank the
    # controller would keep pouring energy into the user; 10,000 control steps drain it.
    env = PipeTraceEnv(user=ScriptedWrenchUser(_energy_sink))
    try:
        env.reset(seed=1)
        env.robot.tank = 3.0  # start a third full, so that the sink empties it in time
        rng = np.random.default_rng(1)
        torques = _record_torques(env)
        levels = []
        for step in range(control_steps // env.n_substeps):
            if step % 25 == 0:  # drive full speed along a random direction for 25 steps
                action = np.zeros(7)
                action[:6] = rng.normal(size=6)
                action[:6] /= np.abs(action[:6]).max()
                action[6] = -1.0 if (step // 25) % 4 == 3 else 1.0
            _, _, _, _, info = env.step(action)
            levels.append(info["tank_energy"])
        levels = np.array(levels)
        assert len(torques) == control_steps
        assert levels.min() >= TANK_MIN - 1e-12 > 0.0
        assert levels.min() < TANK_MIN + 0.5  # the tank did run empty: its gate was used
        assert env.robot.beta_min < 1.0
        # energy balance: what the controller released came from the tank
        assert info["tank_released"] > 3.0 - TANK_MIN
        assert np.all(np.abs(np.array(torques)) <= TORQUE_MAX + 1e-9)
    finally:
        env.close()


def test_joint_and_torque_limits_hold_when_the_user_drags_the_arm():
    # in gravity compensation a strong user drags the probe far out and around
    def drag(step, rng, twist):
        direction = [np.array([1.0, 0.3, -0.5]), np.array([-0.6, -1.0, 0.8]),
                     np.array([0.2, 1.0, 1.0])][(step // 150) % 3]
        return np.concatenate([60.0 * direction / np.linalg.norm(direction), [0, 0, 4.0]])

    env = PipeTraceEnv(user=ScriptedWrenchUser(drag))
    try:
        env.reset(seed=0)
        torques = _record_torques(env)
        gc = np.array([0, 0, 0, 0, 0, 0, -1.0])
        q_min, q_max, speed = np.full(7, np.inf), np.full(7, -np.inf), np.zeros(7)
        for _ in range(450):
            env.step(gc)
            q, qd = env.robot.joint_state()
            q_min, q_max = np.minimum(q_min, q), np.maximum(q_max, q)
            speed = np.maximum(speed, np.abs(qd))
        assert np.all(q_min >= JOINT_LOWER) and np.all(q_max <= JOINT_UPPER)
        # velocity limits are soft (braking above 80 %): a 60 N user can overdrive them a
        # bit, but not spin the wrist into its stop (18 rad/s without the brake)
        assert np.all(speed <= 2.0 * JOINT_VELOCITY_MAX)
        # the drag did reach a limit zone (else the test would prove nothing)
        margin = np.minimum(q_min - JOINT_LOWER, JOINT_UPPER - q_max)
        assert margin.min() < 0.15
        assert np.all(np.abs(np.array(torques)) <= TORQUE_MAX + 1e-9)
    finally:
        env.close()


def test_gravity_compensation_mode_floats_and_stiff_mode_tracks():
    env = PipeTraceEnv(supports=())
    try:
        _, info = env.reset(seed=0, options={"tip_position": [0.45, 0.0, 0.45]})
        start = info["pose"][:3].copy()
        gc = np.array([0, 0, 0, 0, 0, 0, -1.0])
        for _ in range(100):  # 1 s untouched in GC mode: gravity is compensated
            _, _, _, _, info = env.step(gc)
        assert np.linalg.norm(info["pose"][:3] - start) < 1e-3
        # stiff: follow a 5 cm/s twist along -y for 1 s, within a millimetre
        move = env.twist_to_action([0.0, -0.05, 0.0, 0.0, 0.0, 0.0])
        for _ in range(100):
            _, _, _, _, info = env.step(move)
        np.testing.assert_allclose(info["pose"][:3], start + [0.0, -0.05, 0.0], atol=1e-3)
        # orientation held against the wrist's joint friction (breakaway 0.25-0.76 Nm,
        # k_r = 15 Nm/rad): 0.013 rad (0.001 rad without friction)
        assert np.abs(info["pose"][3:]).max() < 0.02
    finally:
        env.close()
