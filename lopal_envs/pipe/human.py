"""A person teaching the pipe task with the mouse, in the pipe env's window.

The person drags the robot's wrist handle in the PyBullet window
(``render_mode="human"``, :mod:`lopal_envs.pipe.viewer`). :class:`MouseUser` has the
interface of :class:`~lopal_envs.pipe.user.SimulatedUser` (``reset``, ``wrench``,
``correcting``), so its wrench takes exactly the simulated users' path: applied at the
handle behind the wrist force-torque sensor, sensed there (``info["wrench"]``), fed to
the autonomy arbitration (eq. 7-9) in shared autonomy.

The drag is a hand holding the handle: pressing the left button on the robot grabs it;
the mouse then moves a target point in the plane through the grabbed point that faces
the camera, and the hand pulls the handle towards it with a spring and a damper
(``F = k (target - handle) - d v_handle``, at most ``max_force``), holding the probe's
orientation of the moment it was grabbed with a rotational spring and damper. Release
the button and the hand lets go. A blue line shows the pull.

:func:`run_human_trial` runs one teaching trial (gravity compensation, or shared
autonomy with a :class:`lopal.shared_autonomy.SharedAutonomyPolicy`) with a countdown,
a heads-up display and :data:`KEYS`, and returns an ordinary :class:`lopal.Demonstration`.
``python -m lopal_envs.pipe.human --out trial.npz`` records one from the command line.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np

from lopal_envs._parser import OneLineParser
from lopal_envs.pipe.robot import HANDLE_OFFSET, quat_to_matrix
from lopal_envs.pipe.user import SimulatedUser

__all__ = ["KEYS", "MouseUser", "ParticipantQuit", "human_env", "main",
           "run_human_trial"]

ENV_ID = "lopal/PipeTrace-v0"
B3G_RETURN, B3G_BACKSPACE, ESCAPE = 65309, 65305, 27
# What the keys do, shown in the window and in --help. Mouse: drag the robot (left button).
KEYS = (
    ("space", "pause, resume"),
    ("r / Backspace", "discard the trial, restart it"),
    ("Enter", "end the trial now and keep it"),
    ("q / Esc", "quit (this trial is not kept)"),
)
_PAUSE, _RESTART, _SAVE, _QUIT = {ord(" ")}, {ord("r"), B3G_BACKSPACE}, {B3G_RETURN}, {
    ord("q"), ESCAPE}


class ParticipantQuit(Exception):
    """The person quit (key q / Esc, or closed the window): the trial is not kept."""


class MouseUser:
    """A person guiding the wrist handle by dragging it with the mouse.

    Parameters
    ----------
    stiffness, damping : float
        The hand's spring (N/m) towards the dragged target and damper (Ns/m) against
        the handle's velocity.
    max_force : float
        Strength (N).
    rot_stiffness, rot_damping, max_torque : float
        Nm/rad, Nms/rad and Nm of the hand holding the probe's orientation.
    max_reach : float
        The target stays within this distance (m) of where the handle was grabbed.

    Attributes
    ----------
    correcting : bool
        Whether the person holds the handle (the button is down on it).
    viewer : PipeViewer or None
        The window whose mouse this user reads (:meth:`attach`).
    """

    def __init__(self, stiffness: float = 400.0, damping: float = 50.0,
                 max_force: float = 40.0, rot_stiffness: float = 3.0,
                 rot_damping: float = 0.4, max_torque: float = 3.0, max_reach: float = 0.3):
        for name, value in (("stiffness", stiffness), ("damping", damping),
                            ("max_force", max_force), ("rot_stiffness", rot_stiffness),
                            ("rot_damping", rot_damping), ("max_torque", max_torque),
                            ("max_reach", max_reach)):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"MouseUser: {name} must be a finite number >= 0, got {value}")
        self.stiffness, self.damping, self.max_force = stiffness, damping, max_force
        self.rot_stiffness, self.rot_damping = rot_stiffness, rot_damping
        self.max_torque, self.max_reach = max_torque, max_reach
        self.viewer = None
        self.correcting = False
        self._grab = None

    def attach(self, viewer) -> None:
        """Read the mouse of ``viewer`` (``env.unwrapped.viewer``)."""
        self.viewer = viewer

    def reset(self, rng, pipe, dt: float, upright) -> None:
        """Start an episode: nobody holds the handle (SimulatedUser's signature)."""
        self.correcting = False
        self._grab = None
        self._pending = None
        if self.viewer is not None:
            self.viewer.mouse.clear()
            self.viewer.set_drag(None, None)

    # ------------------------------------------------------------------ mouse
    def _read_mouse(self, handle: np.ndarray, rotation: np.ndarray) -> None:
        viewer = self.viewer
        viewer.poll()
        while viewer.mouse:
            event = viewer.mouse.popleft()
            if event[0] == "press":
                _, origin, direction, forward, hit_robot, hit_point = event
                if hit_robot:  # a press on the robot grabs the handle
                    self._grab = {"point": np.asarray(hit_point), "normal": np.asarray(forward),
                                  "handle": handle.copy(), "rotation": rotation.copy(),
                                  "target": handle.copy()}
            elif event[0] == "move" and self._grab is not None:
                _, origin, direction, _ = event
                grab = self._grab
                along = float(direction @ grab["normal"])
                if abs(along) > 1e-6:
                    t = float((grab["point"] - origin) @ grab["normal"]) / along
                    shift = origin + t * direction - grab["point"]
                    norm = float(np.linalg.norm(shift))
                    if norm > self.max_reach:
                        shift *= self.max_reach / norm
                    grab["target"] = grab["handle"] + shift
            elif event[0] == "release":
                self._grab = None

    @property
    def target(self) -> np.ndarray | None:
        """Where the hand pulls the handle (world, m), None while not holding it."""
        return None if self._grab is None else self._grab["target"].copy()

    def wrench(self, position: np.ndarray, rotation: np.ndarray, twist: np.ndarray,
               compliance: float, speed_scale: float) -> np.ndarray:
        """The wrench the person applies at the handle (SimulatedUser's signature).

        Returns
        -------
        ndarray, shape (6,)
            Force (N) and torque (Nm), world frame; zeros while not holding the handle.
        """
        arm = rotation @ HANDLE_OFFSET
        handle = position + arm
        if self.viewer is not None:
            self._read_mouse(handle, rotation)
        grab = self._grab
        self.correcting = grab is not None
        if grab is None:
            if self.viewer is not None:
                self.viewer.set_drag(None, None)
            return np.zeros(6)
        velocity = twist[:3] + np.cross(twist[3:], arm)
        # the same strength limit as the simulated hands: the damper is served first
        force = SimulatedUser._saturate(self.stiffness * (grab["target"] - handle),
                                        -self.damping * velocity, self.max_force)
        torque = SimulatedUser._saturate(
            self.rot_stiffness * SimulatedUser._rotation_error(grab["rotation"], rotation),
            -self.rot_damping * twist[3:], self.max_torque)
        self.viewer.set_drag(handle, grab["target"])
        return np.concatenate([force, torque])


def human_env(**env_kwargs):
    """``lopal/PipeTrace-v0`` in its window with a :class:`MouseUser` attached.

    Parameters
    ----------
    **env_kwargs
        ``gym.make`` kwargs (``pipe``, ...); ``user`` and ``render_mode`` are set here.

    Returns
    -------
    env : gymnasium.Env
    user : MouseUser
    """
    import gymnasium as gym

    import lopal_envs  # noqa: F401  (registers the env ids)

    for key in ("user", "render_mode"):
        if key in env_kwargs:
            raise ValueError(f"human_env sets {key!r} itself")
    from lopal_envs.pipe.env import PipeTraceEnv

    user = MouseUser()
    limit = PipeTraceEnv.episode_steps_for(env_kwargs)  # 20 s
    env = gym.make(ENV_ID, user=user, render_mode="human", max_episode_steps=limit,
                   **env_kwargs)
    user.attach(env.unwrapped.viewer)
    return env, user


def _hud(mode: str, state: str, info: dict, steps: int, dt: float, user) -> list:
    """The heads-up lines: two that change, rounded, then the fixed help lines.

    Every changed line costs the viewer a drawn frame (see :mod:`~lopal_envs.pipe.viewer`),
    so the values are few and rounded.
    """
    led = info["led"]
    contact = info["contact"] > 0
    force = float(np.linalg.norm(info["wrench"][:3]))
    colour = {"red": (0.85, 0.05, 0.05), "green": (0.0, 0.45, 0.0)}.get(led, (0.1, 0.1, 0.1))
    return [
        (f"{mode}: {state}   progress {100 * info['progress']:3.0f} %   "
         f"{int(steps * dt):3d} s", (0.05, 0.05, 0.4)),
        (f"probe {'ON' if contact else 'OFF'} the pipe   LED {led}   robot stiffness "
         f"{10 * round(10 * info['compliance']):3d} %   your force {5 * round(force / 5):2d} N"
         + ("  (holding)" if user.correcting else ""), colour),
        "drag the robot with the left mouse button (the red LED: the robot asks for help)",
        "   ".join(f"{k}: {v}" for k, v in KEYS[:2]),
        "   ".join(f"{k}: {v}" for k, v in KEYS[2:]),
    ]


def run_human_trial(env, policy=None, *, seed: int | None = None,
                    max_steps: int | None = None, countdown: float = 3.0,
                    mode: str | None = None, meta: dict | None = None,
                    on_reset: Callable | None = None, on_step: Callable | None = None):
    """One teaching trial by a person in the pipe env's window.

    Parameters
    ----------
    env : gymnasium.Env
        From :func:`human_env` (``render_mode="human"``, a :class:`MouseUser`).
    policy : SharedAutonomyPolicy or None
        None: gravity compensation (the person traces alone). Otherwise shared autonomy
        executing the policy's DS (see
        :func:`lopal_envs.rollout.shared_autonomy_controller`); build it as
        for simulated participants, e.g. ``SharedAutonomyPolicy(model.policy(),
        speed_feedback=True, substeps=10, **arbitration)``.
    seed : int, optional
        ``env.reset`` seed (a restarted trial uses it again).
    max_steps : int, optional
        End (truncate) the trial after this many steps; the env's limit otherwise.
    countdown : float
        Seconds shown before the robot starts (the person can take the mouse).
    mode : str, optional
        Name of the teaching mode, shown and recorded (default ``"gc"`` or ``"shared"``).
    meta : dict, optional
        Added to the demonstration's ``meta``.
    on_reset : callable, optional
        ``on_reset(observation, info)`` at the start of every attempt (a restart
        begins a new one: per-step records kept by the caller start over).
    on_step : callable, optional
        ``on_step(observation, reward, terminated, truncated, info)`` after every step,
        as for :func:`lopal_envs.rollout.rollout`.

    Returns
    -------
    Demonstration
        As :func:`lopal_envs.rollout.rollout` records it (poses, penalties, actions,
        observations, rewards, ``terminated`` at the pipe's end, ``truncated`` when ended
        early), with ``meta``: ``demonstrator``, ``mode``, ``seed``, ``pipe``,
        ``camera`` (the window's view), ``user_energy``, ``user_peak_force``,
        ``user_correction_time``, plus ``meta``.

    Raises
    ------
    ParticipantQuit
        The person pressed q / Esc or closed the window.
    """
    unwrapped = env.unwrapped
    viewer, user = unwrapped.viewer, unwrapped.user
    if viewer is None or not isinstance(user, MouseUser):
        raise ValueError("run_human_trial needs the env of human_env() (render_mode='human' "
                         "and a MouseUser)")
    mode = mode or ("gc" if policy is None else "shared")
    viewer.wait_ready()
    attempt = None
    while attempt is None:  # a restart begins a new attempt
        attempt = _attempt(env, policy, seed=seed, max_steps=max_steps, countdown=countdown,
                           mode=mode, on_reset=on_reset, on_step=on_step)
    viewer.set_hud(_hud(mode, "done", attempt.info, len(attempt.actions), unwrapped.dt, user))
    return attempt.demonstration(unwrapped, mode, seed, meta)


class _Attempt:
    """What one attempt of a trial has recorded, step by step."""

    def __init__(self, observation, info: dict):
        self.observations = [np.asarray(observation, dtype=np.float64)]
        self.poses, self.penalties, self.actions, self.rewards = [], [], [], []
        self.info = info
        self.terminated = self.truncated = False

    def record(self, action, observation, reward, terminated, truncated, info) -> None:
        """Add one step."""
        self.observations.append(np.asarray(observation, dtype=np.float64))
        self.actions.append(np.asarray(action, dtype=np.float64).ravel())
        self.rewards.append(float(reward))
        self.poses.append(np.asarray(info["pose"], dtype=np.float64))
        self.penalties.append(float(info["penalty"]))
        self.terminated, self.truncated, self.info = terminated, truncated, info

    def demonstration(self, unwrapped, mode: str, seed: int | None, meta: dict | None):
        """The attempt as a :class:`~lopal.Demonstration` (see :func:`run_human_trial`)."""
        from lopal import Demonstration

        info = self.info
        user_meta = {k: float(info[k]) for k in ("user_energy", "user_peak_force",
                                                 "user_correction_time")}
        return Demonstration(
            poses=np.array(self.poses), penalties=np.array(self.penalties),
            actions=np.array(self.actions), observations=np.array(self.observations),
            rewards=np.array(self.rewards), terminated=bool(self.terminated),
            truncated=bool(self.truncated), dt=unwrapped.dt, env_id=ENV_ID,
            meta={"demonstrator": "human (mouse)", "mode": mode, "seed": seed,
                  "pipe": unwrapped.pipe_seed, "camera": dict(unwrapped.viewer.camera_pose),
                  **user_meta, **(meta or {})})


def _attempt(env, policy, *, seed: int | None, max_steps: int | None, countdown: float,
             mode: str, on_reset: Callable | None, on_step: Callable | None
             ) -> _Attempt | None:
    """Run one attempt of :func:`run_human_trial` (same arguments) until it ends.

    Returns None when the person restarts it (r / Backspace); the keys are read between
    steps, and the robot stands still during the countdown and while paused.
    """
    from lopal_envs.rollout import shared_autonomy_controller

    unwrapped = env.unwrapped
    viewer, user, dt = unwrapped.viewer, unwrapped.user, unwrapped.dt
    obs, info = env.reset(seed=seed)
    if on_reset is not None:
        on_reset(obs, info)
    controller = shared_autonomy_controller(env, policy)
    attempt = _Attempt(obs, info)
    paused = False
    start = time.monotonic() + countdown
    viewer.take_keys()  # keys pressed before the start do not count
    while not (attempt.terminated or attempt.truncated):
        keys = set(viewer.take_keys())
        if viewer.closed or keys & _QUIT:
            raise ParticipantQuit("the participant quit")
        if keys & _RESTART:
            return None
        if keys & _SAVE and attempt.actions:
            attempt.truncated = True
            break
        if keys & _PAUSE and time.monotonic() >= start:
            paused = not paused
        waiting = start - time.monotonic()
        if waiting > 0 or paused:
            state = f"starts in {math.ceil(waiting)}" if waiting > 0 else "PAUSED (space)"
            viewer.set_hud(_hud(mode, state, info, len(attempt.actions), dt, user))
            time.sleep(0.02)
            continue
        action = controller(obs, info)
        obs, reward, terminated, truncated, info = env.step(action)
        if max_steps is not None and len(attempt.actions) + 1 >= max_steps:
            truncated = True
        attempt.record(action, obs, reward, terminated, truncated, info)
        if on_step is not None:
            on_step(obs, reward, terminated, truncated, info)
        if len(attempt.actions) % 25 == 0:  # the viewer draws it at HUD_RATE at most
            viewer.set_hud(_hud(mode, "recording", info, len(attempt.actions), dt, user))
    return attempt


# ---------------------------------------------------------------------- command line
def _parser() -> argparse.ArgumentParser:
    keys = "\n".join(f"  {k:<16} {v}" for k, v in KEYS)
    parser = OneLineParser(
        prog="python -m lopal_envs.pipe.human",
        description="Record one pipe-tracing demonstration by dragging the robot with the "
                    "mouse in lopal/PipeTrace-v0's window: in gravity compensation, or in "
                    "shared autonomy with a method fitted on --demos.",
        epilog=f"mouse: press the left button on the robot and drag: the hand pulls the "
               f"wrist handle towards the pointer.\nkeys (in the window):\n{keys}",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, required=True, help="the .npz to write")
    parser.add_argument("--pipe", type=int, default=0, help="pipe seed")
    parser.add_argument("--method", default="none",
                        help="'none': gravity compensation; a method name (gmr, p-gmr, "
                             "lp-gmr+i, ...): shared autonomy executing it")
    parser.add_argument("--demos", default=None,
                        help="demonstrations to fit --method on (default: the shipped "
                             "set 0)")
    parser.add_argument("--no-led", action="store_true",
                        help="shared autonomy without the speed feedback (LED)")
    parser.add_argument("--seed", type=int, default=0, help="env reset seed")
    parser.add_argument("--max-steps", type=int, default=None, help="end after N steps")
    parser.add_argument("--countdown", type=float, default=3.0, help="seconds before start")
    parser.add_argument("--overwrite", action="store_true", help="replace --out")
    return parser


def main(argv=None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if args.out.suffix != ".npz":
        parser.error(f"--out must end in .npz, got {args.out}")
    if args.out.exists() and not args.overwrite:
        parser.error(f"--out {args.out} exists; pass --overwrite")
    if args.seed < 0 or args.pipe < 0:
        parser.error("--seed and --pipe must be >= 0")
    if args.max_steps is not None and args.max_steps < 1:
        parser.error(f"--max-steps must be >= 1, got {args.max_steps}")
    if not (math.isfinite(args.countdown) and 0 <= args.countdown <= 60):
        parser.error(f"--countdown must lie in [0, 60] s, got {args.countdown}")
    policy = None
    if args.method != "none":
        import lopal
        from lopal.shared_autonomy import SharedAutonomyPolicy
        from lopal_envs import default_demos

        if args.demos is None:
            demos = [d for d in default_demos(ENV_ID) if d.meta.get("set") == 0]
        else:
            try:
                demos = lopal.load_demos(args.demos)
            except (OSError, ValueError) as exc:
                parser.error(f"--demos {args.demos}: {exc}")
        try:
            model = lopal.fit(demos, args.method)
        except (KeyError, ValueError) as exc:
            parser.error(f"--method {args.method}: {exc}")
        policy = SharedAutonomyPolicy(model.policy(), speed_feedback=not args.no_led,
                                      substeps=10)
    try:
        env, _ = human_env(pipe=args.pipe)
    except (RuntimeError, ValueError) as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 1
    try:
        viewer = env.unwrapped.viewer
        env.reset(seed=args.seed)  # while the window opens
        viewer.wait_ready()
        tip, quat = env.unwrapped.robot.tip_pose()
        x, y = viewer.pixel(tip + quat_to_matrix(quat) @ HANDLE_OFFSET)
        print(f"window open; the wrist handle is at window pixel ({x}, {y})", flush=True)
        attempts = {"begun": 0, "said": 0}

        def count_attempt(*_):
            attempts["begun"] += 1

        def say_recording(*_):  # at an attempt's first step: its countdown is over
            if attempts["said"] < attempts["begun"]:
                attempts["said"] = attempts["begun"]
                print(f"attempt {attempts['said']}: recording", flush=True)

        demo = run_human_trial(env, policy, seed=args.seed, max_steps=args.max_steps,
                               countdown=args.countdown,
                               mode="gc" if policy is None else f"shared {args.method}",
                               on_reset=count_attempt, on_step=say_recording)
    except ParticipantQuit:
        print("quit: nothing written")
        return 1
    except RuntimeError as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 1
    finally:
        env.close()
    demo.save(args.out)
    print(f"{args.out}: {len(demo)} steps, {int(np.sum(demo.penalties > 0))} without "
          f"contact, progress {demo.observations[-1, -1]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
