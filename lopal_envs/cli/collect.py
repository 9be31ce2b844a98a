"""``lopal-collect``: record car demonstrations, scripted or from a person at the keyboard.

Each lap is saved as ``OUT/PREFIX_###.npz`` (a :class:`lopal.Demonstration`) as soon as
it ends, atomically, so an interrupted session keeps every finished lap: Ctrl-C or
SIGTERM is one line (exit status 130), a full disk or read-only folder one line naming
the file (:mod:`lopal_envs.cli.faults`).

Examples::

    lopal-collect --out demos -n 10 --driver mixed --seed 100
    lopal-collect --out my_laps -n 3 --keyboard       # a window: drive with the arrows

The keyboard window (``--keyboard``) shows the track and a heads-up display: lap
progress, lap time, speed, an OFF ROAD light with the number of excursions and
penalised steps, and the keys (:data:`KEYS`). Every lap starts with a countdown at the
start line; lap ``i`` is reset with seed ``--seed + i`` (a discarded lap is retried
with the same seed).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

from lopal_envs.cli.arguments import OneLineParser, folder_path
from lopal_envs.cli.faults import one_line_faults

__all__ = ["KEYS", "KeyboardSession", "LapRecorder", "keys_to_action", "main"]

ENV_ID = "lopal/CarTrack-v0"

# What the keys do, shown in the window and in --help (one table for both).
KEYS = (
    ("Up / W", "gas"),
    ("Down / S", "brake"),
    ("Left / A, Right / D", "steer"),
    ("Space / P", "pause, resume"),
    ("Backspace", "discard the lap, restart it"),
    ("Enter", "save the lap now, next lap"),
    ("Esc / Q", "quit (this lap is not saved)"),
)
BRAKE = 0.8  # brake pedal of the down key, as CarRacing's keyboard mapping
PANEL_WIDTH = 290  # the heads-up display beside the track view (pixels)
CLOSE_UP_TOP = 312  # where the close-up of the car starts in it
CLOSE_UP_ZOOM = 3


def keys_to_action(left: bool, right: bool, up: bool, down: bool) -> np.ndarray:
    """Raw car action ``[steer, throttle, brake]`` (float32) for the held keys.

    Left / right steer fully (-1 / +1; both together: straight), up is full gas, down
    brakes at :data:`BRAKE`. The wheels follow at the car's steering rate, so a person
    holds an angle by tapping, as in a keyboard racing game.
    """
    return np.array([float(right) - float(left), 1.0 if up else 0.0,
                     BRAKE if down else 0.0], dtype=np.float32)


class LapRecorder:
    """Collects one lap's steps and turns them into a :class:`lopal.Demonstration`."""

    def __init__(self):
        self.start(None)

    def start(self, observation) -> None:
        """A new attempt, from the observation of ``reset`` (None: nothing yet)."""
        self.observations = [] if observation is None else [
            np.asarray(observation, dtype=np.float64)]
        self.actions, self.rewards, self.poses, self.penalties = [], [], [], []

    def add(self, action, observation, reward, info) -> None:
        self.actions.append(np.asarray(action, dtype=np.float64).ravel())
        self.observations.append(np.asarray(observation, dtype=np.float64))
        self.rewards.append(float(reward))
        self.poses.append(np.asarray(info["pose"], dtype=np.float64))
        self.penalties.append(float(info["penalty"]))

    def __len__(self) -> int:
        return len(self.actions)

    def demonstration(self, terminated: bool, truncated: bool, dt: float, meta: dict):
        from lopal import Demonstration

        return Demonstration(
            poses=np.array(self.poses), penalties=np.array(self.penalties),
            actions=np.array(self.actions), observations=np.array(self.observations),
            rewards=np.array(self.rewards), terminated=bool(terminated),
            truncated=bool(truncated), dt=dt, env_id=ENV_ID, meta=dict(meta))


