"""What stepping past an episode's end does, the same in every lopal env.

Gymnasium leaves ``step()`` after a truncation undefined. Here it is defined: after a
truncation (the registration's ``max_episode_steps``, Gymnasium's ``TimeLimit``) the
episode goes on exactly as under a longer limit, ``truncated`` stays True; after a
termination ``step()`` raises ``ResetNeeded`` until ``reset()`` (tested per env in
``test_car_env.py`` and ``test_pipe_env.py``).
"""

import gymnasium as gym
import numpy as np
import pytest

import lopal_envs  # noqa: F401  (registers the env ids)

ENV_IDS = ["lopal/CarTrack-v0", "lopal/PipeTrace-v0"]


def _steps(env, actions):
    out = []
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(action)
        out.append((obs, reward, terminated, truncated, sorted(info)))
    return out


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_stepping_on_after_a_truncation_continues_the_episode(env_id):
    limit, extra = 3, 3
    short = gym.make(env_id, max_episode_steps=limit)
    long = gym.make(env_id, max_episode_steps=limit + extra)
    try:
        short.action_space.seed(0)
        actions = [short.action_space.sample() for _ in range(limit + extra)]
        short.reset(seed=0)
        long.reset(seed=0)
        past, within = _steps(short, actions), _steps(long, actions)
        assert [s[3] for s in past] == [False] * (limit - 1) + [True] * (extra + 1)
        assert not any(s[2] for s in past)
        keys = past[0][4]
        for (obs, reward, _, _, info_keys), (obs_l, reward_l, *_) in zip(past, within,
                                                                          strict=True):
            assert obs in short.observation_space and info_keys == keys
            # the same episode as under a longer limit, bit for bit
            assert np.array_equal(obs, obs_l) and reward == reward_l
        short.reset(seed=0)  # a reset starts a fresh, untruncated episode
        assert not _steps(short, actions[:1])[0][3]
    finally:
        short.close()
        long.close()
