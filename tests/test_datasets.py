"""Minari export of demonstration folders (lopal_envs.datasets, lopal-export-minari)."""

import importlib.util
import json
import os
import shutil
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import lopal
import lopal_envs
from lopal import Demonstration, DemonstrationError

minari = pytest.importorskip("minari")
pytest.importorskip("h5py")

from lopal_envs.car.demonstrator import record_demo  # noqa: E402
from lopal_envs.datasets import (  # noqa: E402
    DatasetExportError,
    episode_env_kwargs,
    export_minari,
    make_episode_env,
)

CAR, PIPE = "lopal/CarTrack-v0", "lopal/PipeTrace-v0"


@pytest.fixture
def root(tmp_path, monkeypatch):
    folder = tmp_path / "minari"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(folder))
    return folder


def test_shipped_car_demos_round_trip(root):
    demos = lopal_envs.default_demos(CAR)
    export_minari(lopal_envs.default_demos_dir(CAR), "lopal/car-default-v0")
    dataset = minari.load_dataset("lopal/car-default-v0")
    assert dataset.total_episodes == 15 and dataset.total_steps == sum(map(len, demos))
    env = dataset.recover_environment()
    assert env.spec.id == CAR and env.unwrapped.track_spec == 7
    assert dataset.observation_space == env.observation_space
    for i, (episode, demo) in enumerate(zip(dataset.iterate_episodes(), demos, strict=True)):
        assert episode.observations.dtype == np.float32 == episode.actions.dtype
        # the env's float32 observations were stored as float64 in the .npz: exact
        np.testing.assert_array_equal(episode.observations, demo.observations)
        np.testing.assert_array_equal(episode.actions, demo.actions)
        np.testing.assert_array_equal(episode.rewards, demo.rewards)
        assert episode.terminations[-1] and not episode.terminations[:-1].any()
        assert not episode.truncations.any()
        np.testing.assert_array_equal(episode.infos["pose"][1:], demo.poses)
        np.testing.assert_array_equal(episode.infos["penalty"][1:], demo.penalties)
        assert np.isnan(episode.infos["penalty"][0])
        assert episode_env_kwargs(dataset, i) == {}
    (meta,) = dataset.storage.get_episode_metadata([4])
    assert json.loads(meta["lopal_meta"]) == demos[4].meta and meta["source"] == "demo_004.npz"
    assert meta["seed"] == demos[4].meta["seed"] and meta["dt"] == pytest.approx(0.02)
    env.close()


def test_pipe_demos_keep_each_episodes_user(root):
    folder = lopal_envs.default_demos_dir(PIPE)
    files = sorted(folder.glob("*.npz"))[:3]
    export_minari(files, "lopal/pipe-three-v0")
    dataset = minari.load_dataset("lopal/pipe-three-v0")
    assert dataset.env_spec.kwargs == {"pipe": 0}  # what all episodes share
    users = [episode_env_kwargs(dataset, i)["user"] for i in range(3)]
    assert users == [Demonstration.load(f).meta["participant"] for f in files]
    env = make_episode_env(dataset, 1)
    try:
        assert env.unwrapped.user is not None and env.observation_space == dataset.observation_space
        # the informative (realised) actions, float32 as the action space
        actions = dataset[1].actions
        assert actions.dtype == np.float32 and np.all(actions[:, 6] == 1.0)
        assert np.abs(actions[:, :3]).max() > 0.05
    finally:
        env.close()


def test_a_custom_centerline_is_refused_and_nothing_is_written(root, tmp_path):
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    oval = np.stack([60 * np.cos(t), 35 * np.sin(t)], axis=1)
    env = gym.make(CAR, track=oval, max_episode_steps=30)
    record_demo(env, "average", 0).save(tmp_path / "lap.npz")
    with pytest.raises(DatasetExportError, match="custom track"):
        export_minari(tmp_path / "lap.npz", "lopal/custom-v0")
    assert not (root / "lopal" / "custom-v0").exists()


