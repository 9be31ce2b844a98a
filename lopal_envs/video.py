"""Videos of episodes (mp4 through imageio-ffmpeg): a policy's closed-loop episode, or
recorded demonstrations replayed, in ``lopal/CarTrack-v0`` and ``lopal/PipeTrace-v0``.

Every frame shows the scene, the reference (if any) in yellow, the driven path in blue,
every penalised stretch of either in red, and a caption (time, progress, penalised
share). Needs ``pip install "lopal[video]"`` (imageio, imageio-ffmpeg, Pillow; pygame
for the car).

Recording never changes an episode: frames are drawn from the env's state between
steps, so :func:`record_policy_video` returns the same demonstration (bit for bit) as
:func:`lopal_envs.rollout.rollout` with the same seed. Frames are drawn every
``stride`` steps, ``stride = round(speed / (fps * dt))`` (real time at ``speed=1``).
"""

from __future__ import annotations

import math
import os
import queue
import tempfile
import threading
from pathlib import Path
from typing import Callable

import numpy as np
from gymnasium.error import DependencyNotInstalled

__all__ = ["VideoWriter", "episode_painter", "frame_stride", "record_policy_video",
           "replay_video", "save_png"]

ENVS = ("lopal/CarTrack-v0", "lopal/PipeTrace-v0")


class VideoWriter:
    """An mp4 file written frame by frame, atomically, encoded beside the caller.

    Frames go to a temporary file beside ``path``, renamed over it by :meth:`close`; on
    an error (:meth:`abort`, or an exception in a ``with`` block) the temporary file is
    removed and ``path`` is left as it was. (``lopal.atomic.atomic_write`` hands out a
    file object; ffmpeg needs a path, hence this.) A thread hands the frames to
    ffmpeg, so the caller goes on simulating while ffmpeg encodes (a write to ffmpeg
    waits until it has taken the whole frame).

    Parameters
    ----------
    path : path-like
        ``.mp4`` file to write.
    fps : float
    quality : float
        imageio's 0-10 scale (libx264).
    """

    def __init__(self, path, fps: float = 25.0, quality: float = 6.0):
        try:
            import imageio.v2 as imageio
            import imageio_ffmpeg  # noqa: F401  (imageio's ffmpeg plugin needs it)
        except ImportError as exc:
            raise DependencyNotInstalled(
                'writing videos needs imageio and imageio-ffmpeg: pip install "lopal[video]"'
            ) from exc
        self.path = Path(path)
        if self.path.suffix.lower() != ".mp4":
            raise ValueError(f"video path must end in .mp4, got {self.path}")
        if not (math.isfinite(fps) and fps > 0):
            raise ValueError(f"fps must be a positive number, got {fps}")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=self.path.parent, prefix=f".{self.path.name}.",
                                   suffix=".mp4")
        os.close(fd)
        self._tmp = Path(tmp)
        # yuv420p plays everywhere; "ultrafast": ~0.7x the encoding time of "veryfast"
        # (measured on car frames), files ~2.5x larger (~0.4 MB a minute)
        self._writer = imageio.get_writer(
            self._tmp, format="FFMPEG", mode="I", fps=fps, codec="libx264", quality=quality,
            macro_block_size=16, pixelformat="yuv420p",
            ffmpeg_params=["-preset", "ultrafast"], ffmpeg_log_level="error")
        self.frames = 0
        self._queue = queue.Queue(maxsize=16)
        self._error = None
        self._thread = threading.Thread(target=self._feed, name="lopal-video", daemon=True)
        self._thread.start()

    def _feed(self) -> None:
        while (frame := self._queue.get()) is not None:
            if self._error is None:
                try:
                    self._writer.append_data(frame)
                except BaseException as exc:  # reported by append / close
                    self._error = exc

    def append(self, frame: np.ndarray) -> None:
        """Add one (H, W, 3) uint8 frame (the array must not change afterwards)."""
        if self._error is not None:
            raise RuntimeError(f"{self.path}: writing the video failed") from self._error
        self._queue.put(frame)
        self.frames += 1

    def _finish(self) -> None:
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()
        self._writer.close()

    def close(self) -> Path:
        """Finish the file and move it to ``path``."""
        try:
            self._finish()
            if self._error is not None:
                raise RuntimeError(f"{self.path}: writing the video failed") from self._error
        except BaseException:
            self.abort()
            raise
        if self.frames == 0:
            self.abort()
            raise ValueError(f"{self.path}: no frames to write")
        os.replace(self._tmp, self.path)
        return self.path

    def abort(self) -> None:
        """Drop the file being written (``path`` keeps what it had)."""
        self._error = self._error or RuntimeError("aborted")  # the thread drops frames
        try:
            self._finish()
        except Exception:  # noqa: BLE001  (ffmpeg may already be gone)
            pass
        self._tmp.unlink(missing_ok=True)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()


def save_png(path, frame: np.ndarray) -> Path:
    """Write one frame as PNG, atomically."""
    import imageio.v2 as imageio

    from lopal.atomic import atomic_write

    with atomic_write(path) as fh:
        imageio.imwrite(fh, frame, format="png")
    return Path(path)


