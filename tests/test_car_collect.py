"""lopal-collect: scripted recording, file handling, keyboard mapping and recorder."""

import gymnasium as gym
import numpy as np
import pytest

from lopal import load_demos
from lopal_envs.cli import collect


def test_scripted_collection_writes_seeded_demos(tmp_path):
    out = tmp_path / "demos"
    assert collect.main(["--out", str(out), "-n", "2", "--driver", "tired", "--seed", "4",
                         "--max-steps", "120"]) == 0
    demos = load_demos(out)
    assert [p.name for p in sorted(out.glob("*.npz"))] == ["demo_000.npz", "demo_001.npz"]
    assert [d.meta["seed"] for d in demos] == [4, 5]
    assert all(d.meta["demonstrator"] == "tired" and len(d) == 120 and d.truncated
               for d in demos)
    assert not np.array_equal(demos[0].actions, demos[1].actions)
    # the same command again refuses to overwrite ...
    with pytest.raises(SystemExit) as exc:
        collect.main(["--out", str(out), "-n", "1", "--max-steps", "50"])
    assert exc.value.code == 2
    # ... unless asked to; "mixed" starts with the first profile
    collect.main(["--out", str(out), "-n", "1", "--max-steps", "50", "--overwrite"])
    assert load_demos(out / "demo_000.npz")[0].meta["demonstrator"] == "average"


@pytest.mark.parametrize("argv", [["-n", "0"], ["--max-steps", "0"], ["--track-width", "-2"],
                                  ["--driver", "racer"]])
def test_bad_options_exit_with_usage_error(tmp_path, argv):
    with pytest.raises(SystemExit) as exc:
        collect.main(["--out", str(tmp_path), *argv])
    assert exc.value.code == 2


def test_help_documents_every_option(capsys):
    with pytest.raises(SystemExit) as exc:
        collect.main(["--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    for option in ("--out", "--num-demos", "--driver", "--seed", "--track", "--track-width",
                   "--max-steps", "--prefix", "--overwrite", "--keyboard", "--zoom"):
        assert option in text


def test_keyboard_mapping_gives_valid_keyboard_actions():
    import pygame

    env = gym.make("lopal/CarTrack-v0")
    mapping = collect.keyboard_keys_to_action()
    for action in mapping.values():
        assert action in env.action_space
    assert np.array_equal(mapping[(pygame.K_LEFT,)], [-1, 0, 0])
    assert np.array_equal(mapping[(pygame.K_RIGHT, pygame.K_UP)], [1, 1, 0])
    assert np.allclose(mapping[(ord("s"),)], [0, 0, 0.8])
    assert len(mapping) == 2 * 8


def test_keyboard_recorder_builds_demonstrations_like_play_calls_it():
    env = gym.make("lopal/CarTrack-v0", max_episode_steps=30)
    saved = []
    recorder = collect.KeyboardRecorder(saved.append, n_demos=2, dt=env.unwrapped.dt,
                                        meta={"demonstrator": "keyboard"})
    action = np.array([0.0, 1.0, 0.0], dtype=np.float32)
    with pytest.raises(collect._Finished):
        for _ in range(2):
            obs = env.reset(seed=0)  # play() passes reset's (obs, info) as the first obs_t
            done = False
            while not done:
                prev = obs
                obs, reward, terminated, truncated, info = env.step(action)
                done = terminated or truncated
                recorder(prev, obs, action, reward, terminated, truncated, info)
    assert len(saved) == 2 and recorder.count == 2
    demo = saved[0]
    assert len(demo) == 30 and demo.observations.shape == (31, 16) and demo.truncated
    assert np.array_equal(demo.observations[0], env.reset(seed=0)[0])
    assert demo.meta == {"demonstrator": "keyboard"} and demo.env_id == "lopal/CarTrack-v0"
