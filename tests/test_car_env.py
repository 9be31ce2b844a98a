"""lopal/CarTrack-v0: API conformance, penalties, progress, reward, actions, helpers."""

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env

import lopal_envs  # noqa: F401
from lopal_envs.car.demonstrator import centerline_controller
from lopal_envs.car.env import DEFAULT_TRACK, CarTrackEnv
from lopal_envs.rollout import rollout

# A 200 m x 60 m rectangle, counter-clockwise from the origin: straights where arc
# length and lateral offset are plain x / y.
RECTANGLE = np.array([[0.0, 0.0], [200.0, 0.0], [200.0, 60.0], [0.0, 60.0]])
OVAL = np.stack([60 * np.cos(np.linspace(0, 2 * np.pi, 240, endpoint=False)),
                 35 * np.sin(np.linspace(0, 2 * np.pi, 240, endpoint=False))], axis=1)


def quiet_env(**kw):
    kw.setdefault("start_offset_noise", 0.0)
    kw.setdefault("start_heading_noise", 0.0)
    return CarTrackEnv(**kw)


@pytest.mark.parametrize("action_mode", ["raw", "velocity"])
@pytest.mark.parametrize("render_mode", [None, "rgb_array", "human"])
def test_gymnasium_check_env_without_warnings(action_mode, render_mode):
    env = gym.make("lopal/CarTrack-v0", action_mode=action_mode, render_mode=render_mode)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    env.close()


def test_make_without_prior_import_uses_module_prefix():
    env = gym.make("lopal_envs:lopal/CarTrack-v0")
    assert env.unwrapped.track_spec == DEFAULT_TRACK
    env.close()


def test_sb3_check_env():
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_check_env(CarTrackEnv(action_mode="velocity"), warn=True)
    # the raw box is CarRacing's ([-1, 1] x [0, 1] x [0, 1]); SB3 only recommends symmetry
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(CarTrackEnv(), warn=True)
    assert all("symmetric and normalized Box" in str(w.message) for w in caught)


def test_seeded_rollouts_are_bit_identical_and_seeds_matter():
    env = gym.make("lopal/CarTrack-v0", max_episode_steps=300)
    rng = np.random.default_rng(0)
    actions = rng.uniform([-1, 0, 0], [1, 1, 1], size=(300, 3)).astype(np.float32)

    def run(seed):
        it = iter(actions)
        return rollout(env, lambda obs, info: next(it), seed=seed)

    a, b, c = run(5), run(5), run(6)
    for field in ("poses", "observations", "rewards", "penalties"):
        assert np.array_equal(getattr(a, field), getattr(b, field))
    assert not np.array_equal(a.observations[0], c.observations[0])  # start noise


def test_info_keys_types_and_observation_bounds():
    env = gym.make("lopal/CarTrack-v0")
    obs, info = env.reset(seed=1)
    keys = set(info)
    assert {"penalty", "pose", "progress", "lap_time", "speed"} <= keys
    rng = np.random.default_rng(1)
    for _ in range(400):
        obs, _, terminated, truncated, info = env.step(
            rng.uniform([-1, 0, 0], [1, 1, 1]).astype(np.float32))
        assert set(info) == keys
        assert info["pose"].dtype == np.float64 and info["pose"].shape == (2,)
        assert info["penalty"] in (0.0, 1.0)
        assert 0.0 <= info["progress"] <= 1.0
        assert obs in env.observation_space
        if terminated or truncated:
            break
    assert env.unwrapped.dt == pytest.approx(0.02)


