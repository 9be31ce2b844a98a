"""Rendering of lopal/CarTrack-v0 (pygame, headless) and the lazy pygame import."""

import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import DependencyNotInstalled

import lopal_envs  # noqa: F401
from lopal_envs.car.env import CarTrackEnv
from lopal_envs.car.render import PENALTY


def red_pixels(frame):
    return int(np.sum(np.all(frame == np.array(PENALTY, dtype=np.uint8), axis=-1)))


def test_rgb_array_frames_show_the_car_and_mark_penalties_in_red():
    env = CarTrackEnv(render_mode="rgb_array", action_mode="velocity",
                      start_offset_noise=0.0, start_heading_noise=0.0)
    env.reset(seed=0)
    first = env.render()
    assert first.shape == (600, 600, 3) and first.dtype == np.uint8
    assert red_pixels(first) == 0
    # drive straight out to the side of the road until penalised for a while
    normal = np.array([-np.sin(env.track.heading[0]), np.cos(env.track.heading[0])])
    tangent = np.array([np.cos(env.track.heading[0]), np.sin(env.track.heading[0])])
    penalised = 0
    for _ in range(400):
        _, _, terminated, _, info = env.step(env.twist_to_action(6 * normal + 3 * tangent))
        penalised += info["penalty"]
        if penalised >= 80 or terminated:
            break
    assert penalised >= 80  # long enough a trail not to hide under the car
    frame = env.render()
    assert red_pixels(frame) > 20
    assert np.any(frame != first)
    # a new episode forgets the old penalty marks
    env.reset(seed=0)
    assert red_pixels(env.render()) == 0
    env.close()
    env.close()  # closing twice is allowed


def test_human_mode_renders_into_a_window_and_returns_none():
    env = gym.make("lopal/CarTrack-v0", render_mode="human")
    env.reset(seed=0)
    env.step(np.array([0.0, 1.0, 0.0], dtype=np.float32))
    assert env.render() is None
    env.close()


def test_render_without_pygame_raises_dependency_not_installed(monkeypatch):
    monkeypatch.setitem(sys.modules, "pygame", None)  # makes `import pygame` fail
    env = CarTrackEnv(render_mode="rgb_array")
    env.reset(seed=0)  # the env itself works without pygame
    env.step(np.zeros(3, dtype=np.float32))
    with pytest.raises(DependencyNotInstalled, match=r"lopal\[teleop\]"):
        env.render()


def test_metadata():
    assert CarTrackEnv.metadata["render_fps"] == 50
    assert set(CarTrackEnv.metadata["render_modes"]) == {"human", "rgb_array"}


def test_the_video_frame_layout_holds_the_same_pixels():
    import pygame

    from lopal_envs.car.render import surface_to_array

    surface = pygame.Surface((5, 3))
    surface.fill((10, 20, 30))
    surface.set_at((4, 2), (250, 0, 7))
    rgb, rgbx = surface_to_array(surface), surface_to_array(surface, rgbx=True)
    assert rgb.shape == (3, 5, 3) and rgbx.shape == (3, 5, 4)
    assert np.array_equal(rgbx[..., :3], rgb)
    assert tuple(rgb[2, 4]) == (250, 0, 7) and tuple(rgb[0, 0]) == (10, 20, 30)
