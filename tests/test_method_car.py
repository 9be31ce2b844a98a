"""The methods on the shipped car demonstrations: scored references and driven laps."""

import warnings

import gymnasium as gym
import numpy as np
import pytest

import lopal
import lopal_envs
from lopal_envs.rollout import rollout, twist_controller

ENV_ID = "lopal/CarTrack-v0"
# The car's velocity controller follows a sideways command only through steering, so it
# wants a softer attraction than the 1 kHz arm of Table I (47/s makes it weave and slow).
CAR_GAIN = 10.0


@pytest.fixture(scope="module")
def demos():
    return lopal_envs.default_demos(ENV_ID)


@pytest.fixture(scope="module")
def env():
    env = gym.make(ENV_ID, action_mode="velocity")
    yield env
    env.close()


@pytest.fixture(scope="module")
def models(demos):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # LowPerformanceWarning on one bad demo is fine
        return {(n, m): lopal.fit(demos[:n], m)
                for n in (2, 15) for m in ("gmr", "lp-gmr", "lp-gmr+i")}


def off_road_fraction(env, model):
    return float(env.unwrapped.pose_penalties(model.reference().poses).mean())


def test_shipped_demos_are_imperfect(demos):
    assert len(demos) == 15
    assert all(d.penalties.sum() > 0 for d in demos)


@pytest.mark.parametrize("n_demos", [2, 15])
def test_lp_references_leave_the_road_less_than_gmr(env, models, n_demos):
    gmr = off_road_fraction(env, models[(n_demos, "gmr")])
    for method in ("lp-gmr", "lp-gmr+i"):
        assert off_road_fraction(env, models[(n_demos, method)]) < 0.7 * gmr


def test_lp_gmr_i_on_all_demos_stays_on_the_road(env, models):
    assert off_road_fraction(env, models[(15, "lp-gmr+i")]) < 0.005


def test_driven_lap_lp_gmr_i_beats_gmr(env, models):
    laps = {}
    for method in ("gmr", "lp-gmr+i"):
        policy = models[(15, method)].policy(k_ds_translation=CAR_GAIN)
        laps[method] = rollout(env, twist_controller(env, policy), seed=0)
        assert laps[method].terminated  # the lap was completed
    assert laps["gmr"].penalties.mean() > 0.01
    assert laps["lp-gmr+i"].penalties.mean() < 0.3 * laps["gmr"].penalties.mean()
    # Close to the demonstrated lap time (the reference takes the mean demo duration).
    assert len(laps["lp-gmr+i"]) < 1.6 * np.mean([len(d) for d in lopal_envs.default_demos(
        ENV_ID)])
