"""Run a controller in an env and record the episode as a :class:`lopal.Demonstration`."""

from __future__ import annotations

from typing import Callable

import numpy as np

from lopal import Demonstration
from lopal_envs.fingerprint import platform_fingerprint

__all__ = ["rollout", "shared_autonomy_controller", "twist_controller"]


def rollout(env, controller: Callable[[np.ndarray, dict], np.ndarray], *, seed=None,
            max_steps: int | None = None, options: dict | None = None,
            meta: dict | None = None, on_reset: Callable | None = None,
            on_step: Callable | None = None) -> Demonstration:
    """Run one episode of ``controller(observation, info) -> action`` in ``env``.

    Parameters
    ----------
    env : gymnasium.Env
        Its ``info`` must carry ``pose`` and ``penalty``.
    controller : callable
        Called before every step with the current observation and info.
    seed : int, optional
        Passed to ``env.reset``.
    max_steps : int, optional
        Stop (truncate) after this many steps even if the env's limit is larger.
    on_reset : callable, optional
        ``on_reset(observation, info)`` after the reset, before the first step.
    on_step : callable, optional
        ``on_step(observation, reward, terminated, truncated, info)`` after every step
        (progress bars, live plots).

    Returns
    -------
    Demonstration
        ``poses (N, d)`` and ``penalties (N,)`` are the pose and penalty *after* each
        action, ``quality (N,)`` likewise where the env's info has ``"quality"`` (else
        None); ``observations (N + 1, o)`` include the initial one. ``meta`` holds the
        reset ``seed``, the ``platform`` (:func:`lopal_envs.fingerprint.platform_fingerprint`)
        and ``meta``.
    """
    obs, info = env.reset(seed=seed, options=options)
    if on_reset is not None:
        on_reset(obs, info)
    observations = [np.asarray(obs, dtype=np.float64)]
    poses, penalties, quality, actions, rewards = [], [], [], [], []
    terminated = truncated = False
    step = 0
    while not (terminated or truncated):
        action = controller(obs, info)
        obs, reward, terminated, truncated, info = env.step(action)
        step += 1
        if max_steps is not None and step >= max_steps:
            truncated = True
        observations.append(np.asarray(obs, dtype=np.float64))
        actions.append(np.asarray(action, dtype=np.float64).ravel())
        rewards.append(float(reward))
        poses.append(np.asarray(info["pose"], dtype=np.float64))
        penalties.append(float(info["penalty"]))
        if "quality" in info:
            quality.append(float(info["quality"]))
        if on_step is not None:
            on_step(obs, reward, terminated, truncated, info)
    spec = getattr(env, "spec", None)
    dt = getattr(env.unwrapped, "dt", None)
    return Demonstration(
        poses=np.array(poses), penalties=np.array(penalties),
        quality=np.array(quality) if quality else None, actions=np.array(actions),
        observations=np.array(observations), rewards=np.array(rewards),
        terminated=bool(terminated), truncated=bool(truncated), dt=dt,
        env_id=spec.id if spec is not None else None,
        # the reset seed makes the episode replayable (relabelling its rewards, videos);
        # the platform tells whether a replay should agree to the bit
        meta={**({"seed": int(seed)} if seed is not None else {}),
              "platform": platform_fingerprint(), **(meta or {})},
    )


def twist_controller(env, policy) -> Callable[[np.ndarray, dict], np.ndarray]:
    """Wrap a LOPAL-style ``policy`` for :func:`rollout`.

    ``policy.action_mode == "twist"``: ``policy.act(pose)`` gives a desired twist in
    physical units, turned into an action by ``env.unwrapped.twist_to_action`` (the env
    must be in its velocity action mode). ``"raw"``: ``policy.act(pose, observation)``
    returns the env action itself.
    """
    mode = getattr(policy, "action_mode", "twist")
    unwrapped = env.unwrapped
    policy.reset()

    if mode == "raw":
        def controller(obs, info):
            return policy.act(info["pose"], obs)
    elif mode == "twist":
        def controller(obs, info):
            twist = policy.act(info["pose"])
            return unwrapped.twist_to_action(twist, speed_scale=policy.speed_scale)
    else:
        raise ValueError(f"unknown policy action_mode '{mode}'")
    return controller


def shared_autonomy_controller(env, policy=None):
    """Controller (``controller(obs, info) -> action``) of one teaching trial.

    ``policy=None``: gravity compensation (compliance 0: the robot does not move by
    itself, the person traces the pipe). A
    :class:`~lopal.shared_autonomy.SharedAutonomyPolicy`: its DS drives the robot, the
    sensed wrench (``info["wrench"]``) sets the compliance ``1 - alpha_h`` (eq. 7-9),
    and its speed scale (eq. 6) reaches the LED when the policy has ``speed_feedback``.
    """
    unwrapped = env.unwrapped
    if policy is None:
        still = np.zeros(6)

        def gravity_compensation(obs, info):
            return unwrapped.twist_to_action(still, compliance=0.0)
        return gravity_compensation
    policy.reset()

    def shared(obs, info):
        twist = policy.act(info["pose"], info["wrench"])
        return unwrapped.twist_to_action(twist, speed_scale=policy.speed_scale,
                                         compliance=policy.compliance)
    return shared
