"""Demonstrations -> SB3 transitions, action scaling, the local-performance reward term."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from test_rlpd_envs import ENV_ID

from lopal import Demonstration
from lopal_baselines.rlpd.demos import (
    LocalPerformanceReward,
    demos_to_transitions,
    observation_statistics,
    scale_actions,
    shaped_rewards,
    trailing_local_performance,
    unscale_actions,
)
from lopal_baselines.rlpd.policies import RLPDPolicy

OBS = spaces.Box(-2.0, 2.0, (2,), dtype=np.float32)
ACT = spaces.Box(-0.1, 0.1, (1,), dtype=np.float32)


def _demo(terminated=True, truncated=False, **overrides):
    fields = dict(
        poses=np.array([[0.0], [0.1], [0.2]]), penalties=np.array([0.0, 1.0, 0.0]),
        actions=np.array([[0.1], [-0.1], [0.0]]),
        observations=np.array([[0.0, 1.0], [0.1, 0.9], [0.2, 0.8], [0.3, 0.7]]),
        rewards=np.array([-1.0, -2.0, -3.0]), terminated=terminated, truncated=truncated,
        env_id=ENV_ID,
    )
    fields.update(overrides)
    return Demonstration(**fields)


def test_trailing_local_performance_matches_hand_values():
    p = [0.0, 1.0, 1.0, 0.0, 0.0]
    np.testing.assert_allclose(trailing_local_performance(p, 0), [1, 0, 0, 1, 1])
    np.testing.assert_allclose(trailing_local_performance(p, 1), [1, 0.5, 0, 0.5, 1])
    np.testing.assert_allclose(trailing_local_performance(p, 2), [1, 0.5, 1 / 3, 1 / 3, 2 / 3])


def test_trailing_local_performance_rejects_bad_input():
    with pytest.raises(ValueError, match="q must be"):
        trailing_local_performance([0.0], -1)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        trailing_local_performance([0.0, 1.5], 1)


def test_shaped_rewards_add_weighted_local_performance_minus_one():
    # l = [1, 0.5, 0, 0.5, 1] (q = 1), weight 2: r + 2 (l - 1)
    shaped = shaped_rewards(np.ones(5), [0, 1, 1, 0, 0], weight=2.0, q=1)
    np.testing.assert_allclose(shaped, [1, 0, -1, 0, 1])


def test_online_wrapper_gives_the_demo_reward_function():
    raw, shaped = gym.make(ENV_ID), LocalPerformanceReward(gym.make(ENV_ID), weight=2.0, q=2)
    raw.reset(seed=5)
    shaped.reset(seed=5)
    rewards, shaped_r, penalties = [], [], []
    for t in range(25):  # into the penalty region and back out
        action = np.array([-0.1 if t < 8 else 0.1], dtype=np.float32)
        _, r, *_, info = raw.step(action)
        _, s, *_ = shaped.step(action)
        rewards.append(r)
        shaped_r.append(s)
        penalties.append(info["penalty"])
    assert 0 < sum(penalties) < len(penalties)
    np.testing.assert_allclose(shaped_r, shaped_rewards(rewards, penalties, 2.0, 2))


def test_wrapper_window_restarts_at_reset():
    env = LocalPerformanceReward(gym.make(ENV_ID), weight=1.0, q=5)
    env.reset(seed=0)
    env.unwrapped.x = -0.9
    _, r_pen, *_ = env.step(np.array([0.0], dtype=np.float32))  # penalised step
    env.reset(seed=0)
    _, r, *_, info = env.step(np.array([0.1], dtype=np.float32))
    assert info["penalty"] == 0.0
    assert r == pytest.approx(-abs(0.6 - env.unwrapped.x))  # no leftover penalty
    assert r_pen == pytest.approx(-1.5 - 1.0)


def test_action_scaling_matches_sb3_and_round_trips():
    car_like = spaces.Box(np.array([-1.0, 0.0, 0.0], np.float32), np.ones(3, np.float32))
    policy = RLPDPolicy(spaces.Box(-1, 1, (4,), np.float32), car_like, lambda _: 3e-4,
                        net_arch=[8], n_critics=2)
    actions = np.array([[-1.0, 0.0, 1.0], [0.5, 0.25, 0.75], [1.0, 1.0, 0.0]])
    scaled = scale_actions(actions, car_like)
    np.testing.assert_allclose(scaled, policy.scale_action(actions), atol=1e-7)
    np.testing.assert_allclose(scaled, [[-1, -1, 1], [0.5, -0.5, 0.5], [1, 1, -1]])
    np.testing.assert_allclose(unscale_actions(scaled, car_like), actions, atol=1e-7)
    np.testing.assert_allclose(policy.unscale_action(scaled), actions, atol=1e-6)


def test_transitions_use_true_final_observation_and_terminal_mask():
    demo = _demo()
    out = demos_to_transitions([demo], OBS, ACT)
    np.testing.assert_array_equal(out["observations"], demo.observations[:3].astype(np.float32))
    np.testing.assert_array_equal(out["next_observations"][-1], np.float32([0.3, 0.7]))
    np.testing.assert_allclose(out["actions"][:, 0], [1.0, -1.0, 0.0])
    np.testing.assert_array_equal(out["dones"], [0, 0, 1])
    np.testing.assert_allclose(out["rewards"], [-1, -2, -3])
    assert out["observations"].dtype == np.float32 and out["actions"].dtype == np.float32


def test_timeouts_and_unfinished_demos_bootstrap():
    for demo in (_demo(terminated=False, truncated=True), _demo(terminated=False)):
        np.testing.assert_array_equal(demos_to_transitions([demo], OBS, ACT)["dones"], [0, 0, 0])


def test_terminal_penalties_end_transitions_where_the_online_episode_would_end():
    # penalties [0, 1, 0]: the penalised step is terminal too, the timed-out end is not
    for demo, expected in ((_demo(), [0, 1, 1]), (_demo(terminated=False, truncated=True), [0, 1, 0])):
        out = demos_to_transitions([demo], OBS, ACT, terminal_penalties=True)
        np.testing.assert_array_equal(out["dones"], expected)


def test_transitions_concatenate_demos_and_shape_rewards():
    out = demos_to_transitions([_demo(), _demo(terminated=False)], OBS, ACT,
                               lp_weight=1.0, lp_window=1)
    assert out["rewards"].shape == (6,)
    # penalties [0, 1, 0], q = 1: l = [1, 0.5, 0.5]
    np.testing.assert_allclose(out["rewards"][:3], [-1.0, -2.5, -3.5])
    np.testing.assert_array_equal(out["dones"], [0, 0, 1, 0, 0, 0])


@pytest.mark.parametrize("overrides, message", [
    ({"actions": None}, "field 'actions' is missing"),
    ({"rewards": None}, "field 'rewards' is missing"),
    ({"actions": np.array([[0.1], [0.5], [0.0]])}, "leaves the action space.*index 1"),
    ({"actions": np.zeros((3, 2))}, "field 'actions' has shape"),
    ({"observations": np.zeros((4, 3))}, "field 'observations' has shape"),
    ({"env_id": "lopal/PipeTrace-v0"}, "field 'env_id'"),
])
def test_bad_demonstrations_are_refused_with_the_field_named(overrides, message):
    with pytest.raises(ValueError, match=message) as err:
        demos_to_transitions([_demo(**overrides)], OBS, ACT, env_id=ENV_ID, names=["d.npz"])
    assert "d.npz" in str(err.value)


def test_env_id_with_module_prefix_is_the_same_env():
    demo = _demo(env_id="lopal/CarTrack-v0")
    obs = spaces.Box(-2, 2, (2,), np.float32)
    demos_to_transitions([demo], obs, ACT, env_id="lopal_envs:lopal/CarTrack-v0")


def test_no_demonstrations_is_an_error():
    with pytest.raises(ValueError, match="at least one demonstration"):
        demos_to_transitions([], OBS, ACT)


def test_observation_statistics_match_hand_values():
    # observations x: 0, .1, .2, .3 (mean .15, population std sqrt(.0125)); y: 1 .. .7
    mean, scale = observation_statistics([_demo()])
    np.testing.assert_allclose(mean, [0.15, 0.85])
    np.testing.assert_allclose(scale, [np.sqrt(0.0125)] * 2)
    constant = _demo(observations=np.array([[0.0, 3.0], [1.0, 3.0], [2.0, 3.0], [3.0, 3.0]]))
    mean, scale = observation_statistics([_demo(), constant])  # pooled over both demos
    np.testing.assert_allclose(mean, [(0.6 + 6.0) / 8, (3.4 + 12.0) / 8])
    assert scale[1] > 0
    mean, scale = observation_statistics([constant])
    assert scale[1] == 1.0 and mean[1] == 3.0  # no spread: shifted, not blown up
    with pytest.raises(ValueError, match="need demonstrations"):
        observation_statistics([])


def test_replayed_demos_carry_the_training_envs_reward():
    import gymnasium as gym

    import lopal_envs  # noqa: F401
    from lopal_baselines.rlpd.demos import replay_rewards
    from lopal_envs.rollout import rollout

    road = gym.make("lopal/CarTrack-v0")
    rng = np.random.default_rng(0)
    actions = rng.uniform([-0.3, 0.6, 0.0], [0.3, 1.0, 0.1], (300, 3)).astype(np.float32)
    steps = iter(actions)
    demo = rollout(road, lambda obs, info: next(steps), seed=5, max_steps=300)
    assert demo.meta["seed"] == 5  # rollout records its reset seed
    legacy = gym.make("lopal/CarTrack-v0", reward="legacy")
    relabelled = replay_rewards(demo, legacy.unwrapped, name="lap.npz")
    again = iter(actions)
    truth = rollout(legacy, lambda obs, info: next(again), seed=5, max_steps=300)
    np.testing.assert_array_equal(relabelled.rewards, truth.rewards)
    assert not np.array_equal(relabelled.rewards, demo.rewards)  # another reward function
    np.testing.assert_array_equal(relabelled.poses, demo.poses)
    same = replay_rewards(demo, road.unwrapped)
    np.testing.assert_array_equal(same.rewards, demo.rewards)
    other_track = gym.make("lopal/CarTrack-v0", track=3)
    with pytest.raises(ValueError, match="lap.npz: replayed in the training env it leaves"):
        replay_rewards(demo, other_track.unwrapped, name="lap.npz")
    unseeded = Demonstration(poses=demo.poses, penalties=demo.penalties, actions=demo.actions)
    with pytest.raises(ValueError, match="cannot be replayed"):
        replay_rewards(unseeded, road.unwrapped)
    for env in (road, legacy, other_track):
        env.close()
