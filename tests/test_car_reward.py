"""lopal/CarTrack-v0: progress only along the road, the reward, the registered variants."""

import copy
import csv
import math
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import lopal_envs
from lopal_envs.car.demonstrator import HumanLikeDriver, centerline_controller
from lopal_envs.car.env import (
    DEFAULT_REWARD,
    LAP_REWARD,
    OFF_ROAD_LIMIT,
    RANDOM_SEED_MIN,
    CarTrackEnv,
)
from lopal_envs.rollout import rollout

RECTANGLE = np.array([[0.0, 0.0], [200.0, 0.0], [200.0, 60.0], [0.0, 60.0]])


def quiet_env(**kw):
    kw.setdefault("start_offset_noise", 0.0)
    kw.setdefault("start_heading_noise", 0.0)
    return CarTrackEnv(**kw)


def road_follower(env, speed=10.0, preview=8.0):
    """Velocity mode: head for the centerline point `preview` m ahead of the car's own
    nearest point (not of the env's progress, which a shortcut freezes)."""
    track = env.unwrapped.track
    state = {"segment": None}

    def controller(obs, info):
        x, y = info["pose"]
        if state["segment"] is None:
            state["segment"] = track.nearest_segment(x, y)
        state["segment"], s, _ = track.project(state["segment"], x, y)
        direction = track.point_at(s + preview) - info["pose"]
        return env.unwrapped.twist_to_action(direction / np.linalg.norm(direction) * speed)

    return controller


def test_the_issues_shortcut_neither_completes_the_lap_nor_pays():
    """Straight across the infield to the 50 % point, then along the road: no lap."""
    env = quiet_env(action_mode="velocity", off_road_limit=0)  # the crossing takes > 5 s
    track = env.track
    obs, info = env.reset(seed=0)
    halfway = track.point_at(0.5 * track.length)
    rewards = []
    while np.linalg.norm(halfway - info["pose"]) > 3.0:
        direction = halfway - info["pose"]
        obs, reward, terminated, _, info = env.step(
            env.twist_to_action(12.0 * direction / np.linalg.norm(direction)))
        rewards.append(reward)
        assert not terminated
    assert info["progress"] < 0.05  # the frontier stayed where the car left the road
    # along the road from there, back to (and 2 m past) the start line
    follow = road_follower(env)
    travelled = 0.0
    while travelled < 0.5 * track.length + 2.0:
        before = info["pose"]
        obs, reward, terminated, _, info = env.step(follow(obs, info))
        travelled += float(np.linalg.norm(info["pose"] - before))
        rewards.append(reward)
        assert not terminated and not info["is_success"]
    assert info["progress"] < 0.05
    assert sum(r for r in rewards if r > 0) < 100 * 10.0 / track.length  # no jump paid
    # one more whole lap along the road completes it: every part driven, in order
    steps = 0
    while not terminated:
        obs, reward, terminated, truncated, info = env.step(follow(obs, info))
        rewards.append(reward)
        steps += 1
        assert not truncated
    assert info["is_success"] and info["progress"] == 1.0
    assert steps * env.dt * 10.0 > 0.9 * track.length
    assert sum(r for r in rewards if r > 0) <= LAP_REWARD + 1e-9  # one lap, paid once


def test_the_legacy_env_keeps_paying_the_shortcut_as_before():
    env = quiet_env(action_mode="velocity", reward="legacy")
    track = env.track
    obs, info = env.reset(seed=0)
    halfway = track.point_at(0.5 * track.length)
    paid = 0.0
    while np.linalg.norm(halfway - info["pose"]) > 3.0:
        direction = halfway - info["pose"]
        obs, reward, _, _, info = env.step(
            env.twist_to_action(12.0 * direction / np.linalg.norm(direction)))
        paid += reward + 1.0 * info["penalty"] + 0.02  # the progress term alone
    # the raw projection jumped with the car, and the jump was paid
    assert info["progress"] > 0.4 and paid == pytest.approx(100 * info["progress"], abs=1.0)