def frame_stride(dt: float, fps: float, speed: float = 1.0) -> int:
    """Env steps per video frame so that the video plays ``speed`` times real time."""
    if not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"speed must be a positive number, got {speed}")
    return max(1, int(round(speed / (fps * dt))))


def episode_painter(env, reference=None):
    """The frame painter of ``env`` (car or pipe), with ``reference`` poses drawn."""
    from lopal_envs.car.env import CarTrackEnv
    from lopal_envs.pipe.env import PipeTraceEnv

    unwrapped = env.unwrapped
    if reference is not None and hasattr(reference, "poses"):  # a lopal.Reference
        reference = reference.poses
    if isinstance(unwrapped, CarTrackEnv):
        from lopal_envs.car.render import CarPainter

        return CarPainter(unwrapped, reference)
    if isinstance(unwrapped, PipeTraceEnv):
        from lopal_envs.pipe.render import PipePainter

        return PipePainter(unwrapped, reference)
    raise ValueError(f"videos are drawn for {', '.join(ENVS)}; got "
                     f"{type(unwrapped).__name__}")


def _caption(title, step: int, dt: float, progress: float, penalised: int) -> list[str]:
    share = penalised / step if step else 0.0
    lines = [title] if title else []
    lines.append(f"t {step * dt:5.1f} s   progress {100 * progress:5.1f} %   "
                 f"penalised {100 * share:4.1f} % of steps")
    return lines


def _paint(painter, caption) -> np.ndarray:
    if hasattr(painter, "env_pose"):  # the car: drawn from its pose
        pose, steer = painter.env_pose()
        return painter.frame(pose, steer, caption)
    return painter.frame(caption)


def record_policy_video(env, policy, path, *, reference=None, seed=None,
                        max_steps: int | None = None, options: dict | None = None,
                        meta: dict | None = None, on_step: Callable | None = None,
                        fps: float = 20.0, speed: float = 4.0, title: str | None = None):
    """Run one closed-loop episode of ``policy`` and write it to ``path`` (mp4).

    The episode is :func:`lopal_envs.rollout.rollout` with
    :func:`~lopal_envs.rollout.twist_controller` (what the evaluator runs), unchanged
    by the recording.

    Parameters
    ----------
    env : gymnasium.Env
        ``lopal/CarTrack-v0`` (velocity mode for twist policies) or
        ``lopal/PipeTrace-v0``; any render mode but ``"human"``: frames are drawn from
        the env's state whatever its render mode.
    policy : object
        A LOPAL-style policy (``reset``, ``act``, ``action_mode``).
    path : path-like
        ``.mp4`` to write (atomically).
    reference : lopal.Reference or array_like (M, d), optional
        Drawn over the scene, its penalised stretches in red.
    seed, max_steps, options, meta, on_step
        As for :func:`~lopal_envs.rollout.rollout`.
    fps, speed : float
        Frame rate, and playback speed relative to real time. The defaults (20 fps, 4x:
        a 60 s car lap in 15 s) keep the cost down (``benchmarks/bench_render.py``).
    title : str, optional
        First caption line (e.g. the method and the unit).

    Returns
    -------
    Demonstration
        The episode, as ``rollout`` returns it.
    """
    from lopal_envs.rollout import rollout, twist_controller

    if getattr(env.unwrapped, "render_mode", None) == "human":
        raise ValueError("record_policy_video: use an env without render_mode='human'")
    dt = float(env.unwrapped.dt)
    stride = frame_stride(dt, fps, speed)
    painter = episode_painter(env, reference)
    controller = twist_controller(env, policy)
    state = {"step": 0, "penalised": 0, "started": False}
    writer = VideoWriter(path, fps)

    def control(obs, info):
        if not state["started"]:  # the first frame: the state after reset
            state["started"] = True
            painter.add(info["pose"], 0.0)
            writer.append(_paint(painter, _caption(title, 0, dt, info["progress"], 0)))
        return controller(obs, info)

    def step(obs, reward, terminated, truncated, info):
        state["step"] += 1
        state["penalised"] += int(info["penalty"] > 0)
        painter.add(info["pose"], info["penalty"])
        last = terminated or truncated or (max_steps is not None
                                           and state["step"] >= max_steps)
        if state["step"] % stride == 0 or last:
            writer.append(_paint(painter, _caption(title, state["step"], dt,
                                                   info["progress"], state["penalised"])))
        if on_step is not None:
            on_step(obs, reward, terminated, truncated, info)

    with writer:
        episode = rollout(env, control, seed=seed, max_steps=max_steps, options=options,
                          meta=meta, on_step=step)
    return episode


