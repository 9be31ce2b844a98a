"""Videos of episodes (mp4 through imageio-ffmpeg): a policy's closed-loop episode, or
recorded demonstrations replayed, in ``lopal/CarTrack-v0`` and ``lopal/PipeTrace-v0``.

Every frame shows the scene, the reference (if any) in yellow, the driven path in blue,
every penalised stretch of either in red, and a caption (time, progress, penalised
share). Needs ``pip install "lopal[video]"`` (imageio-ffmpeg, Pillow; pygame for the
car).

Recording never changes an episode: frames are drawn from the env's state between
steps, so :func:`record_policy_video` returns the same demonstration (bit for bit) as
:func:`lopal_envs.rollout.rollout` with the same seed. Frames are drawn every
``stride`` steps, ``stride = round(speed / (fps * dt))`` (real time at ``speed=1``).
"""

from __future__ import annotations

import math
import os
import subprocess
import tempfile
from fractions import Fraction
from pathlib import Path
from typing import Callable

import numpy as np
from gymnasium.error import DependencyNotInstalled

try:
    import fcntl
except ImportError:  # Windows: the pipe keeps its size
    fcntl = None

__all__ = ["VideoError", "VideoWriter", "episode_painter", "frame_stride",
           "record_policy_video", "replay_video", "save_png"]

ENVS = ("lopal/CarTrack-v0", "lopal/PipeTrace-v0")


class VideoError(RuntimeError):
    """ffmpeg stopped or failed writing a video (a full disk, say); names the file."""