def test_reverse_then_forward_pays_each_metre_once_and_completes_after_a_full_lap():
    # (the rectangle's square corners take the follower off the road for > 5 s)
    env = quiet_env(track=RECTANGLE, action_mode="velocity", off_road_limit=0)
    obs, info = env.reset(seed=0, options={"pose": (1.0, 0.0, math.pi), "speed": 8.0})
    for _ in range(100):  # reverse over the start line, 10+ m behind it
        obs, reward, terminated, _, info = env.step(env.twist_to_action((-8.0, 0.0)))
        assert reward <= 0.0 and info["progress"] == pytest.approx(1.0 / 520.0)
        assert not terminated
    assert info["pose"][0] < -10.0
    demo_rewards, progress = [], [info["progress"]]
    follow = road_follower(env, speed=8.0)
    terminated = False
    for _ in range(5000):
        obs, reward, terminated, _, info = env.step(follow(obs, info))
        demo_rewards.append(reward)
        progress.append(info["progress"])
        if terminated:
            break
    assert terminated and info["is_success"]
    assert np.all(np.diff(progress) >= 0)
    # the metres driven again up to where the car turned are not paid twice
    paid = sum(r for r in demo_rewards if r > 0)
    assert paid == pytest.approx(LAP_REWARD * 519.0 / 520.0, abs=0.5)
    assert paid <= LAP_REWARD * 519.0 / 520.0 + 1e-9


def test_a_lap_driven_backwards_completes_nothing():
    env = quiet_env(track=RECTANGLE, action_mode="velocity")
    obs, info = env.reset(seed=0, options={"pose": (100.0, 0.0, math.pi)})
    track = env.track
    segment = 0
    rewards = []
    for _ in range(3000):  # clockwise along the road
        x, y = info["pose"]
        segment, s, _ = track.project(segment, x, y)
        direction = track.point_at(s - 8.0) - info["pose"]
        obs, reward, terminated, _, info = env.step(
            env.twist_to_action(10.0 * direction / np.linalg.norm(direction)))
        rewards.append(reward)
        assert not terminated
    assert s < 100.0 - 520.0  # more than a lap backwards
    assert info["progress"] == pytest.approx(100.0 / 520.0)
    assert max(rewards) <= 0.0


def test_random_driving_never_earns_a_big_step_reward():
    """The issue's case: one random step from 11 m off the road earned 32.06."""
    env = CarTrackEnv()
    rng = np.random.default_rng(0)
    (x_lo, y_lo, x_hi, y_hi) = env._play_box
    track = env.track
    largest, far = -np.inf, -np.inf
    for _ in range(150):
        pose = (rng.uniform(x_lo, x_hi), rng.uniform(y_lo, y_hi), rng.uniform(-np.pi, np.pi))
        env.reset(seed=int(rng.integers(1000)),
                  options={"pose": pose, "speed": float(rng.uniform(0, 25))})
        for _ in range(20):
            _, reward, terminated, _, info = env.step(
                rng.uniform([-1, 0, 0], [1, 1, 1]).astype(np.float32))
            largest = max(largest, reward)
            beyond = track.distance(info["pose"][None])[0] - track.half_width
            if beyond > env.progress_margin:
                far = max(far, reward)
            if terminated:
                break
    # at most one step of travel along the road (<= 0.7 m, x 1.8 inside a bend)
    assert largest <= LAP_REWARD * 1.3 / track.length
    assert far <= 0.0  # beyond the margin: no progress at all, only the off-road cost