def _env_for(demo, env_kwargs: dict | None):
    import gymnasium as gym

    import lopal_envs  # noqa: F401  (registers the env ids)

    if demo.env_id not in ENVS:
        raise ValueError(f"cannot replay a demonstration of env {demo.env_id!r}: videos are "
                         f"drawn for {', '.join(ENVS)}")
    kwargs = {}
    key = "track" if demo.env_id == ENVS[0] else "pipe"
    if isinstance(demo.meta.get(key), int):
        kwargs[key] = demo.meta[key]
    if demo.env_id == ENVS[0] and isinstance(demo.meta.get("track_width"), (int, float)):
        kwargs["track_width"] = demo.meta["track_width"]
    kwargs.update(env_kwargs or {})
    try:
        return gym.make(demo.env_id, **kwargs)
    except (TypeError, ValueError) as exc:  # the kwargs come from a file and the user
        raise ValueError(f"cannot make {demo.env_id} with kwargs {kwargs}: {exc}") from exc


def _car_headings(env, demo) -> tuple[np.ndarray, np.ndarray]:
    """Heading and wheel angle of every recorded step (from the observations if any)."""
    n = len(demo)
    obs = demo.observations
    if obs is not None and obs.shape[1] >= 8:
        heading = np.arctan2(obs[1:, 3], obs[1:, 2])
        steer = obs[1:, 7] * env.unwrapped.car.params.max_steer  # recorded: angle / lock
        return heading, steer
    step = np.gradient(demo.poses, axis=0) if n > 1 else np.zeros((n, 2))
    return np.arctan2(step[:, 1], step[:, 0]), np.zeros(n)


def _pipe_joints(env, demo) -> np.ndarray:
    """Joint positions of every recorded step: from the observations, else by IK."""
    from lopal_envs.pipe.robot import quat_multiply, rotvec_to_quat

    obs = demo.observations
    if obs is not None and obs.shape[1] >= 19:
        return obs[1:, 12:19]
    unwrapped = env.unwrapped
    joints = []
    for pose in demo.poses:  # pose = [tip, rotvec of R R_ref^T]
        quat = quat_multiply(rotvec_to_quat(pose[3:]), unwrapped._reference_quat)
        joints.append(unwrapped._inverse_kinematics(pose[:3], quat, "a recorded pose"))
    return np.array(joints)


def replay_video(demos, path, *, env_kwargs: dict | None = None, fps: float = 25.0,
                 speed: float = 1.0, titles=None, still=None) -> int:
    """Write recorded demonstrations one after the other to ``path`` (mp4).

    No physics is run: each frame shows the recorded pose (car: position, heading and
    wheel angle; pipe: the recorded joint positions, or inverse kinematics of the
    recorded pose when the demonstration has no observations), the path so far (red
    where penalised) and a caption.

    Parameters
    ----------
    demos : sequence of Demonstration
        Of one env (``demo.env_id``), which is made with the track / pipe seed found in
        ``meta`` (``track``, ``track_width``; ``pipe``), overridden by ``env_kwargs``.
    path : path-like or None
        ``.mp4`` to write; None writes no video (with ``still``).
    titles : sequence of str, optional
        First caption line per demonstration (e.g. its file name).
    still : path-like, optional
        Also save the last frame of the first demonstration as PNG here.

    Returns
    -------
    int
        Frames written.
    """
    demos = list(demos)
    if not demos:
        raise ValueError("no demonstrations to replay")
    ids = {d.env_id for d in demos}
    if len(ids) > 1:
        raise ValueError(f"demonstrations of several envs ({sorted(map(str, ids))}): replay "
                         "them separately")
    titles = list(titles) if titles is not None else [None] * len(demos)
    env = _env_for(demos[0], env_kwargs)
    writer = VideoWriter(path, fps) if path is not None else None
    frames, last_frame = 0, None
    try:
        env.reset(seed=0)  # builds the scene
        dt = float(demos[0].dt or env.unwrapped.dt)
        stride = frame_stride(dt, fps, speed)
        painter = episode_painter(env)
        car = hasattr(painter, "env_pose")
        for k, demo in enumerate(demos):
            painter.reset()
            states = _car_headings(env, demo) if car else (_pipe_joints(env, demo),)
            progress = (demo.observations[1:, -1] if demo.observations is not None
                        else np.linspace(0.0, 1.0, len(demo)))
            penalised = np.cumsum(demo.penalties > 0)
            n = len(demo)
            for i in range(n):
                painter.add(demo.poses[i], demo.penalties[i])
                if (i + 1) % stride and i != n - 1:
                    continue
                caption = _caption(titles[k], i + 1, dt, float(progress[i]),
                                   int(penalised[i]))
                if car:
                    x, y = demo.poses[i][:2]
                    frame = painter.frame((x, y, states[0][i]), states[1][i], caption)
                else:
                    painter.set_joints(states[0][i])
                    frame = painter.frame(caption)
                if writer is not None:
                    writer.append(frame)
                frames += 1
                if k == 0 and i == n - 1:
                    last_frame = frame
        if writer is not None:
            writer.close()
        if still is not None:  # after the video: a failure leaves neither file
            save_png(still, last_frame)
    except BaseException:
        if writer is not None:
            writer.abort()
        raise
    finally:
        env.close()
    return frames