class VideoWriter:
    """An mp4 file written frame by frame, atomically.

    Frames go to a temporary file beside ``path``, renamed over it by :meth:`close`; on
    an error (:meth:`abort`, or an exception in a ``with`` block) the temporary file is
    removed and ``path`` is left as it was. (``lopal.atomic.atomic_write`` hands out a
    file object; ffmpeg needs a path, hence this.)

    Frames are piped to the ffmpeg of imageio-ffmpeg, which encodes beside the caller.
    The process is started here rather than through ``imageio_ffmpeg.write_frames``
    because the pipe must hold a whole frame: with Linux's default 64 kB pipe each
    480 x 480 frame waited ~1.6 ms for ffmpeg to read it in chunks, with a 1 MB pipe
    the write is a copy (measured on car units). Frames are written from the caller's
    thread: with a feeding thread filming a pipe unit cost +31 % of the unit, written
    inline +20 % (before the other savings); a thread of the process that wakes up
    slows PyBullet's steps (a rollout ~10 % with one waking every 60 ms, measured in
    alternation), an ffmpeg process working beside them does not.

    Parameters
    ----------
    path : path-like
        ``.mp4`` file to write.
    fps : float
    crf : int
        libx264's constant rate factor, 0 (lossless) - 51; 20 looks like the frames.
    shape : tuple of int, optional
        ``(H, W, C)`` of every frame: ffmpeg is started at once, while the caller
        prepares its first frame, rather than with it (~10 ms the caller would wait).
    """

    PIPE_BYTES = 1 << 20  # Linux's limit for an unprivileged process (pipe-max-size)

    def __init__(self, path, fps: float = 25.0, crf: int = 20, shape=None):
        try:
            import imageio_ffmpeg
        except ImportError as exc:
            raise DependencyNotInstalled(
                'writing videos needs imageio-ffmpeg: pip install "lopal[video]"') from exc
        self.path = Path(path)
        if self.path.suffix.lower() != ".mp4":
            raise ValueError(f"video path must end in .mp4, got {self.path}")
        if not (math.isfinite(fps) and fps > 0):
            raise ValueError(f"fps must be a positive number, got {fps}")
        if int(crf) != crf or not 0 <= crf <= 51:
            raise ValueError(f"crf must be an integer in [0, 51], got {crf}")
        if shape is not None:
            shape = tuple(int(n) for n in shape)
            if len(shape) != 3 or shape[2] not in (3, 4) or min(shape) < 1:
                raise ValueError(f"shape must be (H, W, 3) or (H, W, 4), got {shape}")
        self._ffmpeg = imageio_ffmpeg.get_ffmpeg_exe()
        self.fps, self.crf = fps, int(crf)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=self.path.parent, prefix=f".{self.path.name}.",
                                   suffix=".mp4")
        os.close(fd)
        self._tmp = Path(tmp)
        self._proc = None
        self._log = None
        self.shape = shape
        self.frames = 0
        if shape is not None:
            self._start()

    def _start(self) -> None:
        height, width, channels = self.shape
        fps = Fraction(self.fps).limit_denominator(1001)
        command = [
            self._ffmpeg, "-nostdin", "-loglevel", "error", "-y",
            "-f", "rawvideo", "-pix_fmt", "rgb24" if channels == 3 else "rgb0",
            "-s", f"{width}x{height}", "-r", str(fps), "-i", "pipe:0", "-an",
            # yuv420p (plays everywhere) needs even sides: odd ones get a black edge
            "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2",
            # "ultrafast": ~0.7x the encoding time of "veryfast", files ~2.5x larger
            # (~0.4 MB a minute of car video); one thread, no look-ahead: ~0.75x the CPU
            # time of x264's default threads (measured on car frames)
            "-c:v", "libx264", "-pix_fmt", "yuv420p", "-crf", str(self.crf),
            "-preset", "ultrafast", "-tune", "zerolatency", "-threads", "1",
            "-f", "mp4", str(self._tmp)]
        self._log = tempfile.TemporaryFile()
        self._proc = subprocess.Popen(command, stdin=subprocess.PIPE,
                                      stdout=subprocess.DEVNULL, stderr=self._log)
        if hasattr(fcntl, "F_SETPIPE_SZ"):  # Linux; elsewhere the default pipe
            try:
                fcntl.fcntl(self._proc.stdin.fileno(), fcntl.F_SETPIPE_SZ, self.PIPE_BYTES)
            except OSError:  # a lower pipe-max-size: the default pipe works, slower
                pass

    def _ffmpeg_said(self, status) -> str:
        self._log.seek(0)
        text = self._log.read().decode(errors="replace").strip()
        return text.splitlines()[-1] if text else f"exit status {status}"

    def append(self, frame: np.ndarray) -> None:
        """Add one frame: (H, W, 3) RGB or (H, W, 4) RGBX uint8, all of one shape.

        RGBX (the 4th byte, padding or alpha, is ignored) is what pygame's surfaces and
        PyBullet's images hold: handing it on as it is saves a conversion per frame.
        """
        frame = np.asarray(frame)
        if self.shape is None:
            if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] not in (3, 4):
                raise ValueError(f"{self.path}: a frame must be an (H, W, 3) or (H, W, 4) "
                                 f"uint8 array, got {frame.dtype} {frame.shape}")
            self.shape = frame.shape
        elif frame.shape != self.shape or frame.dtype != np.uint8:
            raise ValueError(f"{self.path}: frame {self.frames} is {frame.dtype} "
                             f"{frame.shape}, the video's are uint8 {self.shape}")
        if self._proc is None:
            self._start()
        try:
            self._proc.stdin.write(np.ascontiguousarray(frame).data)
        except OSError as exc:  # ffmpeg quit
            said = self._ffmpeg_said(self._proc.wait())
            raise VideoError(f"{self.path}: ffmpeg stopped: {said}") from exc
        self.frames += 1

    def _finish(self, kill: bool = False) -> None:
        """Wait for ffmpeg to write the file (or stop it); raises if it failed."""
        if self._proc is None:
            return
        proc, self._proc = self._proc, None
        try:
            if kill:
                proc.kill()
            try:
                proc.stdin.close()
            except OSError:  # ffmpeg quit already
                pass
            status = proc.wait()
            if status != 0 and not kill:
                raise VideoError(f"{self.path}: ffmpeg failed: {self._ffmpeg_said(status)}")
        finally:
            self._log.close()

    def close(self) -> Path:
        """Finish the file and move it to ``path``."""
        if self.frames == 0:
            self.abort()
            raise ValueError(f"{self.path}: no frames to write")
        try:
            self._finish()
        except BaseException:
            self.abort()
            raise
        os.replace(self._tmp, self.path)
        return self.path

    def abort(self) -> None:
        """Drop the file being written (``path`` keeps what it had)."""
        self._finish(kill=True)
        self._tmp.unlink(missing_ok=True)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def __del__(self):
        # dropped without close() or abort(): stop ffmpeg, leave no temporary file
        if getattr(self, "_proc", None) is not None:
            try:
                self.abort()
            except Exception:  # noqa: BLE001  (interpreter shutdown)
                pass