def test_progress_counts_within_the_margin_unpaid_and_not_beyond_it():
    runs = {}
    for beyond in (2.0, 5.0):  # m beyond the road's edge (margin 3 m), on the grass
        env = quiet_env(track=RECTANGLE)
        _, info = env.reset(seed=0, options={"pose": (20.0, -5.0 - beyond, 0.0), "speed": 10.0})
        start = info["progress"]
        rewards = []
        for _ in range(100):
            _, reward, _, _, info = env.step(np.array([0.0, 0.3, 0.0], dtype=np.float32))
            rewards.append(reward)
        runs[beyond] = (info["progress"] - start, rewards, info["pose"][0] - 20.0)
    gained, rewards, travelled = runs[2.0]
    assert gained * 520.0 == pytest.approx(travelled, abs=0.5)  # the frontier follows ...
    assert np.allclose(rewards, -0.1)  # ... unpaid: only the off-road cost
    gained, rewards, travelled = runs[5.0]
    assert travelled > 15.0 and gained == 0.0 and np.allclose(rewards, -0.1)


def test_legacy_reward_is_the_raw_projection_formula():
    """reward="legacy": 100 ds / L - penalty - 0.02 with ds the raw projection's advance
    (recomputed here from the recorded poses), the reward before this rule existed."""
    env = gym.make("lopal/CarTrack-v0", reward="legacy")
    demo = rollout(env, HumanLikeDriver(env, "sloppy", 3), seed=3)
    assert demo.penalties.sum() > 0 and demo.terminated
    track = env.unwrapped.track
    env.reset(seed=3)  # the start position (not in the demo): the same seed, the same start
    segment, s_prev, _ = track.project(0, *env.unwrapped.car.body.position)
    expected = []
    for (x, y), penalty in zip(demo.poses, demo.penalties, strict=True):
        segment, s, _ = track.project(segment, x, y)
        expected.append(100.0 * (s - s_prev) / track.length - 1.0 * penalty - 0.02)
        s_prev = s
    np.testing.assert_allclose(demo.rewards, expected, rtol=0, atol=1e-9)


@pytest.fixture(scope="module")
def reward_table(script):
    return script("car_reward_table")


@pytest.fixture(scope="module")
def ordering_rows(reward_table):
    return reward_table.ordering_rows()


@pytest.mark.parametrize("track", [lopal_envs.car.env.DEFAULT_TRACK, 3, 12])
def test_default_reward_orders_the_six_behaviours(reward_table, ordering_rows, track):
    """clean lap > lap with penalties > part of a lap > standing still >= off the road
    and staying there >= off the map, and each behaviour is what its name says."""
    rows = {r["behaviour"]: r for r in ordering_rows if r["track"] == track}
    assert list(rows) == list(reward_table.BEHAVIOURS)
    clean, penalised, part, still, stay, leave = rows.values()
    assert clean["lap"] == 1.0 and clean["penalised"] == 0
    assert penalised["lap"] == 1.0 and penalised["penalised"] > 0
    assert 0.4 < part["lap"] < 0.6 and part["penalised"] == OFF_ROAD_LIMIT  # cut short
    assert still["steps"] == 5000 and still["lap"] < 1e-9  # the time limit
    assert stay["penalised"] == OFF_ROAD_LIMIT and stay["lap"] < 0.02
    assert leave["penalised"] < OFF_ROAD_LIMIT  # it left the map before the off-road limit
    returns = [r[DEFAULT_REWARD] for r in rows.values()]
    assert reward_table.is_ordered(returns)
    assert returns[0] == pytest.approx(100.0) and returns[3] == 0.0 and returns[5] < -50.0
    # the previous default let a lost car pay more than leaving the map (quitting paid)
    assert rows["leaving the road and staying there"]["road"] < -400 < leave["road"]


def test_is_ordered_needs_every_inequality(reward_table):
    assert reward_table.is_ordered([100, 90, 20, 0, 0, -30])  # ties allowed where stated
    for broken in ([100, 100, 20, 0, -1, -2], [100, 90, 0, 0, -1, -2],
                   [100, 90, 20, 0, 1, -2], [100, 90, 20, 0, -3, -2]):
        assert not reward_table.is_ordered(broken), broken


