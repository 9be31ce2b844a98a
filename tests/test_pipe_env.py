"""``lopal/PipeTrace-v0``: Gymnasium API, determinism, contact semantics, feasibility."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env
from gymnasium.utils.passive_env_checker import env_render_passive_checker

import lopal_envs
from lopal_envs.pipe.env import PipeTraceEnv
from lopal_envs.pipe.task import PIPE_RADIUS, TIP_RADIUS

ENV_ID = "lopal/PipeTrace-v0"
INFO_KEYS = {
    "penalty", "quality", "progress", "pose", "wrench", "contact", "gap", "support_collision",
    "support_collision_steps", "tank_energy", "tank_released", "user_energy",
    "user_impulse", "user_force_sq_integral", "user_peak_force", "user_correction_time",
    "user_corrections", "user_cocontraction_time", "led_red_unattended_time",
    "friction_energy", "user_correcting", "compliance", "speed_scale", "led",
}


@pytest.fixture(scope="module")
def env():
    e = PipeTraceEnv()
    yield e
    e.close()


def tracer(env, speed=0.05, press=0.003):
    """Scripted controller: follow the pipe's top surface with twist actions."""
    pipe = env.pipe

    def controller(obs, info):
        pos, rotvec = info["pose"][:3], info["pose"][3:]
        _, s = pipe.project(pos[None])
        t = pipe.tangent(s[0])
        ahead = min(s[0] + 0.01, pipe.length)
        target = pipe.at(ahead) + pipe.top_normal(ahead) * (PIPE_RADIUS + TIP_RADIUS - press)
        err = target - pos
        v = speed * t + 20.0 * (err - (err @ t) * t)
        return env.twist_to_action(np.concatenate([v, -5.0 * rotvec]))
    return controller


def test_check_env_passes_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        e = gym.make(ENV_ID, render_mode="rgb_array", user="P2")
        try:
            # "human" needs a display (PyBullet GUI): the rgb_array mode is checked here
            check_env(e.unwrapped, skip_render_check=True)
            e.reset(seed=0)
            env_render_passive_checker(e.unwrapped)
            frame = e.render()
        finally:
            e.close()
            e.close()
    assert frame.shape == (360, 480, 3) and frame.dtype == np.uint8
    assert frame.std() > 10  # an actual picture, not a blank buffer


def test_registered_with_the_right_limit():
    e = gym.make("lopal_envs:" + ENV_ID)
    try:
        assert e.spec.max_episode_steps == 2000
        assert e.unwrapped.dt == pytest.approx(0.01)
    finally:
        e.close()


def test_seeded_rollouts_are_bit_identical():
    def run(env, seed):
        obs, info = env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        out = [obs]
        for _ in range(60):
            a = rng.uniform(-1, 1, 7)
            obs, reward, _, _, info = env.step(a)
            out += [obs, [reward, info["tank_energy"], info["user_energy"]], info["pose"]]
        return np.concatenate([np.ravel(x) for x in out])

    a, b = PipeTraceEnv(user="P4"), PipeTraceEnv(user="P4")
    try:
        first = run(a, 5)
        run(a, 6)  # a different episode in between
        np.testing.assert_array_equal(run(a, 5), first)  # same env, reset again
        np.testing.assert_array_equal(run(b, 5), first)  # a second env
        assert not np.array_equal(run(b, 7), first)  # the seed matters (user tremor, lapses)
    finally:
        a.close()
        b.close()


@pytest.mark.parametrize("gap, penalty", [(0.0005, 0.0), (0.0015, 0.0), (0.006, 1.0)])
def test_contact_penalty_on_a_hand_placed_probe(env, gap, penalty):
    s = 0.4 * env.pipe.length
    n = env.pipe.top_normal(s)
    tip = env.pipe.at(s) + n * (PIPE_RADIUS + TIP_RADIUS + gap)
    obs, info = env.reset(seed=0, options={"tip_position": tip})
    assert info["gap"] == pytest.approx(gap, abs=3e-4)
    assert info["penalty"] == penalty and info["contact"] == 1.0 - penalty
    assert env.pose_penalties(info["pose"][None])[0] == penalty
    assert info["led"] == ("green" if penalty == 0.0 else "off")
    hold = np.array([0, 0, 0, 0, 0, 0, 1.0])
    for _ in range(20):  # the stiff controller holds the probe there
        obs, _, _, _, info = env.step(hold)
    assert info["penalty"] == penalty
    assert obs[32] == pytest.approx(info["gap"], abs=1e-6)