class KeyboardSession:
    """A pygame window in which a person drives laps of ``env`` with the keyboard.

    Parameters
    ----------
    env : gymnasium.Env
        ``lopal/CarTrack-v0`` in the raw action mode (no render mode needed: the
        session draws its own window).
    save : callable
        ``save(demo)`` for every finished or saved lap.
    n_laps : int
    seed : int
        Lap ``i`` starts with ``env.reset(seed=seed + i)``.
    meta : dict
        Copied into every demonstration's ``meta`` (plus ``"seed"``).
    countdown : float
        Seconds of countdown at the start line before each lap.
    zoom : float
        Scale of the 600-pixel track view.
    """

    def __init__(self, env, save, n_laps: int, seed: int, meta: dict,
                 countdown: float = 3.0, zoom: float = 1.0):
        from lopal_envs.car.render import TrackRenderer

        self.env, self.save, self.n_laps = env, save, n_laps
        self.seed, self.meta, self.countdown = seed, dict(meta), float(countdown)
        car = env.unwrapped
        self.dt = car.dt
        self.fps = int(round(1.0 / self.dt))
        self.view = TrackRenderer(car.track, car.car.params, "rgb_array", self.fps,
                                  size=int(round(600 * zoom)))
        # the whole track makes the car a few pixels long: a close-up beside it, drawn
        # at CLOSE_UP_ZOOM times the resolution
        self.close = TrackRenderer(car.track, car.car.params, "rgb_array", self.fps,
                                   size=CLOSE_UP_ZOOM * self.view.size)
        self.pygame = self.view.pygame
        self.height = max(self.view.size, 600)  # the panel needs 600 pixels
        self.saved = 0
        self.recorder = LapRecorder()

    # ------------------------------------------------------------------ laps
    def _start_lap(self):
        self.obs, self.info = self.env.reset(seed=self.seed + self.saved)
        self.recorder.start(self.obs)
        self.excursions, self.was_off = 0, self.info["penalty"] > 0
        self.countdown_left = self.countdown
        self.paused = False

    def _finish(self, terminated: bool, truncated: bool) -> str:
        demo = self.recorder.demonstration(terminated, truncated, self.dt,
                                           {**self.meta, "seed": self.seed + self.saved})
        self.save(demo)
        self.saved += 1
        done = "complete" if terminated and self.info["progress"] >= 1.0 else "incomplete"
        return (f"lap {self.saved} saved ({done}): {len(demo) * self.dt:.1f} s, "
                f"{int(np.sum(demo.penalties > 0))} steps off the road")

    # --------------------------------------------------------------- window
    def _hud(self, canvas, message: str | None) -> None:
        view, info = self.view, self.info
        off = info["penalty"] > 0
        status = [
            (f"lap {min(self.saved + 1, self.n_laps)} of {self.n_laps}   "
             f"saved {self.saved}", (255, 255, 255)),
            (f"progress {100 * info['progress']:5.1f} %", (255, 255, 255)),
            (f"lap time {info['lap_time']:6.2f} s", (255, 255, 255)),
            (f"speed {info['speed']:5.1f} m/s ({3.6 * info['speed']:4.0f} km/h)",
             (255, 255, 255)),
            (f"off road: {self.excursions} times, {int(np.sum(self.recorder.penalties))} "
             "steps", (255, 140, 140) if self.excursions else (255, 255, 255)),
        ]
        x = view.size
        canvas.fill((25, 25, 30), (x, 0, PANEL_WIDTH, self.height))
        view.draw_text(canvas, status, (x + 6, 6), size=22, background=None)
        light = (220, 30, 30) if off else (50, 60, 50)
        self.pygame.draw.rect(canvas, light, (x + 12, 100, PANEL_WIDTH - 24, 34),
                              border_radius=6)
        view.draw_text(canvas, ["OFF ROAD" if off else "on the road"], (x + 20, 103),
                       size=30, color=(255, 255, 255) if off else (150, 170, 150),
                       background=None)
        keys = [("keys", (250, 215, 40))] + [f"{k}: {v}" for k, v in KEYS]
        view.draw_text(canvas, keys, (x + 6, 142), size=20, background=None)
        if message:
            font = view.font(64 if len(message) < 8 else 30)
            text = font.render(message, True, (255, 255, 255))
            box = text.get_rect(center=(view.size // 2, view.size // 2))
            backdrop = self.pygame.Surface(box.inflate(30, 20).size)
            backdrop.set_alpha(200)
            backdrop.fill((0, 0, 0))
            canvas.blit(backdrop, box.inflate(30, 20))
            canvas.blit(text, box)

    def _draw(self, window, message: str | None) -> None:
        body = self.env.unwrapped.car.body
        x, y = body.position
        frame = self.view.car_canvas((x, y, body.angle), self.env.unwrapped.car.steer_angle,
                                     self.env.unwrapped.penalty_points)
        window.blit(frame, (0, 0))
        self._hud(window, message)
        top = CLOSE_UP_TOP
        side = min(PANEL_WIDTH - 24, self.height - top - 10)
        window.blit(self.close.close_up((x, y, body.angle), self.env.unwrapped.car.steer_angle,
                                        self.env.unwrapped.penalty_points, side),
                    (self.view.size + 12, top))
        self.pygame.draw.rect(window, (235, 235, 235), (self.view.size + 12, top, side, side), 1)
        self.pygame.display.flip()

    def run(self) -> int:
        """Drive until ``n_laps`` are saved or the person quits; returns laps saved."""
        pygame = self.pygame
        pygame.display.init()
        pygame.key.set_repeat()  # held keys are read with get_pressed, not repeats
        window = pygame.display.set_mode((self.view.size + PANEL_WIDTH, self.height))
        pygame.display.set_caption(f"lopal-collect ({ENV_ID})")
        clock = pygame.time.Clock()
        notice, notice_left = None, 0.0
        self._start_lap()
        try:
            while self.saved < self.n_laps:
                for event in pygame.event.get():
                    if event.type == pygame.QUIT:
                        return self.saved
                    if event.type != pygame.KEYDOWN:
                        continue
                    if event.key in (pygame.K_ESCAPE, pygame.K_q):
                        return self.saved
                    if event.key in (pygame.K_SPACE, pygame.K_p):  # the countdown too
                        self.paused = not self.paused
                    elif event.key == pygame.K_BACKSPACE:
                        notice, notice_left = "lap discarded", 1.5
                        self._start_lap()
                    elif event.key in (pygame.K_RETURN, pygame.K_KP_ENTER) and len(
                            self.recorder):
                        notice, notice_left = self._finish(False, True), 2.0
                        if self.saved < self.n_laps:
                            self._start_lap()
                if self.saved >= self.n_laps:
                    break
                message = None
                if self.paused:
                    message = "PAUSED (Space)"
                elif self.countdown_left > 0:
                    message = str(int(np.ceil(self.countdown_left)))
                    self.countdown_left -= self.dt
                    if self.countdown_left <= 0:
                        notice, notice_left = "GO!", 0.6
                else:
                    pressed = pygame.key.get_pressed()
                    action = keys_to_action(
                        pressed[pygame.K_LEFT] or pressed[pygame.K_a],
                        pressed[pygame.K_RIGHT] or pressed[pygame.K_d],
                        pressed[pygame.K_UP] or pressed[pygame.K_w],
                        pressed[pygame.K_DOWN] or pressed[pygame.K_s])
                    obs, reward, terminated, truncated, info = self.env.step(action)
                    self.recorder.add(action, obs, reward, info)
                    self.obs, self.info = obs, info
                    off = info["penalty"] > 0
                    self.excursions += int(off and not self.was_off)
                    self.was_off = off
                    if terminated or truncated:
                        notice, notice_left = self._finish(terminated, truncated), 2.0
                        if self.saved < self.n_laps:
                            self._start_lap()
                if notice_left > 0 and message is None:
                    message, notice_left = notice, notice_left - self.dt
                self._draw(window, message)
                clock.tick(self.fps)
        finally:
            pygame.display.quit()
        return self.saved


class _HelpFormatter(argparse.RawDescriptionHelpFormatter,
                     argparse.ArgumentDefaultsHelpFormatter):
    pass


def _parser() -> argparse.ArgumentParser:
    from lopal_envs.car.demonstrator import DRIVERS
    from lopal_envs.car.env import DEFAULT_TRACK

    keys = "\n".join(f"  {k:<22} {v}" for k, v in KEYS)
    parser = OneLineParser(
        prog="lopal-collect",
        description="Record demonstrations in lopal/CarTrack-v0, one .npz per lap, with "
                    "the scripted human-like driver or from the keyboard.",
        epilog=f"keys of the --keyboard window:\n{keys}\n\nEvery lap starts with a "
               "countdown; a finished lap (or the --max-steps limit) saves it.",
        formatter_class=_HelpFormatter)
    parser.add_argument("--out", type=folder_path, required=True, help="output folder")
    parser.add_argument("-n", "--num-demos", type=int, default=5, help="laps to record")
    parser.add_argument("--driver", default="mixed", choices=["mixed", *DRIVERS],
                        help="scripted driver profile; 'mixed' cycles through all of them")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the first lap; lap i uses seed + i (driver and start "
                             "noise)")
    parser.add_argument("--track", type=int, default=DEFAULT_TRACK,
                        help="seed of the generated track")
    parser.add_argument("--track-width", type=float, default=10.0, help="road width, m")
    parser.add_argument("--max-steps", type=int, default=None,
                        help="truncate a lap after this many steps (None: the env's limit)")
    parser.add_argument("--prefix", default="demo", help="file name prefix")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace existing files of the same names")
    parser.add_argument("--no-progress", action="store_true",
                        help="no progress bar (scripted laps)")
    parser.add_argument("--keyboard", action="store_true",
                        help="a person drives in a window (keys below; needs pygame: "
                             'pip install "lopal[teleop]")')
    parser.add_argument("--zoom", type=float, default=1.0, help="keyboard window zoom")
    parser.add_argument("--countdown", type=float, default=3.0,
                        help="seconds of countdown before each keyboard lap")
    return parser


def _nearest_existing(path: Path) -> Path:
    path = path.absolute()
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def _check_args(parser, args) -> None:
    """Every bad argument is a one-line usage error before anything is written."""
    if args.num_demos < 1:
        parser.error(f"--num-demos must be >= 1, got {args.num_demos}")
    if args.seed < 0:
        parser.error(f"--seed must be >= 0 (lap i uses seed + i), got {args.seed}")
    if args.track < 0:
        parser.error(f"--track must be a track seed >= 0, got {args.track}")
    if args.max_steps is not None and args.max_steps < 1:
        parser.error(f"--max-steps must be >= 1, got {args.max_steps}")
    if not (np.isfinite(args.track_width) and args.track_width > 0):
        parser.error(f"--track-width must be a positive number, got {args.track_width}")
    if not (np.isfinite(args.zoom) and 0.5 <= args.zoom <= 3):
        parser.error(f"--zoom must lie in [0.5, 3], got {args.zoom}")
    if not (np.isfinite(args.countdown) and 0 <= args.countdown <= 60):
        parser.error(f"--countdown must lie in [0, 60] s, got {args.countdown}")
    prefix = args.prefix
    if (not prefix or prefix in (".", "..") or "/" in prefix or os.sep in prefix
            or (os.altsep and os.altsep in prefix) or prefix.startswith(".")):
        parser.error(f"--prefix must be a plain file name (no folders, not starting with "
                     f"'.'), got {prefix!r}: files go into --out")
    if args.out.exists() and not args.out.is_dir():
        parser.error(f"--out {args.out} exists and is not a folder")
    parent = _nearest_existing(args.out)
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        parser.error(f"--out {args.out}: cannot write in {parent}")


@one_line_faults("lopal-collect", interrupted="every lap saved so far is kept")
def main(argv=None) -> int:
    """Entry point of ``lopal-collect``; returns the exit status."""
    parser = _parser()
    args = parser.parse_args(argv)
    _check_args(parser, args)
    paths = [args.out / f"{args.prefix}_{i:03d}.npz" for i in range(args.num_demos)]
    existing = [p for p in paths if p.exists()]
    if existing and not args.overwrite:
        parser.error(f"{existing[0]} exists (and {len(existing) - 1} more); "
                     "pass --overwrite or choose another --out / --prefix")

    import gymnasium as gym

    import lopal_envs  # noqa: F401  (registers the env ids)

    make_kw = dict(track=args.track, track_width=args.track_width)
    if args.max_steps is not None:
        make_kw["max_episode_steps"] = args.max_steps
    try:  # the env is built once, up front, so bad values fail before anything is written
        env = gym.make(ENV_ID, **make_kw)
    except ValueError as exc:
        parser.error(f"--track {args.track} / --track-width {args.track_width}: {exc}")
    try:
        if args.keyboard:
            return _collect_keyboard(parser, args, paths, env)
        return _collect_scripted(args, paths, env)
    finally:
        env.close()


def _summary(path, demo) -> str:
    return (f"{path}: {len(demo)} steps, {int(np.sum(demo.penalties > 0))} penalised, "
            f"lap {'complete' if demo.terminated else 'incomplete'}")


def _collect_scripted(args, paths, env) -> int:
    from tqdm import tqdm

    from lopal_envs.car.demonstrator import DRIVERS, record_demo

    names = list(DRIVERS)
    bar = tqdm(total=len(paths), desc="laps", unit="lap", disable=args.no_progress)
    try:
        for i, path in enumerate(paths):
            driver = names[i % len(names)] if args.driver == "mixed" else args.driver
            demo = record_demo(env, driver, args.seed + i)
            demo.save(path)
            bar.update(1)
            tqdm.write(_summary(path, demo))
    finally:
        bar.close()
    return 0


def _collect_keyboard(parser, args, paths, env) -> int:
    try:
        import pygame
    except ImportError:
        parser.error('--keyboard needs pygame: pip install "lopal[teleop]"')
    written = []

    def save(demo):
        path = paths[len(written)]
        demo.save(path)
        written.append(path)
        print(_summary(path, demo), flush=True)

    session = KeyboardSession(
        env, save, len(paths), args.seed,
        {"demonstrator": "keyboard", "track": args.track, "track_width": args.track_width,
         "env_kwargs": {"track": args.track, "track_width": args.track_width}},
        countdown=args.countdown, zoom=args.zoom)
    try:
        session.run()
    except pygame.error as exc:  # no display, ...
        print(f"lopal-collect: error: cannot open the keyboard window: {exc}",
              file=sys.stderr)
        return 1
    print(f"recorded {len(written)} of {len(paths)} laps into {args.out}")
    return 0 if written else 1


if __name__ == "__main__":
    sys.exit(main())
