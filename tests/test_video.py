"""Videos of episodes: closed-loop recordings, replays, the writer, the painters."""

import imageio.v2 as imageio
import numpy as np
import pytest

import lopal
import lopal_envs
from lopal import Demonstration, Reference
from lopal.ds import DSPolicy
from lopal_envs.pipe.bullet import project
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
    """Most pixels of one frame (RGB, or RGBX as the painters draw) near ``colour``."""
    return max(int((np.abs(f[..., :3].astype(int) - colour).max(axis=-1) < tol).sum())
               for f in frames)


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
    frame_clean = painter.frame(state=((0.0, 0.0, 0.0), 0.0))
    for x in range(1, 30):
        painter.add((float(x), 0.0), 1.0 if x > 10 else 0.0)
    frame = painter.frame(state=((29.0, 0.0, 0.0), 0.0))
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
    for shape in (None, (8, 8, 3)):  # ffmpeg started ahead or not
        writer = VideoWriter(path, fps=10, shape=shape)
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
    demo = _head(lopal_envs.default_demos(CAR)[0], 100)
    bare = Demonstration(poses=demo.poses, penalties=demo.penalties, dt=demo.dt,
                         env_id=CAR, meta={"track": 7})  # a person's own recording
    frames = replay_video([demo, bare], tmp_path / "r.mp4", titles=["a", "b"],
                          still=tmp_path / "r.png")
    assert frames == 2 * 50 and len(_frames(tmp_path / "r.mp4")) == 100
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


def test_rgbx_frames_encode_as_their_rgb_and_bad_frames_are_named(tmp_path):
    rgb = np.zeros((64, 48, 3), np.uint8)
    rgb[:, :24] = (200, 40, 40)
    rgb[:, 24:] = (30, 160, 220)
    rgbx = np.concatenate([rgb, np.full((64, 48, 1), 7, np.uint8)], axis=2)  # padding
    decoded = {}
    for name, frame in (("rgb", rgb), ("rgbx", rgbx)):
        with VideoWriter(tmp_path / f"{name}.mp4", fps=10, shape=frame.shape) as writer:
            for _ in range(3):
                writer.append(frame)
        decoded[name] = _frames(tmp_path / f"{name}.mp4")[-1].astype(int)
    assert decoded["rgb"].shape == (64, 48, 3)
    assert np.abs(decoded["rgbx"] - decoded["rgb"]).max() <= 2  # the 4th byte is ignored
    assert np.abs(decoded["rgb"][32, 10] - (200, 40, 40)).max() < 20  # colours survive
    assert np.abs(decoded["rgb"][32, 40] - (30, 160, 220)).max() < 20
    with VideoWriter(tmp_path / "odd.mp4", fps=10) as writer:  # odd sides are padded
        writer.append(np.full((33, 21, 3), 120, np.uint8))
    assert _frames(tmp_path / "odd.mp4")[0].shape == (34, 22, 3)

    writer = VideoWriter(tmp_path / "bad.mp4", fps=10)
    with pytest.raises(ValueError, match=r"\(H, W, 3\) or \(H, W, 4\) uint8"):
        writer.append(np.zeros((8, 8), np.uint8))
    writer.append(np.zeros((8, 8, 3), np.uint8))
    with pytest.raises(ValueError, match=r"frame 1 is uint8 \(8, 10, 3\)"):
        writer.append(np.zeros((8, 10, 3), np.uint8))
    writer.abort()
    with pytest.raises(ValueError, match="shape"):
        VideoWriter(tmp_path / "s.mp4", shape=(8, 8, 2))
    with pytest.raises(ValueError, match="crf"):
        VideoWriter(tmp_path / "c.mp4", crf=60)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["odd.mp4", "rgb.mp4", "rgbx.mp4"]


def test_a_writer_dropped_unclosed_stops_ffmpeg_and_leaves_nothing(tmp_path):
    import gc

    writer = VideoWriter(tmp_path / "v.mp4", fps=10, shape=(16, 16, 3))
    writer.append(np.zeros((16, 16, 3), np.uint8))
    proc = writer._proc
    del writer
    gc.collect()
    assert proc.poll() is not None and list(tmp_path.iterdir()) == []


def test_a_dying_ffmpeg_is_reported_and_leaves_nothing(tmp_path):
    writer = VideoWriter(tmp_path / "v.mp4", fps=10, shape=(16, 16, 3))
    writer.append(np.zeros((16, 16, 3), np.uint8))
    writer._proc.kill()  # ffmpeg killed half-way (out of memory, a person)
    writer._proc.wait()
    with pytest.raises(RuntimeError, match=r"v\.mp4: ffmpeg"):
        for _ in range(100):  # the pipe takes a few frames before it reports the death
            writer.append(np.zeros((16, 16, 3), np.uint8))
        writer.close()
    writer.abort()
    assert list(tmp_path.iterdir()) == []


def test_the_fast_pipe_frames_match_the_full_scene_and_follow_robot_and_led():
    import gymnasium as gym

    env = gym.make(PIPE)
    env.reset(seed=0)
    unwrapped = env.unwrapped
    fast = episode_painter(env, detail="fast")
    full = episode_painter(env, detail="full")
    home = unwrapped.robot.joint_state()[0]
    moved = home + np.array([0.5, 0.3, 0.0, 0.4, 0.0, -0.3, 0.0])
    frames = {(d, k): p.frame(state=q)[..., :3].astype(int)
              for d, p in (("fast", fast), ("full", full))
              for k, q in (("home", home), ("moved", moved))}
    full.frame(state=home)  # the full detail moved the env's robot: put it back
    for k in ("home", "moved"):
        # the same scene: only the robot's coarser meshes and half resolution differ
        same = np.abs(frames["fast", k] - frames["full", k]).max(axis=-1) < 40
        assert same.mean() > 0.9, k
    moved_px = np.abs(frames["fast", "home"] - frames["fast", "moved"]).max(axis=-1) > 40
    assert moved_px.mean() > 0.05  # the robot is drawn where its joints put it
    assert np.array_equal(fast.frame(), fast.frame(state=home))  # default: the env's

    led = project(unwrapped.sim.led_position, fast.camera)[0].round().astype(int)
    patch = (slice(led[1] - 2, led[1] + 3), slice(led[0] - 2, led[0] + 3))
    for state in ("red", "green"):
        unwrapped.sim.set_led(state)
        rgb = fast.frame()[patch][..., :3].astype(int).mean(axis=(0, 1))
        channel = 0 if state == "red" else 1
        assert rgb[channel] > 120 and rgb[channel] > 3 * rgb[1 - channel], (state, rgb)
    # one mirror scene per env and camera: the next video does not rebuild it
    assert episode_painter(env)._mirror is fast._mirror
    with pytest.raises(ValueError, match="detail"):
        episode_painter(env, detail="pretty")
    env.close()
    assert fast._mirror.client is None  # closed with the env


def test_rollout_calls_on_reset_once_with_the_reset_state():
    import gymnasium as gym

    env = gym.make(CAR)
    seen = []
    demo = rollout(env, lambda obs, info: np.zeros(3, np.float32), seed=3, max_steps=5,
                   on_reset=lambda obs, info: seen.append((obs.copy(), info["progress"])))
    assert len(seen) == 1
    assert np.array_equal(seen[0][0], demo.observations[0])
    assert seen[0][1] == env.reset(seed=3)[1]["progress"]