def test_velocity_controller_laps_without_penalty_and_progress_is_monotone():
    env = gym.make("lopal/CarTrack-v0", action_mode="velocity")
    demo = rollout(env, centerline_controller(env), seed=0)
    progress = demo.observations[:, -1]
    assert demo.terminated and not demo.truncated
    assert progress[-1] == pytest.approx(1.0)
    assert np.all(np.diff(progress) >= 0)
    assert demo.penalties.sum() == 0
    # reward: a lap of progress along the road is worth exactly 100, nothing else
    # (no time cost, no penalty); the overshoot of the last step is not paid
    assert demo.rewards.sum() == pytest.approx(100.0, abs=1e-9)
    assert np.all(demo.rewards >= 0)
    # the recorded penalties agree with scoring the poses afterwards
    assert np.array_equal(env.unwrapped.pose_penalties(demo.poses), demo.penalties)
    # the legacy reward: 100 per lap minus 0.02 a step, the last step's overshoot paid
    legacy = rollout(gym.make("lopal/CarTrack-v0", action_mode="velocity", reward="legacy"),
                     centerline_controller(env), seed=0)
    n = len(legacy)
    assert np.array_equal(legacy.poses, demo.poses)
    overshoot = 100 * 0.6 / env.unwrapped.track.length
    assert 100 - 0.02 * n <= legacy.rewards.sum() <= 100 - 0.02 * n + overshoot + 1e-9


def test_penalty_is_one_exactly_while_off_the_road_on_an_oval():
    # (no off-road limit: the way back onto the road takes more than its 5 s)
    env = quiet_env(track=OVAL, action_mode="velocity", off_road_limit=0)
    track = env.track
    env.reset(seed=0)
    penalties, distances = [], []
    # start at (60, 0) heading +y: drive outwards (+x) off the road, then back (-x)
    # until a few steps after the car is on the road again
    outward, back_on = True, None
    for k in range(800):
        twist = (6.0, 4.0) if outward else (-6.0, 0.0)
        _, _, terminated, _, info = env.step(env.twist_to_action(twist))
        penalties.append(info["penalty"])
        distances.append(track.distance(info["pose"][None])[0])
        assert not terminated
        if outward and sum(penalties) >= 30:
            outward = False
        if not outward and back_on is None and info["penalty"] == 0.0:
            back_on = k
        if back_on is not None and k == back_on + 5:
            break
    penalties, distances = np.array(penalties), np.array(distances)
    assert back_on is not None
    assert np.array_equal(penalties, (distances > track.half_width).astype(float))
    first_off = int(np.argmax(penalties == 1))
    assert 0 < first_off < back_on
    assert penalties[:first_off].sum() == 0 and penalties[first_off:back_on].all()
    assert penalties[back_on:].sum() == 0


def test_penalty_at_hand_placed_poses_and_reward_on_a_straight():
    env = quiet_env(track=RECTANGLE)
    # 6 m right of the bottom straight: off the road (half width 5 m)
    _, info = env.reset(seed=0, options={"pose": (100.0, -6.0, 0.0)})
    assert info["penalty"] == 1.0 and info["progress"] == pytest.approx(100.0 / 520.0)
    _, reward, _, _, info = env.step(np.zeros(3, dtype=np.float32))
    assert info["penalty"] == 1.0
    assert reward == pytest.approx(-0.1)  # at rest: no progress, the off-road cost
    env.reset(seed=0, options={"pose": (100.0, -4.0, 0.0), "speed": 10.0})
    _, reward, _, _, info = env.step(np.zeros(3, dtype=np.float32))
    assert info["penalty"] == 0.0
    travelled = info["pose"][0] - 100.0
    assert 0.19 < travelled < 0.2  # 10 m/s for 0.02 s, slightly slowed
    assert reward == pytest.approx(100 * travelled / 520.0, abs=1e-9)
    assert info["lateral_offset"] == pytest.approx(info["pose"][1])
    # the legacy reward: 1.0 off the road and 0.02 a step
    legacy = quiet_env(track=RECTANGLE, reward="legacy")
    legacy.reset(seed=0, options={"pose": (100.0, -6.0, 0.0)})
    assert legacy.step(np.zeros(3, dtype=np.float32))[1] == pytest.approx(-1.0 - 0.02)
    legacy.reset(seed=0, options={"pose": (100.0, -4.0, 0.0), "speed": 10.0})
    assert legacy.step(np.zeros(3, dtype=np.float32))[1] == pytest.approx(reward - 0.02)


