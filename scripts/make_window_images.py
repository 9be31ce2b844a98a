"""The pictures of docs/car.md, docs/pipe.md and docs/evaluate.md, made for real.

    python scripts/make_window_images.py [--out docs/images]

- ``collect_keyboard.png``: ``lopal-collect --keyboard`` in an X server (Xvfb), driven
  with xdotool key presses (gas, then steering off the road);
- ``pipe_window.png``: the pipe env's window during a shared-autonomy trial
  (``tests/_pipe_trial.py``: a DS on shipped demonstration 0 with a poor reference, so
  the LED is red) while xdotool drags the wrist handle;
- ``replay_car.png``, ``replay_pipe.png``: ``lopal-replay --still`` of shipped
  demonstration 0 of each env;
- ``evaluate_video_car.png``, ``evaluate_video_pipe.png``: the last frame of
  :func:`lopal_envs.video.record_policy_video` of LP-GMR+I fitted on shipped
  demonstrations (car: 3, pipe: 2), the reference drawn over the scene;
- ``evaluate_videos_flag.png``: a frame of ``lopal-evaluate --videos 1``'s LP-GMR+I video
  of the car's first unit (session 0, one demonstration).

Needs Xvfb, xdotool, x11-utils and ImageMagick (as the window tests); ``--stills-only``
makes the last five without them.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from _xvfb import XServer  # noqa: E402


def _crop(xserver, shot_path: Path, window: str, out: Path) -> None:
    from PIL import Image

    x, y, w, h = xserver.geometry(window)
    Image.open(shot_path).convert("RGB").crop((x, y, x + w, y + h)).save(out)
    print(out)


def car_window(xserver, out: Path, tmp: Path) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "lopal_envs.cli.collect", "--keyboard", "--out",
         str(tmp / "laps"), "-n", "1", "--countdown", "0.5", "--seed", "1"],
        env=xserver.env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    window = xserver.wait_for_window("lopal-collect", proc)
    x, y, w, h = xserver.geometry(window)
    xserver.xdotool("mousemove", x + w // 4, y + h // 2)
    xserver.xdotool("windowfocus", "--sync", window)
    time.sleep(0.6)
    xserver.xdotool("keydown", "Up")
    time.sleep(3.0)
    xserver.xdotool("keydown", "Left")
    time.sleep(2.5)  # off the road
    xserver.xdotool("keyup", "Left")
    time.sleep(0.3)
    xserver.screenshot(tmp / "car.png")
    _crop(xserver, tmp / "car.png", window, out / "collect_keyboard.png")
    xserver.xdotool("keyup", "Up")
    xserver.xdotool("key", "Escape")
    proc.communicate(timeout=30)


def pipe_window(xserver, out: Path, tmp: Path) -> None:
    proc = subprocess.Popen(
        [sys.executable, str(ROOT / "tests" / "_pipe_trial.py"), str(tmp / "trial.npz"),
         "600", "1.0"], env=xserver.env(), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True)
    words = proc.stdout.readline().split()
    while words[:1] != ["handle"]:
        words = proc.stdout.readline().split()
    hx, hy = int(words[1]), int(words[2])
    window = xserver.wait_for_window("Bullet Physics")
    time.sleep(1.2)  # the countdown
    xserver.xdotool("mousemove", hx, hy)
    time.sleep(0.1)
    xserver.xdotool("mousedown", 1)
    for k in range(1, 11):  # lift the probe off the pipe, against the DS
        xserver.xdotool("mousemove", hx + 6 * k, hy - 10 * k)
        time.sleep(0.08)
    time.sleep(2.0)  # holding: the window catches up
    xserver.screenshot(tmp / "pipe.png")
    _crop(xserver, tmp / "pipe.png", window, out / "pipe_window.png")
    xserver.xdotool("mouseup", 1)
    proc.stdout.readline()
    proc.communicate("close\n", timeout=60)


def stills(out: Path, tmp: Path) -> None:
    import gymnasium as gym
    import imageio.v2 as imageio

    import lopal
    import lopal_envs
    from lopal_envs.video import record_policy_video, save_png

    for env_id, name in (("lopal/CarTrack-v0", "car"), ("lopal/PipeTrace-v0", "pipe")):
        subprocess.run([sys.executable, "-m", "lopal_envs.cli.replay",
                        str(Path(lopal_envs.__file__).parent / "data" / f"{name}_default"
                            / "demo_000.npz"), "--still", str(out / f"replay_{name}.png"),
                        "--overwrite"], check=True)
        print(out / f"replay_{name}.png")
        demos = lopal_envs.default_demos(env_id)[:3 if name == "car" else 2]
        model = lopal.fit(demos, "lp-gmr+i")
        kwargs = {"action_mode": "velocity"} if name == "car" else {}
        env = gym.make(env_id, **kwargs)
        policy = model.policy(**getattr(env.unwrapped, "ds_policy_defaults", {}))
        video = tmp / f"{name}.mp4"
        record_policy_video(env, policy, video, reference=model.reference(1000), seed=0,
                            title=f"lp-gmr+i, {len(demos)} demos, closed loop")
        reader = imageio.get_reader(video)
        frames = [np.asarray(f) for f in reader]
        reader.close()
        save_png(out / f"evaluate_video_{name}.png", frames[-1])
        print(out / f"evaluate_video_{name}.png", f"({len(frames)} frames)")
        env.close()
    # a frame of a real `lopal-evaluate --videos` output: the README main job's first unit
    run = tmp / "evaluate"
    subprocess.run([sys.executable, "-m", "lopal_envs.cli.evaluate", "--env",
                    "lopal/CarTrack-v0", "--sessions", "1", "--max-demos", "1", "--videos",
                    "1", "--methods", "lp-gmr+i", "--no-plots", "--no-progress", "--out",
                    str(run)], check=True, stdout=subprocess.DEVNULL)
    reader = imageio.get_reader(run / "videos" / "lp-gmr+i_session0_n1.mp4")
    frames = [np.asarray(f) for f in reader]
    reader.close()
    frame = frames[int(round(35.0 * 10 / 8))]  # 35 s in: 10 fps at 8x real time
    save_png(out / "evaluate_videos_flag.png", frame)
    print(out / "evaluate_videos_flag.png", f"(frame of {len(frames)})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "images")
    parser.add_argument("--stills-only", action="store_true",
                        help="only the replay and video stills (no X server needed)")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        if not args.stills_only:
            xserver = XServer()
            try:
                car_window(xserver, args.out, Path(tmp))
                pipe_window(xserver, args.out, Path(tmp))
            finally:
                xserver.close()
        stills(args.out, Path(tmp))


if __name__ == "__main__":
    main()
