"""The FR3's drive train in the pipe env: joint friction, rotor inertia, sensor filter.

Every number the tests compare with is computed from the published parameters in
``lopal_envs.pipe.robot`` (``FRICTION_*``, ``ROTOR_INERTIA``, ``WRENCH_CUTOFF``) by hand,
never read back from the simulation.
"""

import numpy as np
import pytest

from lopal_envs.pipe.env import PipeTraceEnv
from lopal_envs.pipe.robot import (
    ARM_JOINTS,
    FRICTION_BREAKAWAY,
    FRICTION_COULOMB,
    FRICTION_VISCOUS,
    ROTOR_INERTIA,
    STRIBECK_VELOCITY,
    joint_friction,
)

GC = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0])
START = [0.45, 0.0, 0.45]  # probe pointing down, far from the pipe: joints 1 and 7 vertical


class Script:
    """A user applying ``fn(k, position, twist)`` at the handle in step ``k`` (1, 2, ...)."""

    def __init__(self, fn):
        self.fn = fn
        self.correcting = True

    def reset(self, rng, pipe, dt, upright):
        self.k = 0

    def wrench(self, position, rotation, twist, compliance, speed_scale):
        self.k += 1
        return np.asarray(self.fn(self.k, position, twist), dtype=np.float64)


def spinning_env(torque_fn, **kwargs):
    env = PipeTraceEnv(user=Script(torque_fn), supports=(), n_substeps=1, **kwargs)
    env.reset(seed=0, options={"tip_position": START})
    return env


def about(axis, torque):
    return np.concatenate([np.zeros(3), torque * np.asarray(axis, dtype=np.float64)])


def test_friction_law_by_hand():
    # Stribeck: F_s at the onset of motion, F_c + F_v v at speed, odd in qd
    qd = np.array([1e-9, -1e-9, 0.0, 2.0, 0.05, -0.3, 0.1])
    tau = joint_friction(qd)
    np.testing.assert_allclose(tau[:2], [-FRICTION_BREAKAWAY[0], FRICTION_BREAKAWAY[1]],
                               rtol=1e-6)
    assert tau[2] == 0.0
    np.testing.assert_allclose(tau[3], -(FRICTION_COULOMB[3] + 2.0 * FRICTION_VISCOUS[3]),
                               rtol=1e-6)  # exp(-(2 / 0.179)^2) ~ 1e-54
    for j in (4, 5, 6):
        level = FRICTION_COULOMB[j] + (FRICTION_BREAKAWAY[j] - FRICTION_COULOMB[j]) * np.exp(
            -(qd[j] / STRIBECK_VELOCITY[j]) ** 2)
        assert tau[j] == pytest.approx(-np.sign(qd[j]) * level - FRICTION_VISCOUS[j] * qd[j])
    np.testing.assert_allclose(joint_friction(-qd), -tau)
    # the published values: FR3 breakaway above the Panda's sliding level, a real dip
    assert np.all(FRICTION_COULOMB <= FRICTION_BREAKAWAY)
    assert FRICTION_BREAKAWAY[0] / FRICTION_COULOMB[0] == pytest.approx(1.137 / 0.273075)


def test_breakaway_torque_of_the_wrist_joint():
    # a torque about the (vertical) probe axis ramped at 0.5 Nm/s in gravity compensation:
    # joint 7 sticks until the torque reaches its breakaway F_s = 0.248 Nm (joint 1, also
    # vertical, feels the same torque and holds: its F_s is 1.137 Nm)
    rate, dt = 0.5, 1e-3
    env = spinning_env(lambda k, x, v: about([0, 0, -1], rate * k * dt))
    try:
        q0 = env.robot.joint_state()[0]
        moved_at = None
        for k in range(1, 1000):
            env.step(GC)
            q, qd = env.robot.joint_state()
            if k == int(0.9 * FRICTION_BREAKAWAY[6] / rate / dt):
                # stuck at 90 % of the breakaway (PyBullet's iterative solver lets held
                # joints creep by ~1e-4 rad/s: 0.05 mm/s at the tip)
                assert abs(q[6] - q0[6]) < 1e-5 and np.abs(q - q0).max() < 1e-4
            if abs(qd[6]) > 1e-4:
                moved_at = k
                break
        assert moved_at is not None
        # the joint starts within one 1 kHz step of F_s; |qd| > 1e-4 rad/s then takes
        # sqrt(2 I 1e-4 / rate) = 5.5 ms more at I = 0.0745 kg m^2 (2.7 mNm of ramp)
        assert rate * moved_at * dt == pytest.approx(FRICTION_BREAKAWAY[6] + 0.0027, abs=0.002)
        assert abs(qd[0]) < 1e-3  # joint 1 still holds
    finally:
        env.close()
    # without friction the same torque moves the wrist at once
    env = spinning_env(lambda k, x, v: about([0, 0, -1], rate * k * dt), joint_friction=False)
    try:
        for _ in range(20):  # 10 mNm
            env.step(GC)
        assert abs(env.robot.joint_state()[1][6]) > 1e-3
    finally:
        env.close()