def test_reversing_and_shortcuts_do_not_advance_progress():
    # (no off-road limit: the cut across the infield takes more than its 5 s)
    env = quiet_env(track=RECTANGLE, action_mode="velocity", off_road_limit=0)
    # reverse out of the start: arc length goes negative, progress stays 0
    env.reset(seed=0, options={"pose": (1.0, 0.0, math.pi), "speed": 8.0})
    rewards = []
    for _ in range(50):
        _, r, _, _, info = env.step(env.twist_to_action((-8.0, 0.0)))
        rewards.append(r)
        assert info["progress"] <= 1.0 / 520.0
    # the frontier stays at the start (x = 1 m), not wrapped to ~1; nothing is paid
    assert info["progress"] == pytest.approx(1.0 / 520.0) and info["pose"][0] < -5.0
    assert max(rewards) <= 0.0
    # cut straight across the infield from the bottom to the top straight
    env.reset(seed=0, options={"pose": (100.0, 0.0, math.pi / 2), "speed": 10.0})
    for _ in range(400):
        _, _, _, _, info = env.step(env.twist_to_action((0.0, 10.0)))
        if info["pose"][1] > 60.0:
            break
    assert info["pose"][1] > 58.0
    assert info["penalty"] == 0.0  # back on a road ...
    assert info["progress"] < 110.0 / 520.0  # ... but no credit for the 260 m skipped


def test_leaving_the_playfield_terminates_with_exit_penalty():
    env = quiet_env(track=RECTANGLE, playfield_margin=10.0)
    env.reset(seed=0, options={"pose": (100.0, -9.9, -math.pi / 2), "speed": 20.0})
    _, reward, terminated, truncated, _ = env.step(np.zeros(3, dtype=np.float32))
    assert terminated and not truncated
    assert reward < -100.0


def test_terminate_on_penalty_ends_the_episode_at_the_first_off_road_step():
    runs = {}
    for flag in (False, True):
        env = quiet_env(track=OVAL, action_mode="velocity", terminate_on_penalty=flag)
        env.reset(seed=0)
        penalties = []
        for _ in range(200):  # straight outwards (+x) off the road
            _, reward, terminated, _, info = env.step(env.twist_to_action((6.0, 4.0)))
            penalties.append(info["penalty"])
            if terminated:
                break
        runs[flag] = (penalties, terminated, reward)
    free_run, ended = runs[False][0], runs[True][0]
    first_off = free_run.index(1.0)
    assert not runs[False][1] and len(free_run) == 200  # default: drives on off the road
    # the flag ends it exactly at that step, with the same penalised reward
    assert runs[True][1] and ended == free_run[: first_off + 1]
    assert runs[True][2] == pytest.approx(-0.1)  # the off-road cost, no progress paid


@pytest.mark.parametrize("bad, message", [
    (np.array([np.nan, 0.5, 0.0], dtype=np.float32), "finite"),
    (np.array([0.0, np.inf, 0.0]), "finite"),
    (np.zeros(2, dtype=np.float32), "shape"),
    (np.zeros((3, 1), dtype=np.float32), "shape"),
    ("gas", "shape"),
])
def test_bad_actions_raise_clear_errors(bad, message):
    env = CarTrackEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(bad)


def test_out_of_range_actions_are_clipped():
    a, b = CarTrackEnv(), CarTrackEnv()
    a.reset(seed=0), b.reset(seed=0)
    for _ in range(20):
        obs_a, *_ = a.step(np.array([-3.0, 5.0, -1.0]))
        obs_b, *_ = b.step(np.array([-1.0, 1.0, 0.0], dtype=np.float32))
    assert np.array_equal(obs_a, obs_b)


@pytest.mark.parametrize("options, message", [
    ({"pose": (1.0, 2.0)}, "'pose' must be finite"),
    ({"pose": (np.nan, 0.0, 0.0)}, "'pose' must be finite"),
    ({"pose": "start"}, "'pose' must be finite"),
    ({"pose": (1e200, 0.0, 0.0)}, "'pose' must lie inside the playfield"),
    ({"pose": (0.0, -500.0, 0.0)}, "'pose' must lie inside the playfield"),
    ({"speed": 1e6}, "'speed'"),
    ({"speed": np.inf}, "'speed'"),
    ({"speed": "fast"}, "'speed'"),
    ({"speeed": 1.0}, r"unknown reset options \['speeed'\]"),
    ("pose", "must be a dict"),
])
def test_bad_reset_options(options, message):
    env = CarTrackEnv()
    with pytest.raises(ValueError, match=message):
        env.reset(options=options)


