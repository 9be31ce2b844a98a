"""``lopal-collect``: record car demonstrations, scripted or from a person at the keyboard.

Each lap is saved as ``OUT/PREFIX_###.npz`` (a :class:`lopal.Demonstration`) as soon as
it ends, atomically, so an interrupted session keeps every finished lap.

Examples::

    lopal-collect --out demos -n 10 --driver mixed --seed 100
    lopal-collect --out my_laps -n 3 --keyboard       # arrows: steer, gas, brake
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

__all__ = ["KeyboardRecorder", "keyboard_keys_to_action", "main"]

ENV_ID = "lopal/CarTrack-v0"


def keyboard_keys_to_action() -> dict:
    """Arrow keys (and WASD) to raw car actions, for :func:`gymnasium.utils.play.play`.

    Left / right steer fully (-1 / +1), up is gas (throttle 1), down is brake (0.8, as
    CarRacing's keyboard mapping); every combination of one steering key with gas or
    brake is mapped too.
    """
    import pygame

    steer = {"left": (pygame.K_LEFT, ord("a")), "right": (pygame.K_RIGHT, ord("d"))}
    pedal = {"gas": (pygame.K_UP, ord("w")), "brake": (pygame.K_DOWN, ord("s"))}
    values = {"left": -1.0, "right": 1.0}
    mapping = {}
    for layout in (0, 1):  # arrows, then WASD
        for s_name, s_keys in [(None, None), *steer.items()]:
            for p_name, p_keys in [(None, None), *pedal.items()]:
                keys = tuple(k[layout] for k in (s_keys, p_keys) if k is not None)
                if not keys:
                    continue
                action = np.array([values.get(s_name, 0.0), 1.0 if p_name == "gas" else 0.0,
                                   0.8 if p_name == "brake" else 0.0], dtype=np.float32)
                mapping[keys] = action
    return mapping


class _Finished(Exception):
    """Raised from the play callback once enough laps are recorded."""


class KeyboardRecorder:
    """A :func:`gymnasium.utils.play.play` callback that turns laps into demonstrations.

    Parameters
    ----------
    save : callable
        ``save(demo)``, called at the end of every lap.
    n_demos : int
        Stop play after this many laps.
    dt : float
    meta : dict
        Copied into every demonstration's ``meta``.
    """

    def __init__(self, save, n_demos: int, dt: float, meta: dict):
        self.save = save
        self.n_demos = n_demos
        self.dt = dt
        self.meta = meta
        self.count = 0
        self._clear()

    def _clear(self):
        self._obs, self._poses, self._penalties, self._actions, self._rewards = [], [], [], [], []

    def __call__(self, obs_t, obs_tp1, action, reward, terminated, truncated, info):
        from lopal import Demonstration

        if isinstance(obs_t, tuple):  # play() hands over reset's (obs, info) first
            obs_t = obs_t[0]
        if not self._obs:
            self._obs.append(np.asarray(obs_t, dtype=np.float64))
        self._obs.append(np.asarray(obs_tp1, dtype=np.float64))
        self._actions.append(np.asarray(action, dtype=np.float64).ravel())
        self._rewards.append(float(reward))
        self._poses.append(np.asarray(info["pose"], dtype=np.float64))
        self._penalties.append(float(info["penalty"]))
        if terminated or truncated:
            demo = Demonstration(
                poses=np.array(self._poses), penalties=np.array(self._penalties),
                actions=np.array(self._actions), observations=np.array(self._obs),
                rewards=np.array(self._rewards), terminated=bool(terminated),
                truncated=bool(truncated), dt=self.dt, env_id=ENV_ID, meta=dict(self.meta))
            self._clear()
            self.save(demo)
            self.count += 1
            if self.count >= self.n_demos:
                raise _Finished


def _parser() -> argparse.ArgumentParser:
    from lopal_envs.car.demonstrator import DRIVERS
    from lopal_envs.car.env import DEFAULT_TRACK

    parser = argparse.ArgumentParser(
        prog="lopal-collect",
        description="Record demonstrations in lopal/CarTrack-v0, one .npz per lap, with "
                    "the scripted human-like driver or from the keyboard.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--out", type=Path, required=True, help="output folder")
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
    parser.add_argument("--keyboard", action="store_true",
                        help="a person drives with the arrow keys (or WASD): "
                             "left/right steer, up gas, down brake; Esc quits")
    parser.add_argument("--zoom", type=float, default=1.0, help="keyboard window zoom")
    return parser


def main(argv=None) -> int:
    """Entry point of ``lopal-collect``; returns the exit status."""
    parser = _parser()
    args = parser.parse_args(argv)
    if args.num_demos < 1:
        parser.error(f"--num-demos must be >= 1, got {args.num_demos}")
    if args.max_steps is not None and args.max_steps < 1:
        parser.error(f"--max-steps must be >= 1, got {args.max_steps}")
    if args.track_width <= 0:
        parser.error(f"--track-width must be positive, got {args.track_width}")
    paths = [args.out / f"{args.prefix}_{i:03d}.npz" for i in range(args.num_demos)]
    existing = [p for p in paths if p.exists()]
    if existing and not args.overwrite:
        parser.error(f"{existing[0]} exists (and {len(existing) - 1} more); "
                     "pass --overwrite or choose another --out / --prefix")

    import lopal_envs  # noqa: F401  (registers the env ids)

    make_kw = dict(track=args.track, track_width=args.track_width)
    if args.max_steps is not None:
        make_kw["max_episode_steps"] = args.max_steps
    args.out.mkdir(parents=True, exist_ok=True)

    if args.keyboard:
        return _collect_keyboard(args, paths, make_kw)
    return _collect_scripted(args, paths, make_kw)


def _summary(path, demo) -> str:
    return (f"{path}: {len(demo)} steps, {int(np.sum(demo.penalties > 0))} penalised, "
            f"lap {'complete' if demo.terminated else 'incomplete'}")


def _collect_scripted(args, paths, make_kw) -> int:
    import gymnasium as gym
    from tqdm import tqdm

    from lopal_envs.car.demonstrator import DRIVERS, record_demo

    env = gym.make(ENV_ID, **make_kw)
    names = list(DRIVERS)
    bar = tqdm(total=len(paths), desc="laps", unit="lap")
    try:
        for i, path in enumerate(paths):
            driver = names[i % len(names)] if args.driver == "mixed" else args.driver
            demo = record_demo(env, driver, args.seed + i)
            demo.save(path)
            bar.update(1)
            tqdm.write(_summary(path, demo))
    finally:
        bar.close()
        env.close()
    return 0


def _collect_keyboard(args, paths, make_kw) -> int:
    import gymnasium as gym
    from gymnasium.error import DependencyNotInstalled

    try:
        import pygame
        from gymnasium.utils.play import play
    except ImportError as exc:
        raise DependencyNotInstalled(
            'keyboard collection needs pygame: pip install "lopal[teleop]"') from exc

    env = gym.make(ENV_ID, render_mode="rgb_array", **make_kw)
    written = []

    def save(demo):
        path = paths[len(written)]
        demo.save(path)
        written.append(path)
        print(_summary(path, demo), flush=True)

    recorder = KeyboardRecorder(save, len(paths), env.unwrapped.dt,
                                {"demonstrator": "keyboard", "seed": args.seed,
                                 "track": args.track})
    try:
        play(env, keys_to_action=keyboard_keys_to_action(),
             noop=np.zeros(3, dtype=np.float32), seed=args.seed, zoom=args.zoom,
             callback=recorder)
    except _Finished:
        pass
    finally:
        pygame.quit()
        env.close()
    print(f"recorded {len(written)} of {len(paths)} laps into {args.out}")
    return 0 if written else 1


if __name__ == "__main__":
    sys.exit(main())
