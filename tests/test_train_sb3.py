"""scripts/train_sb3.py: the shipped rl-zoo style hyperparameter files and the lap metric."""

import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import lopal_envs  # noqa: F401

pytest.importorskip("stable_baselines3")
pytest.importorskip("yaml")

SCRIPTS = Path(__file__).parents[1] / "scripts"
RECTANGLE = np.array([[0.0, 0.0], [200.0, 0.0], [200.0, 60.0], [0.0, 60.0]])


@pytest.fixture(scope="module")
def train_sb3(script):
    return script("train_sb3")


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_shipped_hyperparameters_build_the_stock_model(train_sb3, algo):
    path = SCRIPTS / "hyperparams" / f"{algo}.yml"
    import yaml

    table = yaml.safe_load(path.read_text())
    assert table, path
    for env_id, hyper in table.items():
        assert env_id in gym.registry, env_id
        model, venv, env_kwargs = train_sb3.build(algo, env_id, hyper, {}, seed=0)
        assert type(model).__name__ == algo.upper()
        assert venv.num_envs == hyper.get("n_envs", 1)
        for key in ("gamma", "batch_size", "n_steps", "learning_starts", "buffer_size"):
            if key in hyper:
                assert getattr(model, key) == hyper[key]
        if isinstance(hyper.get("learning_rate"), str):  # lin_<x>: linear from x to 0
            start = float(hyper["learning_rate"][4:])
            assert model.lr_schedule(1.0) == pytest.approx(start)
            assert model.lr_schedule(0.25) == pytest.approx(0.25 * start)
        venv.close()


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_the_default_env_has_shipped_hyperparameters(train_sb3, algo):
    import yaml

    table = yaml.safe_load((SCRIPTS / "hyperparams" / f"{algo}.yml").read_text())
    car_ids = [i for i in lopal_envs.ENV_IDS if i.startswith("lopal/CarTrack")
               and i != "lopal/CarTrackPixels-v0"]  # (pixels would need a CnnPolicy)
    assert set(car_ids) <= set(table) and train_sb3.DEFAULT_ENV in table


def test_lap_stats_measure_the_off_road_share_of_the_path(train_sb3):
    env = train_sb3.LapStats(gym.make("lopal/CarTrack-v0", track=RECTANGLE,
                                      start_offset_noise=0.0, start_heading_noise=0.0,
                                      max_episode_steps=200))
    # along the bottom straight 4 m left of the centerline, then steer right off it
    env.reset(seed=0, options={"pose": (20.0, 4.0, 0.0), "speed": 10.0})
    poses, penalties = [], []
    for k in range(200):
        steer = 0.0 if k < 60 else 0.25
        _, _, terminated, truncated, info = env.step(
            np.array([steer, 0.3, 0.0], dtype=np.float32))
        poses.append(info["pose"])
        penalties.append(info["penalty"])
        if terminated or truncated:
            break
    assert truncated and 0 < sum(penalties) < len(penalties)
    path = np.linalg.norm(np.diff(np.vstack([[20.0, 4.0], poses]), axis=0), axis=1)
    expected = path[np.array(penalties) > 0].sum() / path.sum()
    assert info["lap"]["off_road_path_fraction"] == pytest.approx(expected, rel=1e-9)
    assert info["lap"]["completed"] is False and not train_sb3.good_lap(info["lap"])
    assert info["lap"]["penalised_steps"] == sum(penalties)
    assert info["lap"]["progress"] == info["progress"] > 0
    assert math.isclose(info["lap"]["lap_time"], 200 * 0.02)
    assert train_sb3.good_lap({"completed": True, "off_road_path_fraction": 0.05})
    assert not train_sb3.good_lap({"completed": True, "off_road_path_fraction": 0.051})