def test_reset_options_inside_the_limits_keep_observations_in_the_space():
    env = CarTrackEnv()
    (x_lo, y_lo, x_hi, y_hi) = env._play_box
    for pose, speed in [((x_lo, y_lo, 0.3), 60.0), ((x_hi, y_hi, -2.0), -60.0)]:
        obs, _ = env.reset(seed=0, options={"pose": pose, "speed": speed})
        assert obs in env.observation_space
        obs, *_ = env.step(np.array([1.0, 1.0, 0.0], dtype=np.float32))
        assert obs in env.observation_space


@pytest.mark.parametrize("kwargs, name", [
    ({"action_mode": "joystick"}, "action_mode"),
    ({"render_mode": "ascii"}, "render_mode"),
    ({"track_width": -1.0}, "track_width"),
    ({"track_width": np.nan}, "track_width"),
    ({"max_speed": 0.0}, "max_speed"),
    ({"substeps": 2.5}, "substeps"),
    ({"substeps": 0}, "substeps"),
    ({"substeps": True}, "substeps"),
    ({"start_offset_noise": -1.0}, "start_offset_noise"),
    ({"start_offset_noise": 6.0}, "start_offset_noise"),  # beyond the road's half width
    ({"start_heading_noise": np.nan}, "start_heading_noise"),
    ({"start_heading_noise": 4.0}, "start_heading_noise"),
    ({"penalty_weight": np.nan}, "penalty_weight"),
    ({"penalty_weight": -1.0}, "penalty_weight"),
    ({"time_cost": np.inf}, "time_cost"),
    ({"exit_penalty": np.nan}, "exit_penalty"),
    ({"exit_penalty": "big"}, "exit_penalty"),
    ({"playfield_margin": -100.0}, "playfield_margin"),
    ({"playfield_margin": 2.0}, "playfield_margin"),  # the road must lie inside
    ({"terminate_on_penalty": "yes"}, "terminate_on_penalty"),
    ({"terminate_on_penalty": 1}, "terminate_on_penalty"),
    ({"reward": "sparse"}, "reward"),
    ({"progress_margin": -1.0}, "progress_margin"),
    ({"progress_margin": np.inf}, "progress_margin"),
    ({"track": "seven"}, "track"),
])
def test_bad_constructor_arguments_name_the_kwarg(kwargs, name):
    with pytest.raises(ValueError, match=name) as caught:
        CarTrackEnv(**kwargs)
    assert "\n" not in str(caught.value)  # one line


def test_step_before_reset_and_after_termination_raise():
    env = CarTrackEnv()
    with pytest.raises(ResetNeeded, match="reset"):
        env.step(np.zeros(3, dtype=np.float32))
    env = quiet_env(track=RECTANGLE, playfield_margin=10.0)
    env.reset(seed=0, options={"pose": (100.0, -9.9, -math.pi / 2), "speed": 20.0})
    assert env.step(np.zeros(3, dtype=np.float32))[2]  # terminated: left the playfield
    with pytest.raises(ResetNeeded, match="terminated"):
        env.step(np.zeros(3, dtype=np.float32))
    env.reset(seed=0)
    env.step(np.zeros(3, dtype=np.float32))  # a reset makes it steppable again