def test_the_shipped_return_table_is_a_fresh_runs(reward_table, ordering_rows):
    """docs/results/car_reward.csv (docs/car_reward.md's table, scripts/make_tables.py)
    gives the table a run of the behaviours gives now."""
    with open(reward_table.SHIPPED, newline="") as fh:
        shipped = reward_table.from_file(list(csv.DictReader(fh)))
    assert reward_table.ordering_table(shipped) == reward_table.ordering_table(ordering_rows), (
        "docs/results/car_reward.csv is stale: python scripts/car_reward_table.py --ship, "
        "then python scripts/make_tables.py")


def test_off_road_limit_ends_the_episode_at_the_limit_th_consecutive_penalty():
    for kwargs, limit in (({}, OFF_ROAD_LIMIT), ({"off_road_limit": 40}, 40)):
        env = quiet_env(track=RECTANGLE, **kwargs)
        # on the grass below the bottom straight, rolling slowly to a stop
        env.reset(seed=0, options={"pose": (20.0, -20.0, 0.0), "speed": 2.0})
        steps, terminated = 0, False
        while not terminated:
            _, reward, terminated, _, info = env.step(np.array([0, 0, 1], dtype=np.float32))
            steps += 1
            assert info["penalty"] == 1.0 and reward == pytest.approx(-0.1)
        assert steps == limit and not info["is_success"]


def test_back_on_the_road_restarts_the_off_road_count():
    env = quiet_env(track=RECTANGLE, off_road_limit=150)
    obs, info = env.reset(seed=0, options={"pose": (20.0, 0.0, 0.0), "speed": 8.0})
    penalties, out = [], True
    for _ in range(600):  # along the bottom straight, weaving over its right edge (y = -5)
        out = info["lateral_offset"] > -2.0 or (out and info["lateral_offset"] > -6.5)
        heading_error = math.atan2(obs[3], obs[2]) - (-0.3 if out else 0.3)
        steer = float(np.clip(3.0 * heading_error, -1.0, 1.0))
        obs, _, terminated, _, info = env.step(np.array([steer, 0.6, 0.0], dtype=np.float32))
        penalties.append(info["penalty"])
        assert not terminated
    edges = np.flatnonzero(np.diff(np.concatenate([[0], penalties, [0]])))
    runs = edges[1::2] - edges[::2]
    assert len(runs) >= 2 and sum(runs) > 150 > max(runs)  # off often, never 150 in a row


@pytest.mark.parametrize("kwargs", [{"off_road_limit": 0}, {"reward": "road"},
                                    {"reward": "legacy"}])
def test_without_an_off_road_limit_a_lost_car_runs_to_the_time_limit(kwargs):
    env = gym.make("lopal/CarTrack-v0", **kwargs)
    env.reset(seed=0, options={"pose": (*env.unwrapped.track.centerline[0] + (0, 30.0), 0.0)})
    for _ in range(OFF_ROAD_LIMIT + 50):
        _, _, terminated, _, info = env.step(np.array([0, 0, 1], dtype=np.float32))
        assert info["penalty"] == 1.0 and not terminated


@pytest.mark.parametrize("value", [-1, 2.5, True, "250"])
def test_off_road_limit_is_validated(value):
    with pytest.raises(ValueError, match="off_road_limit"):
        CarTrackEnv(off_road_limit=value)


def test_timeout_and_road_give_the_shipped_demos_the_same_rewards():
    """The demos' longest excursion (194 steps) is under the limit: their rewards
    (recorded under the default) are the previous default's, step for step."""
    env = gym.make("lopal/CarTrack-v0", reward="road")
    for demo in lopal_envs.default_demos("lopal/CarTrack-v0")[13:]:
        replayed = replay(env, demo)
        np.testing.assert_array_equal(replayed, demo.rewards)


def replay(env, demo) -> np.ndarray:
    env.reset(seed=demo.meta["seed"])
    return np.array([env.step(a)[1] for a in demo.actions])


