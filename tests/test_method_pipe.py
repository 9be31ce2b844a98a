"""The methods on the shipped pipe demonstrations (6-D poses): scored and driven."""

import warnings

import gymnasium as gym
import pytest

import lopal
import lopal_envs
from lopal_envs.rollout import rollout, twist_controller

ENV_ID = "lopal/PipeTrace-v0"


@pytest.fixture(scope="module")
def env():
    env = gym.make(ENV_ID)
    yield env
    env.close()


@pytest.fixture(scope="module")
def models():
    demos = lopal_envs.default_demos(ENV_ID)[:4]  # one participant set of the paper
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return {m: lopal.fit(demos, m) for m in ("gmr", "lp-gmr+i")}


def test_lp_gmr_i_keeps_contact_where_gmr_loses_it(env, models):
    scores = {m: env.unwrapped.pose_penalties(model.reference().poses).mean()
              for m, model in models.items()}
    assert scores["gmr"] > 0.1
    assert scores["lp-gmr+i"] < 0.3 * scores["gmr"]


def test_driven_lp_gmr_i_traces_the_whole_pipe(env, models):
    laps = {m: rollout(env, twist_controller(env, model.policy()), seed=0)
            for m, model in models.items()}
    assert laps["lp-gmr+i"].terminated  # reached the pipe's end (the reference's end kept)
    assert laps["lp-gmr+i"].penalties.mean() < 0.3 * laps["gmr"].penalties.mean()
