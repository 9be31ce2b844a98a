"""Effort and attention measures of the pipe env on a hand-computed episode."""

import numpy as np
import pytest

from lopal_envs.pipe.env import PipeTraceEnv

EFFORT_KEYS = ("user_impulse", "user_force_sq_integral", "user_peak_force",
               "user_correction_time", "user_corrections", "user_cocontraction_time",
               "led_red_unattended_time")

# per step: applied force (N), correcting, co-contraction factor, speed scale given
SCRIPT = [
    ((3.0, 4.0, 0.0), True, 1.0, 1.0),    # |F| = 5
    ((3.0, 4.0, 0.0), True, 2.0, 1.0),
    ((0.0, 0.0, 5.0), True, 2.0, 0.5),    # red LED, correcting
    ((0.0, 0.0, 0.0), False, 1.0, 0.5),   # red LED, hands off
    ((0.0, 0.0, 0.0), False, 1.0, 0.5),   # red LED, hands off
    ((0.0, 0.0, 0.0), False, 1.0, 1.0),
    ((6.0, 0.0, 8.0), True, 3.0, 0.5),    # |F| = 10, a second correction
    ((0.0, 1.0, 0.0), True, 1.0, 1.0),
]


class ScriptedUser:
    """Replays SCRIPT: the wrench, ``correcting`` and ``cocontraction`` of each step."""

    correcting, cocontraction = False, 1.0

    def reset(self, rng, pipe, dt, upright):
        self.k = -1
        self.correcting, self.cocontraction = False, 1.0

    def wrench(self, position, rotation, twist, compliance, speed_scale):
        self.k += 1
        force, self.correcting, self.cocontraction, _ = SCRIPT[self.k]
        return np.array([*force, 0.0, 0.0, 0.0])


def test_effort_and_attention_measures_on_a_scripted_episode():
    env = PipeTraceEnv(user=ScriptedUser(), supports=())
    try:
        _, info = env.reset(seed=0, options={"tip_position": [0.45, 0.0, 0.45]})
        for key in EFFORT_KEYS:
            assert info[key] == 0
        for *_, scale in SCRIPT:
            action = env.twist_to_action(np.zeros(6), speed_scale=scale, compliance=1.0)
            _, _, _, _, info = env.step(action)
        dt = env.dt
        # by hand: |F| = 5, 5, 5, 0, 0, 0, 10, 1
        assert info["user_impulse"] == pytest.approx((5 + 5 + 5 + 10 + 1) * dt)
        assert info["user_force_sq_integral"] == pytest.approx((25 * 3 + 100 + 1) * dt)
        assert info["user_peak_force"] == pytest.approx(10.0)
        assert info["user_correction_time"] == pytest.approx(5 * dt)
        assert info["user_corrections"] == 2  # steps 1-3 and 7-8
        assert info["user_cocontraction_time"] == pytest.approx(3 * dt)  # steps 2, 3, 7
        assert info["led_red_unattended_time"] == pytest.approx(2 * dt)  # steps 4, 5
        # a new episode starts from zero
        _, info = env.reset(seed=0, options={"tip_position": [0.45, 0.0, 0.45]})
        for key in EFFORT_KEYS + ("friction_energy", "user_energy"):
            assert info[key] == 0
    finally:
        env.close()


def test_friction_energy_is_reported_and_reset():
    env = PipeTraceEnv(supports=())
    try:
        env.reset(seed=0)
        move = env.twist_to_action([0.0, -0.05, 0.0, 0.0, 0.0, 0.0])
        for _ in range(50):
            _, _, _, _, info = env.step(move)
        assert info["friction_energy"] > 0.0  # the controller drove the arm against it
        assert info["friction_energy"] == env.robot.friction_energy
        _, info = env.reset(seed=0)
        assert info["friction_energy"] == 0.0
    finally:
        env.close()
    env = PipeTraceEnv(supports=(), joint_friction=False)
    try:
        env.reset(seed=0)
        for _ in range(50):
            _, _, _, _, info = env.step(move)
        assert info["friction_energy"] == 0.0
    finally:
        env.close()