def test_is_success_only_when_the_lap_is_complete():
    env = gym.make("lopal/CarTrack-v0", action_mode="velocity")
    flags = []
    demo = rollout(env, centerline_controller(env), seed=0,
                   on_step=lambda *args: flags.append(args[-1]["is_success"]))
    assert env.reset(seed=0)[1]["is_success"] is False
    assert flags[-1] is True and not any(flags[:-1]) and demo.terminated


# ----------------------------------------------------------------- variants
def test_registered_variants():
    expected = {
        "lopal/CarTrack-v0": ({}, 90.0),
        "lopal/CarTrackStrict-v0": ({"terminate_on_penalty": True}, 99.0),
        "lopal/CarTrackRandom-v0": ({"track": "random"}, 90.0),
    }
    for env_id, (kwargs, threshold) in expected.items():
        spec = gym.spec(env_id)
        assert spec.kwargs == kwargs and spec.reward_threshold == threshold
        assert spec.max_episode_steps == 5000
        assert lopal_envs.default_demos_dir(env_id) == lopal_envs.default_demos_dir(
            "lopal/CarTrack-v0")
    strict = gym.make("lopal/CarTrackStrict-v0")
    assert strict.unwrapped.terminate_on_penalty and strict.unwrapped.reward_scheme == "timeout"
    # every shipped demo stays below the default threshold; a clean lap is above both
    assert max(d.rewards.sum() for d in lopal_envs.default_demos("lopal/CarTrack-v0")) < 90.0


@pytest.mark.parametrize("env_id", ["lopal/CarTrackStrict-v0", "lopal/CarTrackRandom-v0"])
def test_variants_pass_check_env_without_warnings(env_id):
    env = gym.make(env_id, action_mode="velocity")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)


def test_random_track_variant_draws_a_new_seeded_track_at_every_reset():
    env = gym.make("lopal/CarTrackRandom-v0", render_mode="rgb_array")
    seeds, lengths = [], []
    frames = []
    for seed in (0, 1, 0):
        obs, _ = env.reset(seed=seed)
        seeds.append(env.unwrapped.track_seed)
        lengths.append(env.unwrapped.track.length)
        frames.append(env.render())
        assert obs in env.observation_space
        for _ in range(50):
            obs, *_ = env.step(np.array([0.2, 1.0, 0.0], dtype=np.float32))
            assert obs in env.observation_space
    assert seeds[0] == seeds[2] != seeds[1] and min(seeds) >= RANDOM_SEED_MIN
    assert lengths[0] == lengths[2] != lengths[1]
    assert np.array_equal(frames[0], frames[2]) and not np.array_equal(frames[0], frames[1])
    unseeded = {(env.reset()[0], env.unwrapped.track_seed)[1] for _ in range(4)}
    assert len(unseeded) == 4
    # a generated seed below RANDOM_SEED_MIN (a held-out one) makes the same track
    held_out = gym.make("lopal/CarTrack-v0", track=seeds[1])
    assert held_out.unwrapped.track.length == lengths[1]


# --------------------------------------------------------------- copies
@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_copies_are_independent_and_identical(how):
    env = CarTrackEnv(render_mode="rgb_array")
    env.reset(seed=4)
    rng = np.random.default_rng(0)
    for _ in range(60):
        env.step(rng.uniform([-1, 0, 0], [1, 1, 1]).astype(np.float32))
    frame = env.render()
    twin = copy.deepcopy(env) if how == "deepcopy" else pickle.loads(pickle.dumps(env))
    assert np.array_equal(twin.render(), frame)
    actions = rng.uniform([-1, 0, 0], [1, 1, 1], (40, 3)).astype(np.float32)
    from_twin = [twin.step(a) for a in actions]  # stepping the copy ...
    assert np.array_equal(env.render(), frame)  # ... leaves the original where it was
    from_env = [env.step(a) for a in actions]
    for (o1, r1, *_), (o2, r2, *_) in zip(from_env, from_twin, strict=True):
        assert np.array_equal(o1, o2) and r1 == r2
    twin.close()
    assert env.render().shape == frame.shape  # closing the copy leaves the original's own