def test_episodes_of_two_tracks_are_refused(root, tmp_path):
    for track in (7, 3):
        env = gym.make(CAR, track=track, max_episode_steps=30)
        record_demo(env, "average", track).save(tmp_path / f"lap_{track}.npz")
    with pytest.raises(DatasetExportError, match="other observation / action spaces"):
        export_minari(tmp_path, "lopal/two-tracks-v0")
    assert not (root / "lopal" / "two-tracks-v0").exists()
    # one of them alone is fine, and the kwarg override applies to every episode
    export_minari(tmp_path / "lap_3.npz", "lopal/track-3-v0")
    assert minari.load_dataset("lopal/track-3-v0").env_spec.kwargs == {"track": 3}


def test_a_demonstration_without_actions_names_file_and_field(root, tmp_path):
    Demonstration(poses=np.zeros((5, 2)), penalties=np.zeros(5), env_id=CAR).save(
        tmp_path / "bare.npz")
    with pytest.raises(DemonstrationError, match="bare.npz: field 'observations'"):
        export_minari(tmp_path, "lopal/bare-v0")


def test_cli_writes_a_dataset_a_fresh_process_reads(tmp_path):
    root = tmp_path / "datasets"
    demos = tmp_path / "laps"
    demos.mkdir()
    for name in ("demo_000.npz", "demo_001.npz"):
        shutil.copy(lopal_envs.default_demos_dir(CAR) / name, demos / name)
    done = subprocess.run([sys.executable, "-m", "lopal_envs.cli.export_minari", str(demos),
                           "lopal/laps-v0", "--root", str(root)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "2 episodes" in done.stdout and done.stderr == ""
    code = ("import minari; d = minari.load_dataset('lopal/laps-v0'); "
            "e = d.recover_environment(); print(d.total_episodes, e.spec.id)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, env={**os.environ, "MINARI_DATASETS_PATH": str(root)})
    assert out.stdout.split() == ["2", CAR], out.stderr


def test_cli_errors_are_one_line_and_leave_nothing(tmp_path, capsys):
    from lopal_envs.cli.export_minari import main

    root = tmp_path / "datasets"
    demos = tmp_path / "laps"
    demos.mkdir()
    shutil.copy(lopal_envs.default_demos_dir(CAR) / "demo_000.npz", demos / "demo_000.npz")
    args = [str(demos), "lopal/laps-v0", "--root", str(root)]
    assert main(args) == 0
    capsys.readouterr()
    assert main(args) == 1  # exists
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("lopal-export-minari: error:")
    assert "--overwrite" in err
    assert main([*args, "--overwrite"]) == 0
    capsys.readouterr()
    with pytest.raises(SystemExit) as caught:  # not a track: refused before the export
        main([str(demos), "lopal/other-v0", "--root", str(root), "--env-kwargs",
              '{"track": [[0, 0]]}'])
    assert caught.value.code == 2
    assert "--env-kwargs" in capsys.readouterr().err
    assert not (root / "lopal" / "other-v0").exists()
    for bad in ([str(demos), "lopal/other-v0", "--env-kwargs", "{track: 3}"],
                ["lopal/other-v0"],  # neither a folder nor --shipped
                [str(tmp_path / "missing"), "lopal/other-v0"],
                ["lopal/other-v0", "--shipped", "lopal/Nope-v0"]):
        with pytest.raises(SystemExit) as caught:
            main([*bad, "--root", str(root)])
        assert caught.value.code == 2
        assert "error:" in capsys.readouterr().err
    assert not (root / "lopal" / "other-v0").exists()


# ------------------------------------------------------------------ imperfection families

def _family_arrays(dataset) -> list:
    return [(e.observations, e.actions, e.rewards, e.infos["penalty"], e.infos["quality"])
            for e in dataset.iterate_episodes()]


def test_a_family_set_round_trips_as_poses_and_their_velocities(root):
    from lopal_envs.experiments.imperfection.families import (
        FAMILIES,
        export_family_minari,
        family_env,
        generate,
    )

    env = family_env("car-skill")
    demos = generate("car-skill", 3, 3, env)
    export_family_minari("car-skill", 3, "lopal/car-skill-s3-v0", 3)
    dataset = minari.load_dataset("lopal/car-skill-s3-v0")
    assert dataset.total_episodes == 3
    assert dataset.total_steps == sum(len(d) - 1 for d in demos)
    for episode, demo in zip(dataset.iterate_episodes(), demos, strict=True):
        np.testing.assert_array_equal(episode.observations, demo.poses)
        np.testing.assert_allclose(episode.actions, np.diff(demo.poses, axis=0) / demo.dt)
        np.testing.assert_array_equal(episode.rewards, -demo.penalties[1:])
        np.testing.assert_array_equal(episode.infos["penalty"], demo.penalties)
        np.testing.assert_array_equal(episode.infos["quality"], env.pose_quality(demo.poses))
        assert episode.truncations[-1] and not episode.terminations.any()
    env.close()
    meta = dataset.storage.metadata
    assert meta["lopal_tiers"] == [d.meta["tier"] for d in demos]
    assert meta["lopal_family"] == "car-skill" and meta["lopal_seed"] == 3
    assert meta["lopal_env_id"] == CAR and meta["lopal_env_kwargs"] == FAMILIES[
        "car-skill"].env_kwargs
    assert meta["lopal_generator"]["demos"] == [json.loads(json.dumps(d.meta["spec"]))
                                                for d in demos]
    assert meta["lopal_version"] == lopal.__version__
    assert "never driven" in meta["description"]
    tiers = [m["tier"] for m in dataset.storage.get_episode_metadata(range(3))]
    assert tiers == meta["lopal_tiers"]
    with pytest.raises(ValueError, match="env_spec is None"):
        dataset.recover_environment()  # no env collected the data
    held_out = dataset.recover_environment(eval_env=True)
    assert held_out.spec.kwargs == FAMILIES["car-skill"].env_kwargs
    held_out.close()
    # deterministic for a seed: the same arrays under another id
    export_family_minari("car-skill", 3, "lopal/car-skill-s3-again-v0", 3)
    again = minari.load_dataset("lopal/car-skill-s3-again-v0")
    for a, b in zip(_family_arrays(dataset), _family_arrays(again), strict=True):
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x, y)


def test_family_cli_refuses_in_one_line_and_writes_nothing(tmp_path, capsys, monkeypatch):
    from lopal_envs.cli.families import main

    root, out = tmp_path / "datasets", tmp_path / "demos"
    args = ["car-one-side", "--n-demos", "2", "--minari", "lopal/one-side-v0", "--root",
            str(root)]
    assert main(args) == 0
    assert "2 episodes" in capsys.readouterr().out
    assert main([*args, "--out", str(out)]) == 1  # exists: --out is left untouched
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "exists" in err and "--overwrite" in err
    assert not out.exists()
    assert main([*args, "--overwrite"]) == 0
    capsys.readouterr()
    for bad, message in ((["car-nope", "--minari", "lopal/x-v0"], "invalid choice: 'car-nope'"),
                         (["car-one-side", "--minari", "lopal/x"], "expected (namespace/)"),
                         (["car-one-side"], "give --out DIR, --minari DATASET_ID")):
        with pytest.raises(SystemExit) as caught:
            main([*bad, "--root", str(root)])
        err = capsys.readouterr().err
        assert caught.value.code == 2 and err.count("\n") == 1 and message in err, err
    real_find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "minari" else real_find_spec(name, *a))
    with pytest.raises(SystemExit) as caught:
        main(["car-one-side", "--minari", "lopal/y-v0", "--root", str(root)])
    err = capsys.readouterr().err
    assert caught.value.code == 2 and "--minari needs minari" in err and err.count("\n") == 1
    assert sorted(p.name for p in (root / "lopal").iterdir() if p.is_dir()) == ["one-side-v0"]


def test_export_minari_points_pose_only_family_demos_to_the_family_export(root, tmp_path):
    from lopal_envs.experiments.imperfection.families import generate

    lopal.save_demos(generate("car-one-side", 1, 1), tmp_path)
    with pytest.raises(DemonstrationError, match="--seed 1 --minari ID"):
        export_minari(tmp_path, "lopal/pose-only-v0")