def steady_spin(torque, seconds=2.0, **kwargs):
    """Joint 7 driven by a constant torque about the probe axis: (env, qd7 trace)."""
    env = spinning_env(lambda k, x, v: about([0, 0, -1], torque), **kwargs)
    trace = []
    for _ in range(int(seconds * 1000)):
        env.step(GC)
        trace.append(env.robot.joint_state()[1][6])
    return env, np.array(trace)


def test_viscous_slope_and_rotor_inertia_of_the_wrist():
    # steady state: T = F_c + F_v v (joint 7 has no Stribeck dip: F_c = F_s = 0.248 Nm);
    # the spin-up is first order with time constant I / F_v, I the wrist's inertia about
    # its axis with the rotor: the model's link 7 + probe + handle, plus 0.074 kg m^2
    speeds = []
    for torque in (0.30, 0.35):
        env, trace = steady_spin(torque)
        try:
            v = abs(trace[-1])
            assert v == pytest.approx((torque - FRICTION_COULOMB[6]) / FRICTION_VISCOUS[6],
                                      rel=0.01)
            speeds.append(v)
            if torque == 0.35:
                m = env.robot.model
                q = env.robot.joint_state()[0].tolist()
                inertia = (np.array(m.calculateMassMatrix(env.robot.model_uid, q))[6, 6]
                           + ROTOR_INERTIA[6])
                tau_time = np.argmax(np.abs(trace) >= (1 - np.exp(-1)) * v) * 1e-3
                assert tau_time == pytest.approx(inertia / FRICTION_VISCOUS[6], rel=0.03)
        finally:
            env.close()
    slope = (0.35 - 0.30) / (speeds[1] - speeds[0])
    assert slope == pytest.approx(FRICTION_VISCOUS[6], rel=0.01)


def test_energy_dissipated_over_a_known_motion():
    # joint 7 spinning steadily at v under T for 1 s: friction dissipates T * dtheta,
    # which is F(v) v * 1 s by the friction law, and the user put exactly that in
    env, _ = steady_spin(0.35)
    try:
        q0, e0 = env.robot.joint_state()[0][6], env.robot.friction_energy
        u0 = env._user_energy
        for _ in range(1000):
            env.step(GC)
        q1, qd1 = env.robot.joint_state()
        dissipated = env.robot.friction_energy - e0
        by_law = -joint_friction(np.r_[np.zeros(6), qd1[6]])[6] * abs(qd1[6]) * 1.0
        assert dissipated == pytest.approx(0.35 * abs(q1[6] - q0), rel=0.005)
        assert dissipated == pytest.approx(by_law, rel=0.005)
        assert env._user_energy - u0 == pytest.approx(dissipated, rel=0.005)
    finally:
        env.close()


def test_stribeck_drop_keeps_a_joint_sliding_below_its_breakaway():
    # joint 6 (F_s 0.44 Nm, F_c 0.152 Nm, v_s 0.058 rad/s): broken away by a ramp, then
    # held at 0.30 Nm (below F_s) it keeps sliding at (0.30 - F_c) / F_v = 0.70 rad/s; a
    # joint with Coulomb friction at the breakaway level would stop
    env = PipeTraceEnv(supports=(), n_substeps=1)
    env.reset(seed=0, options={"tip_position": START})
    q = env.robot.joint_state()[0].tolist()
    axis = np.array(env.robot.model.calculateJacobian(
        env.robot.model_uid, 10, [0, 0, 0], q, [0.0] * 7, [0.0] * 7)[1])[:, 5]
    env.close()

    def torque(k, x, v):
        return about(axis, min(0.5 * k * 1e-3, 0.46) if k < 1500 else 0.30)

    env = spinning_env(torque)
    try:
        for _ in range(3000):
            env.step(GC)
        qd = env.robot.joint_state()[1]
        v = (0.30 - FRICTION_COULOMB[5]) / FRICTION_VISCOUS[5]
        assert abs(qd[5]) == pytest.approx(v, rel=0.03)
        assert np.abs(np.delete(qd, 5)).max() < 0.02  # the rest of the arm holds
    finally:
        env.close()


class Hand:
    """Moves the handle at 5 cm/s along ``direction`` (stiff position tracking)."""

    correcting = True

    def __init__(self, direction, speed=0.05):
        self.u = np.asarray(direction, dtype=np.float64)
        self.speed = speed

    def reset(self, rng, pipe, dt, upright):
        self.t, self.dt, self.start, self.upright = 0.0, dt, None, None

    def wrench(self, position, rotation, twist, compliance, speed_scale):
        if self.start is None:
            self.start, self.upright = position.copy(), rotation.copy()
        self.t += self.dt
        ramp = min(self.t / 0.2, 1.0)  # accelerate over 0.2 s
        s = self.speed * (self.t - 0.1 if self.t > 0.2 else self.t * self.t / 0.4)
        force = (3000.0 * (self.start + s * self.u - position)
                 + 150.0 * (ramp * self.speed * self.u - twist[:3]))
        r = self.upright @ rotation.T
        rot_err = 0.5 * np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
        return np.concatenate([force, 20.0 * rot_err - 1.0 * twist[3:]])