def test_twist_to_action_scales_clips_and_validates():
    env = CarTrackEnv(action_mode="velocity", max_speed=20.0)
    assert np.allclose(env.twist_to_action([10.0, -5.0]), [0.5, -0.25])
    # s is already inside a DS twist (eq. 5): applying it again would slow the car by s^2
    assert np.allclose(env.twist_to_action([10.0, -5.0], speed_scale=0.5), [0.5, -0.25])
    assert env.unwrapped.last_speed_scale == 0.5
    clipped = env.twist_to_action([60.0, 30.0])  # direction kept, largest component 1
    assert np.allclose(clipped, [1.0, 0.5]) and clipped.dtype == np.float32
    assert clipped in env.action_space
    with pytest.raises(ValueError, match="shape"):
        env.twist_to_action([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="finite"):
        env.twist_to_action([np.nan, 0.0])
    with pytest.raises(ValueError, match="velocity"):
        CarTrackEnv().twist_to_action([1.0, 0.0])


def test_velocity_mode_tracks_the_commanded_velocity():
    env = quiet_env(track=RECTANGLE, action_mode="velocity")
    env.reset(seed=0, options={"pose": (5.0, 0.0, 0.0)})
    for _ in range(400):  # 8 s towards +x at 12 m/s along the bottom straight
        obs, *_ = env.step(env.twist_to_action((12.0, 0.0)))
    assert obs[4] == pytest.approx(12.0, abs=0.6)  # forward speed
    assert abs(obs[2] - 1.0) < 1e-3  # heading +x
    for _ in range(150):  # stop
        obs, *_ = env.step(env.twist_to_action((0.0, 0.0)))
    assert abs(obs[4]) < 0.1


def test_pose_penalties_vectorized_and_validated():
    env = quiet_env(track=RECTANGLE)
    poses = np.array([[100.0, 0.0], [100.0, 4.99], [100.0, -5.01], [100.0, 30.0],
                      [205.0, 30.0], [-3.0, -3.0], [-4.0, -4.0]])
    expected = [0, 0, 1, 1, 0, 0, 1]  # corner: distance to the vertex (0, 0)
    assert np.array_equal(env.pose_penalties(poses), expected)
    with pytest.raises(ValueError, match="shape"):
        env.pose_penalties(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="NaN"):
        env.pose_penalties([[np.nan, 0.0]])


def test_car_coasts_with_rolling_resistance_and_drag():
    """Hand value: deceleration = (c_rr m g + c_d u^2) / m, on the road, no pedals."""
    env = quiet_env(track=RECTANGLE)
    env.reset(seed=0, options={"pose": (100.0, 0.0, 0.0), "speed": 10.0})
    obs, *_ = env.step(np.zeros(3, dtype=np.float32))
    p = env.car.params
    decel = (p.rolling_road * p.mass * 9.81 + p.drag * 10.0**2) / p.mass
    assert (10.0 - obs[4]) / env.dt == pytest.approx(decel, rel=2e-3)


def test_slow_steady_turn_matches_the_kinematic_bicycle_radius():
    """At walking pace the tyres barely slip: the radius is wheelbase / tan(delta)."""
    env = quiet_env(track=RECTANGLE, off_road_limit=0)  # the circle leaves the road for > 5 s
    env.reset(seed=0, options={"pose": (100.0, 0.0, 0.0), "speed": 3.0})
    p = env.car.params
    steer = -0.5  # left: wheel angle 0.5 * max_steer once the actuator has turned
    xs, speed = [], 3.0
    for k in range(600):
        throttle = 0.1 if speed < 3.0 else 0.0  # hold about 3 m/s
        obs, *_ = env.step(np.array([steer, throttle, 0.0], dtype=np.float32))
        speed = obs[4]
        if k > 100:
            xs.append(obs[:2].astype(np.float64))
    xs = np.array(xs)
    # least-squares circle fit
    a = np.column_stack([2 * xs, np.ones(len(xs))])
    b = (xs**2).sum(axis=1)
    cx, cy, c = np.linalg.lstsq(a, b, rcond=None)[0]
    radius = math.sqrt(c + cx**2 + cy**2)
    assert radius == pytest.approx(p.wheelbase / math.tan(0.5 * p.max_steer), rel=0.05)


def test_grass_slows_the_car_more_than_the_road():
    speeds = []
    for y in (0.0, -8.0):
        env = quiet_env(track=RECTANGLE)
        env.reset(seed=0, options={"pose": (40.0, y, 0.0), "speed": 10.0})
        for _ in range(150):
            obs, *_ = env.step(np.zeros(3, dtype=np.float32))
        speeds.append(obs[4])
    assert speeds[1] < speeds[0] - 1.0
