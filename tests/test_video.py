"""Videos of episodes: closed-loop recordings, replays, the writer, the painters."""

import imageio.v2 as imageio
import numpy as np
import pytest

import lopal
import lopal_envs
from lopal import Demonstration, Reference
from lopal.ds import DSPolicy
from lopal_envs.rollout import rollout, twist_controller
from lopal_envs.video import (
    VideoWriter,
    episode_painter,
    frame_stride,
    record_policy_video,
    replay_video,
)

CAR, PIPE = "lopal/CarTrack-v0", "lopal/PipeTrace-v0"


def _frames(path):
    reader = imageio.get_reader(path)
    try:
        return [np.asarray(f) for f in reader]
    finally:
        reader.close()


def _colour(frames, colour, tol=40):
    return max(int((np.abs(f.astype(int) - colour).max(axis=-1) < tol).sum()) for f in frames)


def _head(demo, n):
    """The first n steps of a demonstration."""
    return Demonstration(
        poses=demo.poses[:n], penalties=demo.penalties[:n], actions=demo.actions[:n],
        observations=demo.observations[:n + 1], rewards=demo.rewards[:n],
        terminated=False, truncated=True, dt=demo.dt, env_id=demo.env_id, meta=demo.meta)


def _reference_of(demo):
    poses = demo.poses
    return Reference(phase=np.linspace(0, 1, len(poses)), poses=poses,
                     performance=np.ones(len(poses)),
                     twist=np.gradient(poses, demo.dt, axis=0))


def test_frame_stride_plays_at_the_asked_speed():
    assert frame_stride(0.02, 25) == 2  # the car, real time
    assert frame_stride(0.01, 25, speed=4) == 16  # the pipe, 4x
    assert frame_stride(0.02, 100) == 1  # never below one step
    with pytest.raises(ValueError, match="speed"):
        frame_stride(0.02, 25, speed=0)


@pytest.mark.parametrize("env_id", [CAR, PIPE])
def test_recording_leaves_the_episode_unchanged_and_draws_reference_and_path(env_id,
                                                                             tmp_path):
    import gymnasium as gym

    demo = lopal_envs.default_demos(env_id)[0]
    reference = _reference_of(demo)
    kwargs = {"action_mode": "velocity"} if env_id == CAR else {}
    env = gym.make(env_id, **kwargs)
    steps = 150 if env_id == CAR else 40
    policy = DSPolicy(reference, **getattr(env.unwrapped, "ds_policy_defaults", {}))
    plain = rollout(env, twist_controller(env, policy), seed=5, max_steps=steps)
    seen = []
    filmed = record_policy_video(env, policy, tmp_path / "ep.mp4", reference=reference,
                                 seed=5, max_steps=steps, title="a DS", fps=25, speed=1,
                                 on_step=lambda *a: seen.append(a[-1]["penalty"]))
    for name in ("poses", "penalties", "actions", "observations", "rewards"):
        assert np.array_equal(getattr(plain, name), getattr(filmed, name)), name
    assert len(seen) == steps  # the caller's on_step still runs
    frames = _frames(tmp_path / "ep.mp4")
    stride = frame_stride(env.unwrapped.dt, 25)
    assert len(frames) == 1 + steps // stride + (steps % stride > 0)
    assert frames[0].shape == ((480, 480, 3) if env_id == CAR else (288, 384, 3))
    assert _colour(frames[-1:], (250, 215, 40)) > 30  # the reference (yellow)
    assert _colour(frames[-1:], (40, 200, 255)) > 15  # the driven path (blue)
    assert not np.array_equal(frames[0], frames[-1])  # the scene moved
    env.close()


def test_penalised_stretches_are_red_in_the_frames():
    import gymnasium as gym

    env = gym.make(CAR)
    env.reset(seed=0)
    painter = episode_painter(env)
    painter.add((0.0, 0.0), 0.0)
    frame_clean = painter.frame((0.0, 0.0, 0.0))
    for x in range(1, 30):
        painter.add((float(x), 0.0), 1.0 if x > 10 else 0.0)
    frame = painter.frame((29.0, 0.0, 0.0))
    red = (220, 30, 30)
    assert _colour([frame], red, tol=20) > _colour([frame_clean], red, tol=20) + 20
    env.close()


