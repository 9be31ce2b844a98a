"""Gymnasium's own tools on every registered id, headless: check_env and RecordVideo."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import lopal_envs


@pytest.fixture
def headless(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)


@pytest.mark.parametrize("env_id", lopal_envs.ENV_IDS)
def test_check_env_passes_headless_with_default_arguments(env_id, headless):
    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)  # builds every advertised render mode
    env.close()


def test_the_pipe_advertises_human_only_where_a_window_can_open(monkeypatch):
    from lopal_envs.pipe.env import PipeTraceEnv

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    headless = gym.make("lopal/PipeTrace-v0").unwrapped
    assert headless.metadata["render_modes"] == ["rgb_array"]
    with pytest.raises(RuntimeError, match="needs a display"):  # still says what is missing
        gym.make("lopal/PipeTrace-v0", render_mode="human")
    monkeypatch.setenv("DISPLAY", ":0")  # (no window is opened below)
    shown = gym.make("lopal/PipeTrace-v0", render_mode="rgb_array").unwrapped
    assert set(shown.metadata["render_modes"]) == {"human", "rgb_array"}
    assert set(PipeTraceEnv.metadata["render_modes"]) == {"human", "rgb_array"}
    headless.close()
    shown.close()


@pytest.mark.parametrize("env_id", lopal_envs.ENV_IDS)
def test_record_video_writes_the_rendered_frames(env_id, tmp_path, headless):
    pytest.importorskip("moviepy")
    imageio = pytest.importorskip("imageio.v2")
    from gymnasium.wrappers import RecordVideo

    steps = 12
    folder = tmp_path / "videos"  # (RecordVideo warns about an existing folder)
    env = RecordVideo(gym.make(env_id, render_mode="rgb_array"), str(folder),
                      episode_trigger=lambda episode: True, video_length=steps + 1,
                      disable_logger=True)
    env.reset(seed=0)
    action = np.zeros(env.action_space.shape, dtype=env.action_space.dtype)
    for _ in range(steps):
        env.step(action)
    env.close()
    videos = sorted(folder.glob("*.mp4"))
    assert len(videos) == 1, videos
    # the first frame of the video is the env's first frame (up to the codec's loss)
    reference = gym.make(env_id, render_mode="rgb_array")
    reference.reset(seed=0)
    expected = reference.render()
    reference.close()
    reader = imageio.get_reader(videos[0])
    first = reader.get_data(0)
    frames = reader.count_frames()
    reader.close()
    assert steps <= frames <= steps + 1  # (moviepy's writer may drop the last frame)
    assert first.shape == expected.shape and first.std() > 10.0  # not a blank frame
    assert np.abs(first.astype(float) - expected).mean() < 6.0