def test_info_keys_identical_at_reset_and_step(env):
    _, info0 = env.reset(seed=0)
    _, _, _, _, info1 = env.step(env.action_space.sample())
    assert set(info0) == set(info1) == INFO_KEYS
    assert info0["pose"].shape == (6,) and info0["pose"].dtype == np.float64
    assert info0["progress"] == 0.0 and info0["wrench"].shape == (6,)


def test_scripted_tracer_completes_the_pipe(env):
    obs, info = env.reset(seed=0)
    controller = tracer(env)
    penalties, progress, steps = [], [], 0
    terminated = False
    while not terminated and steps < 2000:
        obs, reward, terminated, _, info = env.step(controller(obs, info))
        penalties.append(info["penalty"])
        progress.append(info["progress"])
        steps += 1
    assert terminated and info["progress"] == 1.0
    assert np.mean(penalties) < 0.02
    assert np.all(np.diff(progress) >= 0)  # monotone
    assert info["support_collision_steps"] == 0
    assert 0.0 < info["tank_energy"] and info["tank_released"] > 0.0


def test_twist_to_action_and_the_status_led(env):
    env.reset(seed=0)
    a = env.twist_to_action([0.05, -0.2, 0, 0, 0.25, 0], speed_scale=0.5, compliance=0.25)
    np.testing.assert_allclose(a, [0.5, -1.0, 0, 0, 0.5, 0, -0.5])  # -0.2 m/s clipped
    assert a.dtype == np.float32 and env.action_space.contains(a)
    _, _, _, _, info = env.step(env.twist_to_action(np.zeros(6), speed_scale=0.5))
    assert info["led"] == "red" and info["speed_scale"] == 0.5
    _, _, _, _, info = env.step(env.twist_to_action(np.zeros(6), speed_scale=1.0))
    assert info["led"] == "green"
    with pytest.raises(ValueError, match="twist"):
        env.twist_to_action(np.zeros(5))
    with pytest.raises(ValueError, match="speed_scale"):
        env.twist_to_action(np.zeros(6), speed_scale=1.5)


@pytest.mark.parametrize("action, message", [
    (np.full(7, np.nan), "NaN"),
    (np.zeros(6), r"shape \(7,\)"),
    (np.zeros((7, 1)), r"shape \(7,\)"),
    ("fast", "numeric"),
])
def test_bad_actions_raise_clear_errors(env, action, message):
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(action)


def test_pose_penalties_vectorized_match_the_geometry(env):
    s = np.linspace(0, env.pipe.length, 50)
    on = env.pipe.at(s) + env.pipe.top_normal(s) * (PIPE_RADIUS + TIP_RADIUS)
    off = on + env.pipe.top_normal(s) * 0.01
    poses = np.zeros((100, 6))
    poses[:50, :3], poses[50:, :3] = on, off
    np.testing.assert_array_equal(env.pose_penalties(poses), [0.0] * 50 + [1.0] * 50)


def test_bad_constructor_arguments():
    with pytest.raises(ValueError, match="reach"):
        PipeTraceEnv(pipe=[[0.5, 0, 0.3], [1.5, 0, 0.3]])
    with pytest.raises(ValueError, match="render_mode"):
        PipeTraceEnv(render_mode="ascii")