@pytest.mark.parametrize("direction", [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])
def test_force_to_move_the_handle_at_5_cm_s_in_gc(direction):
    # moving steadily, the user's power is what the joint friction takes, and that is the
    # friction law's power at the measured joint velocities (a stuck joint takes none)
    forces = {}
    for friction in (True, False):
        env = PipeTraceEnv(user=Hand(direction), supports=(), joint_friction=friction)
        _, info = env.reset(seed=0, options={"tip_position": [0.45, 0.0, 0.40]})
        try:
            along, speed, law = [], [], []
            for k in range(200):
                _, _, _, _, info = env.step(GC)
                if k == 79:  # steady from 0.8 s on
                    start = info["user_energy"], info["friction_energy"]
                if k >= 80:
                    along.append(info["wrench"][:3] @ direction)
                    speed.append(env._state[4][:3] @ direction)
                    law.append(-joint_friction(env._state[6]) @ env._state[6])
        finally:
            env.close()
        assert np.mean(speed) == pytest.approx(0.05, rel=0.03)
        forces[friction] = np.mean(along)
        if friction:
            user_power = (info["user_energy"] - start[0]) / 1.2
            friction_power = (info["friction_energy"] - start[1]) / 1.2
            assert user_power == pytest.approx(friction_power, rel=0.05)
            assert friction_power == pytest.approx(np.mean(law), rel=0.05)
    assert forces[True] > 2.0  # several newtons, as on a real FR3 in guiding mode ...
    assert abs(forces[False]) < 0.3  # ... where the frictionless arm costs next to nothing


def test_rotor_inertia_is_in_the_plant_not_in_the_model():
    # the inertia of each link about its own joint axis: the model's plus ROTOR_INERTIA
    env = PipeTraceEnv()
    try:
        c, uid = env.sim.client, env.robot.uid
        m, muid = env.robot.model, env.robot.model_uid

        def about_axis(client, body, link):
            info = client.getDynamicsInfo(body, link)
            rot = np.array(client.getMatrixFromQuaternion(info[4])).reshape(3, 3)
            tensor = rot @ np.diag(info[2]) @ rot.T  # link frame
            return tensor[2, 2]

        for link in ARM_JOINTS:
            assert about_axis(c, uid, link) == pytest.approx(
                about_axis(m, muid, link) + ROTOR_INERTIA[link], abs=1e-9)
            assert c.getDynamicsInfo(uid, link)[0] == m.getDynamicsInfo(muid, link)[0]
    finally:
        env.close()


def fitted_amplitude(signal, hz, dt=1e-3):
    t = np.arange(len(signal)) * dt
    basis = np.column_stack([np.sin(2 * np.pi * hz * t), np.cos(2 * np.pi * hz * t),
                             np.ones_like(t)])
    coef = np.linalg.lstsq(basis, signal, rcond=None)[0]
    return float(np.hypot(coef[0], coef[1]))


@pytest.mark.parametrize(("hz", "gain"), [(150.0, 2 ** -0.5), (10.0, 1.0), (300.0, None)])
def test_wrench_filter_cutoff_is_150_hz(hz, gain):
    # a 2 N sinusoidal push along x at the handle, sampled by the env at 1 kHz: the
    # sensed amplitude over the unfiltered one is the sensor low-pass's gain
    amplitude = {}
    for cutoff in (150.0, None):
        env = PipeTraceEnv(user=Script(lambda k, x, v: [2.0 * np.sin(2 * np.pi * hz * k * 1e-3),
                                                        0, 0, 0, 0, 0]),
                           supports=(), n_substeps=1, wrench_cutoff=cutoff)
        env.reset(seed=0, options={"tip_position": START})
        try:
            sensed = [env.step(GC)[4]["wrench"][0] for _ in range(400)][100:]
        finally:
            env.close()
        amplitude[cutoff] = fitted_amplitude(np.array(sensed), hz)
    assert amplitude[None] == pytest.approx(2.0, rel=0.02)  # the arm sticks: F/T = push
    ratio = amplitude[150.0] / amplitude[None]
    if gain is None:
        # digital 2nd-order Butterworth (bilinear transform, pre-warped cut-off):
        # |H| = 1 / sqrt(1 + (tan(pi f / fs) / tan(pi f_c / fs))^4) = 0.136 at 300 Hz
        w = np.tan(np.pi * hz / 1000.0) / np.tan(np.pi * 150.0 / 1000.0)
        assert ratio == pytest.approx(1 / np.sqrt(1 + w ** 4), rel=0.05)
    else:
        assert ratio == pytest.approx(gain, abs=0.01)