def save_png(path, frame: np.ndarray) -> Path:
    """Write one (H, W, 3) or (H, W, 4) uint8 frame as an RGB PNG, atomically."""
    from PIL import Image

    from lopal.atomic import atomic_write

    with atomic_write(path) as fh:
        Image.fromarray(np.asarray(frame)[..., :3]).save(fh, format="PNG")
    return Path(path)


def frame_stride(dt: float, fps: float, speed: float = 1.0) -> int:
    """Env steps per video frame so that the video plays ``speed`` times real time."""
    if not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"speed must be a positive number, got {speed}")
    return max(1, int(round(speed / (fps * dt))))


def episode_painter(env, reference=None, detail: str = "fast"):
    """The frame painter of ``env``, with ``reference`` poses drawn.

    The env's own ``painter(reference, detail=...)`` makes it: videos know painters
    only by their contract, ``frame_shape``, ``reset()``, ``add(position, penalty)``,
    ``frame(caption, state=None)`` (the env as it stands, or a recorded state) and
    ``recorded_states(demo)`` (one state a step). ``detail`` is the env's: the pipe's
    (:data:`lopal_envs.pipe.render.DETAILS`) ``"fast"`` draws the robot with its
    collision meshes over a scene drawn once, ``"full"`` the env's own scene every frame
    (~7x a frame's cost: 42 against 5.9 ms); the car has one detail.
    """
    unwrapped = env.unwrapped
    if reference is not None and hasattr(reference, "poses"):  # a lopal.Reference
        reference = reference.poses
    make = getattr(unwrapped, "painter", None)
    if make is None:
        raise ValueError(f"videos are drawn for envs with a painter() ({', '.join(ENVS)}); "
                         f"got {type(unwrapped).__name__}")
    return make(reference, detail=detail)


def _caption(title, step: int, dt: float, progress: float, penalised: int) -> list[str]:
    share = penalised / step if step else 0.0
    lines = [title] if title else []
    lines.append(f"t {step * dt:5.1f} s   progress {100 * progress:5.1f} %   "
                 f"penalised {100 * share:4.1f} % of steps")
    return lines


def record_policy_video(env, policy, path, *, reference=None, seed=None,
                        max_steps: int | None = None, options: dict | None = None,
                        meta: dict | None = None, on_reset: Callable | None = None,
                        on_step: Callable | None = None, fps: float = 20.0,
                        speed: float = 4.0, title: str | None = None, detail: str = "fast"):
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
    seed, max_steps, options, meta, on_reset, on_step
        As for :func:`~lopal_envs.rollout.rollout`.
    fps, speed : float
        Frame rate, and playback speed relative to real time. The defaults (20 fps, 4x:
        a 60 s car lap in 15 s) keep the cost down (``benchmarks/bench_render.py``).
    title : str, optional
        First caption line (e.g. the method and the unit).
    detail : {"fast", "full"}
        The pipe's frames (see :func:`episode_painter`).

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
    painter = episode_painter(env, reference, detail)
    controller = twist_controller(env, policy)
    state = {"step": 0, "penalised": 0}
    writer = VideoWriter(path, fps, shape=painter.frame_shape)

    def start(obs, info):  # the first frame: the state after reset
        painter.add(info["pose"], 0.0)
        writer.append(painter.frame(_caption(title, 0, dt, info["progress"], 0)))
        if on_reset is not None:
            on_reset(obs, info)

    def step(obs, reward, terminated, truncated, info):
        state["step"] += 1
        state["penalised"] += int(info["penalty"] > 0)
        painter.add(info["pose"], info["penalty"])
        last = terminated or truncated or (max_steps is not None
                                           and state["step"] >= max_steps)
        if state["step"] % stride == 0 or last:
            writer.append(painter.frame(_caption(title, state["step"], dt,
                                                 info["progress"], state["penalised"])))
        if on_step is not None:
            on_step(obs, reward, terminated, truncated, info)

    with writer:
        episode = rollout(env, controller, seed=seed, max_steps=max_steps, options=options,
                          meta=meta, on_reset=start, on_step=step)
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


def replay_video(demos, path, *, env_kwargs: dict | None = None, fps: float = 25.0,
                 speed: float = 1.0, titles=None, still=None, detail: str = "fast") -> int:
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
    detail : {"fast", "full"}
        The pipe's frames (see :func:`episode_painter`).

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
        painter = episode_painter(env, detail=detail)
        for k, demo in enumerate(demos):
            painter.reset()
            states = painter.recorded_states(demo)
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
                frame = painter.frame(caption, state=states[i])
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