@pytest.mark.parametrize("kwargs, name", [
    ({"user": 3.5}, "user"),
    ({"user": "P9"}, "P9"),
    ({"pipe": -3}, "pipe"),
    ({"pipe": 1.5}, "pipe"),
    ({"pipe": True}, "pipe"),
    ({"pipe": "abc"}, "pipe"),
    ({"n_substeps": 2.5}, "n_substeps"),
    ({"n_substeps": 0}, "n_substeps"),
    ({"n_substeps": True}, "n_substeps"),
    ({"max_speed": np.nan}, "max_speed"),
    ({"max_speed": "fast"}, "max_speed"),
    ({"max_angular_speed": -1.0}, "max_angular_speed"),
    ({"leash": 0.0}, "leash"),
    ({"contact_tolerance": np.inf}, "contact_tolerance"),
    ({"contact_tolerance": 0.0}, "contact_tolerance"),
    ({"led_threshold": 1.5}, "led_threshold"),
    ({"led_threshold": np.nan}, "led_threshold"),
    ({"supports": (0.5, np.nan)}, "supports"),
    ({"supports": (0.99,)}, "supports"),
    ({"supports": 0.5}, "supports"),
    ({"supports": (0.5,), "support_sides": (1.0, -1.0, 2.0)}, "support_sides"),
    ({"supports": (0.3, 0.6), "support_sides": (1.0, 0.5)}, "support_sides"),
])
def test_bad_constructor_arguments_name_the_kwarg(kwargs, name):
    with pytest.raises(ValueError, match=name) as caught:
        PipeTraceEnv(**kwargs)
    assert "\n" not in str(caught.value)


def test_support_sides_default_alternates():
    fractions = (0.25, 0.5, 0.75)
    envs = [PipeTraceEnv(supports=fractions),
            PipeTraceEnv(supports=fractions, support_sides=(1, -1, 1)),
            PipeTraceEnv(supports=fractions, support_sides=(1, 1, 1))]
    try:
        bases = [np.array([s.base for s in e.pipe.supports]) for e in envs]
        np.testing.assert_array_equal(bases[0], bases[1])
        assert not np.array_equal(bases[0], bases[2])
    finally:
        for e in envs:
            e.close()


def test_reset_options_step_order_and_termination(env):
    fresh = PipeTraceEnv()
    try:
        with pytest.raises(ResetNeeded, match="reset"):
            fresh.step(np.zeros(7))
    finally:
        fresh.close()
    with pytest.raises(ValueError, match=r"unknown reset options \['tip'\]"):
        env.reset(options={"tip": (0.5, 0.0, 0.3)})
    with pytest.raises(ValueError, match="tip_position"):
        env.reset(options={"tip_position": (0.5, np.nan, 0.3)})
    with pytest.raises(ValueError, match="tip_position"):
        env.reset(options={"tip_position": "start"})
    # start 5 mm before the end of the pipe, on it: the first step terminates
    s = env.pipe.length - 0.005
    tip = env.pipe.at(s) + env.pipe.top_normal(s) * (PIPE_RADIUS + TIP_RADIUS)
    env.reset(seed=0, options={"tip_position": tip})
    _, _, terminated, _, info = env.step(np.array([0, 0, 0, 0, 0, 0, 1.0]))
    assert terminated and info["progress"] == 1.0
    with pytest.raises(ResetNeeded, match="terminated"):
        env.step(np.zeros(7))


@pytest.mark.parametrize("how", ["deepcopy", "copy", "pickle"])
def test_copies_raise_a_clear_type_error(env, how):
    import copy
    import pickle

    env.reset(seed=0)
    do = {"deepcopy": copy.deepcopy, "copy": copy.copy, "pickle": pickle.dumps}[how]
    with pytest.raises(TypeError, match="PyBullet world"):
        do(env)
    env.step(np.zeros(7))  # the original is untouched


def test_observation_names_match_the_observation(env):
    names = env.observation_names
    assert len(names) == env.observation_space.shape[0] == len(set(names))
    obs, info = env.reset(seed=0)
    assert obs[names.index("gap")] == pytest.approx(info["gap"], abs=1e-6)
    assert obs[names.index("progress")] == info["progress"]
    np.testing.assert_allclose(obs[[names.index(n) for n in ("tip_x", "tip_y", "tip_z")]],
                               info["pose"][:3], atol=1e-6)