def test_the_video_writer_is_atomic(tmp_path):
    path = tmp_path / "v.mp4"
    path.write_bytes(b"old")
    with pytest.raises(RuntimeError), VideoWriter(path, fps=10) as writer:
        writer.append(np.zeros((32, 32, 3), np.uint8))
        raise RuntimeError("killed half-way")
    assert path.read_bytes() == b"old" and sorted(tmp_path.iterdir()) == [path]
    writer = VideoWriter(path, fps=10)
    with pytest.raises(ValueError, match="no frames"):
        writer.close()
    assert path.read_bytes() == b"old" and sorted(tmp_path.iterdir()) == [path]
    with pytest.raises(ValueError, match=".mp4"):
        VideoWriter(tmp_path / "v.avi")


def test_only_the_lopal_envs_have_painters():
    import gymnasium as gym

    with pytest.raises(ValueError, match="CarTrack"):
        episode_painter(gym.make("CartPole-v1"))


def test_replaying_a_car_lap_recorded_as_poses_only(tmp_path):
    demo = _head(lopal_envs.default_demos(CAR)[0], 400)
    bare = Demonstration(poses=demo.poses, penalties=demo.penalties, dt=demo.dt,
                         env_id=CAR, meta={"track": 7})  # a person's own recording
    frames = replay_video([demo, bare], tmp_path / "r.mp4", titles=["a", "b"],
                          still=tmp_path / "r.png")
    assert frames == 2 * 200 and len(_frames(tmp_path / "r.mp4")) == 400
    still = imageio.imread(tmp_path / "r.png")
    assert still.shape == (480, 480, 3)


def test_replaying_pipe_demonstrations_puts_the_robot_where_it_was(tmp_path):
    import gymnasium as gym

    demo = lopal_envs.default_demos(PIPE)[0]
    start, late = _head(demo, 8), Demonstration(
        poses=demo.poses[600:608], penalties=demo.penalties[600:608],
        observations=demo.observations[600:609], dt=demo.dt, env_id=PIPE, meta=demo.meta)
    frames = {}
    for name, d in (("start", start), ("late", late)):
        assert replay_video([d], tmp_path / f"{name}.mp4", fps=25) == 2
        frames[name] = _frames(tmp_path / f"{name}.mp4")[-1]
    assert np.abs(frames["start"].astype(int) - frames["late"]).mean() > 1.0
    # without observations the joints come from inverse kinematics of the poses: the
    # frame matches the one drawn from the recorded joints
    bare = Demonstration(poses=late.poses, penalties=late.penalties, dt=late.dt,
                         env_id=PIPE, meta=late.meta)
    replay_video([bare], tmp_path / "ik.mp4", fps=25)
    ik = _frames(tmp_path / "ik.mp4")[-1]
    assert np.abs(ik.astype(int) - frames["late"]).mean() < 0.3 * np.abs(
        frames["start"].astype(int) - frames["late"]).mean()
    with pytest.raises(ValueError, match="several envs"):
        replay_video([start, _head(lopal_envs.default_demos(CAR)[0], 5)], tmp_path / "x.mp4")
    with pytest.raises(ValueError, match="cannot replay"):
        replay_video([Demonstration(poses=np.zeros((3, 2)), penalties=np.zeros(3),
                                    env_id="CartPole-v1")], tmp_path / "y.mp4")
    assert not (tmp_path / "x.mp4").exists() and not (tmp_path / "y.mp4").exists()
    gym.make(PIPE).close()


def test_lopal_fit_models_record_through_their_policy(tmp_path):
    """The evaluator's path: a fitted model's reference and policy."""
    import gymnasium as gym

    model = lopal.fit(lopal_envs.default_demos(CAR)[:1], "gmr")
    env = gym.make(CAR, action_mode="velocity")
    policy = model.policy(**env.unwrapped.ds_policy_defaults)
    episode = record_policy_video(env, policy, tmp_path / "gmr.mp4",
                                  reference=model.reference(300), seed=0, max_steps=60,
                                  fps=10, speed=2)
    assert len(episode) == 60 and len(_frames(tmp_path / "gmr.mp4")) == 1 + 60 // 10