def test_realised_action_is_the_motion_of_the_step():
    """Hand formula: a[0:3] = (p_1 - p_0) / dt / max_speed, a[3:6] = rotvec(R_1 R_0^T) / dt
    / max_angular_speed, a[6] = 2 c - 1; with a stiff robot it recovers the command."""
    from scipy.spatial.transform import Rotation

    e = PipeTraceEnv(user="P3")
    try:
        _, info = e.reset(seed=1)
        with pytest.raises(ResetNeeded):
            e.realised_action()
        gc = np.array([0, 0, 0, 0, 0, 0, -1.0])
        poses = [info["pose"]]
        realised = []
        for _ in range(150):  # the simulated user guides the compliant robot
            _, _, _, _, info = e.step(gc)
            poses.append(info["pose"])
            realised.append(e.realised_action(compliance=0.0))
        poses, realised = np.array(poses), np.array(realised)
        speed = np.linalg.norm(np.diff(poses[:, :3], axis=0), axis=1) / e.dt
        assert speed.max() > 0.01  # the user moved it (the commanded twist was zero)
        expected = np.diff(poses[:, :3], axis=0) / e.dt / e.max_speed
        np.testing.assert_allclose(realised[:, :3], np.clip(expected, -1, 1), atol=1e-6)
        # the pose's rotation vector is that of R R_ref^T, so R_1 R_0^T = R(rv_1) R(rv_0)^T
        rel = Rotation.from_rotvec(poses[1:, 3:]) * Rotation.from_rotvec(poses[:-1, 3:]).inv()
        np.testing.assert_allclose(realised[:, 3:6],
                                   rel.as_rotvec() / e.dt / e.max_angular_speed, atol=1e-4)
        assert np.all(realised[:, 6] == -1.0)
    finally:
        e.close()
    # the bookkeeping, not the drive train: without joint friction's stick-slip the
    # step's motion is the commanded twist
    stiff = PipeTraceEnv(joint_friction=False)
    try:
        stiff.reset(seed=0)
        command = np.array([0.3, -0.2, 0.25, 0.0, 0.0, 0.1, 1.0], dtype=np.float32)
        for _ in range(60):
            stiff.step(command)
        np.testing.assert_allclose(stiff.realised_action(), command, atol=0.03)
    finally:
        stiff.close()


def test_no_pybullet_start_up_prints(tmp_path):
    import subprocess
    import sys

    code = ("import gymnasium as gym, lopal_envs; e = gym.make('lopal/PipeTrace-v0'); "
            "e.reset(seed=0); e.step(e.action_space.sample()); e.render(); e.close(); "
            "print('done')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True)
    assert out.stdout == "done\n" and "pybullet" not in out.stderr and "argv" not in out.stderr


def test_human_mode_without_a_display_fails_cleanly(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr("sys.platform", "linux")
    with pytest.raises(RuntimeError, match="display"):
        PipeTraceEnv(render_mode="human")


def test_custom_centerline_pipe():
    line = np.array([[0.55, -0.15, 0.2], [0.5, 0.0, 0.25], [0.55, 0.15, 0.3]])
    e = PipeTraceEnv(pipe=line, supports=())
    try:
        _, info = e.reset(seed=0)
        assert info["penalty"] == 0.0
        np.testing.assert_allclose(e.pipe.points[0], line[0])
        assert e.sim.supports_uid == -1
    finally:
        e.close()


def test_default_demos_are_imperfect_in_different_places():
    demos = lopal_envs.default_demos(ENV_ID)
    assert len(demos) == 24
    env = PipeTraceEnv(pipe=demos[0].meta["pipe"])
    try:
        onsets = []
        for d in demos:
            assert d.env_id == ENV_ID and d.dt == pytest.approx(0.01)
            assert {"participant", "seed", "pipe"} <= set(d.meta)
            assert 300 <= len(d) <= 2000 and d.poses.shape[1] == 6
            assert d.terminated  # every participant reaches the end
            assert 0.0 < d.penalties.mean() < 0.5  # imperfect, yet mostly in contact
            np.testing.assert_array_equal(env.pose_penalties(d.poses), d.penalties)
            starts = np.flatnonzero(np.diff(np.concatenate([[0.0], d.penalties])) == 1)
            _, arc = env.pipe.project(d.poses[starts, :3])
            onsets.append(np.round(arc / env.pipe.length, 2))
        assert len({tuple(o) for o in onsets}) == len(demos)  # different places
        assert len({d.meta["participant"] for d in demos}) == 8
    finally:
        env.close()


def test_shipped_demo_regenerates(script):
    """Bit-exact on the platform the set was recorded on, else within the documented
    tolerance (``script.compare``, ``lopal_envs.fingerprint``)."""
    script = script("make_default_pipe_demos")
    (new,) = script.make_demos(n_sets=1, per_set=1, pipe=0, progress=False)
    shipped = lopal_envs.default_demos(ENV_ID)[0]
    assert script.compare([new], [shipped]) == []
