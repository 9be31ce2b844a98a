"""Demonstrations as SB3 replay transitions, and the local-performance reward term.

The paper trains RLPD with local performance as a dense reward. Eq. 1's window is
centred (it needs the next ``q`` penalties), which an agent acting online does not
have, so the reward term here uses the *trailing* half of that window:
``l_t = 1 - mean(p[max(0, t - q) .. t])``. The same function scores the demonstrations
(:func:`shaped_rewards`) and the online env (:class:`LocalPerformanceReward`), so both
halves of every batch carry the same reward. The term added is ``weight * (l_t - 1)``:
zero on penalty-free steps, so it does not change the env's reward where the agent
drives cleanly, and a per-step bonus cannot reward dawdling.
"""

from __future__ import annotations

from collections import deque
from typing import Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lopal import Demonstration

__all__ = [
    "LocalPerformanceReward",
    "demos_to_transitions",
    "replay_rewards",
    "observation_statistics",
    "scale_actions",
    "shaped_rewards",
    "trailing_local_performance",
    "unscale_actions",
]


def trailing_local_performance(penalties, q: int) -> np.ndarray:
    """Causal local performance: eq. 1 with the window's future half left out.

    ``l[n] = 1 - mean(p[max(0, n - q) : n + 1])`` (0-based), i.e. eq. 1's average over
    the ``q`` previous penalties and the current one.

    Parameters
    ----------
    penalties : array_like, shape (N,)
        Penalties in [0, 1].
    q : int
        Half-window size, >= 0 (0: ``l = 1 - p``).

    Returns
    -------
    ndarray, shape (N,)
    """
    if isinstance(q, bool) or int(q) != q or q < 0:
        raise ValueError(f"q must be an integer >= 0, got {q!r}")
    p = np.asarray(penalties, dtype=np.float64)
    if p.ndim != 1:
        raise ValueError(f"penalties must have shape (N,), got {p.shape}")
    if not np.all(np.isfinite(p)) or np.any(p < 0) or np.any(p > 1):
        raise ValueError("penalties must be finite and lie in [0, 1]")
    idx = np.arange(p.size)
    lo = np.maximum(0, idx - int(q))
    cumulative = np.r_[0.0, np.cumsum(p)]
    return 1.0 - (cumulative[idx + 1] - cumulative[lo]) / (idx + 1 - lo)


def shaped_rewards(rewards, penalties, weight: float, q: int) -> np.ndarray:
    """``rewards + weight * (l - 1)`` with ``l`` from :func:`trailing_local_performance`.

    Parameters
    ----------
    rewards, penalties : array_like, shape (N,)
    weight : float
    q : int

    Returns
    -------
    ndarray, shape (N,)
    """
    rewards = np.asarray(rewards, dtype=np.float64)
    if weight == 0:
        return rewards.copy()
    return rewards + weight * (trailing_local_performance(penalties, q) - 1.0)


class LocalPerformanceReward(gym.Wrapper):
    """Add ``weight * (l_t - 1)`` to the env's reward, ``l_t`` from the last ``q + 1``
    penalties of the episode (``info["penalty"]``); see :func:`shaped_rewards`.

    Parameters
    ----------
    env : gymnasium.Env
        Its step ``info`` must carry ``penalty``.
    weight : float
        Weight of the local-performance term (>= 0).
    q : int
        Half-window size of the trailing window (>= 0).
    """

    def __init__(self, env: gym.Env, weight: float = 1.0, q: int = 0):
        super().__init__(env)
        if not np.isfinite(weight) or weight < 0:
            raise ValueError(f"weight must be a finite number >= 0, got {weight}")
        if isinstance(q, bool) or int(q) != q or q < 0:
            raise ValueError(f"q must be an integer >= 0, got {q!r}")
        self.weight = float(weight)
        self.q = int(q)
        self._window: deque[float] = deque(maxlen=self.q + 1)

    def reset(self, **kwargs):
        self._window.clear()
        return self.env.reset(**kwargs)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if "penalty" not in info:
            raise KeyError("LocalPerformanceReward needs info['penalty'] from the env's step")
        self._window.append(float(info["penalty"]))
        local_performance = 1.0 - sum(self._window) / len(self._window)
        return obs, float(reward) + self.weight * (local_performance - 1.0), terminated, truncated, info


def _bounds(action_space: spaces.Box) -> tuple[np.ndarray, np.ndarray]:
    if not isinstance(action_space, spaces.Box):
        raise TypeError(f"RLPD needs a Box action space, got {action_space}")
    low = action_space.low.astype(np.float64)
    high = action_space.high.astype(np.float64)
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
        raise ValueError(f"the action space must have finite bounds, got {action_space}")
    return low, high


def scale_actions(actions, action_space: spaces.Box) -> np.ndarray:
    """Map env actions to [-1, 1] the way SB3 stores them (``policy.scale_action``).

    Parameters
    ----------
    actions : array_like, shape (N, a)
    action_space : gymnasium.spaces.Box
        With finite bounds.

    Returns
    -------
    ndarray, shape (N, a)
        ``2 (a - low) / (high - low) - 1``.
    """
    low, high = _bounds(action_space)
    return 2.0 * (np.asarray(actions, dtype=np.float64) - low) / (high - low) - 1.0


def unscale_actions(scaled, action_space: spaces.Box) -> np.ndarray:
    """Inverse of :func:`scale_actions` (``policy.unscale_action``), shape (N, a)."""
    low, high = _bounds(action_space)
    return low + 0.5 * (np.asarray(scaled, dtype=np.float64) + 1.0) * (high - low)


def observation_statistics(demos: Sequence[Demonstration]) -> tuple[np.ndarray, np.ndarray]:
    """Per-dimension mean and standard deviation of the demonstrations' observations.

    For :class:`~lopal_baselines.rlpd.policies.StandardizedObservation`. A dimension
    that does not vary in the demos (std below ``1e-6 * (1 + |mean|)``) gets scale 1,
    so it is shifted but not blown up.

    Parameters
    ----------
    demos : sequence of Demonstration
        With ``observations (N + 1, o)``.

    Returns
    -------
    mean, scale : ndarray, shape (o,)
    """
    if len(demos) == 0 or any(d.observations is None for d in demos):
        raise ValueError("observation statistics need demonstrations with observations")
    obs = np.concatenate([np.asarray(d.observations, dtype=np.float64).reshape(len(d) + 1, -1)
                          for d in demos])
    if not np.all(np.isfinite(obs)):
        raise ValueError("demonstration observations must be finite")
    mean, std = obs.mean(axis=0), obs.std(axis=0)
    return mean, np.where(std > 1e-6 * (1.0 + np.abs(mean)), std, 1.0)


def _strip_module(env_id: str) -> str:
    # "lopal_envs:lopal/CarTrack-v0" names the same env as "lopal/CarTrack-v0".
    return env_id.split(":", 1)[-1]


def demos_to_transitions(demos: Sequence[Demonstration], observation_space: spaces.Box,
                         action_space: spaces.Box, *, lp_weight: float = 0.0, lp_window: int = 0,
                         env_id: str | None = None, names: Sequence[str] | None = None,
                         action_tolerance: float = 1e-6,
                         terminal_penalties: bool = False) -> dict[str, np.ndarray]:
    """Flatten demonstrations into replay transitions in SB3's conventions.

    Transition ``n`` of a demo is ``(o[n], scale(a[n]), r[n], o[n + 1], done)``; the
    last one uses the demo's true final observation ``o[N]``. ``done`` is 1 only on the
    last transition of a ``terminated`` demo: time-outs (``truncated``) and unfinished
    recordings bootstrap, as the official RLPD masks do. With ``terminal_penalties``
    every penalised transition is also terminal, as in an env that ends the episode at
    the first penalty (``CarTrack-v0(terminate_on_penalty=True)``).

    Parameters
    ----------
    demos : sequence of Demonstration
        Each needs ``actions (N, a)``, ``observations (N + 1, o)`` and ``rewards (N,)``.
    observation_space : gymnasium.spaces.Box
    action_space : gymnasium.spaces.Box
        Finite bounds; demo actions must lie inside (up to ``action_tolerance``
        relative to the range) and are clipped to it before scaling.
    lp_weight, lp_window : float, int
        Local-performance reward term (:func:`shaped_rewards`), the same as the
        online env's :class:`LocalPerformanceReward`.
    env_id : str, optional
        If given, demos recorded in another env are refused.
    names : sequence of str, optional
        One per demo (e.g. file names), used in error messages.
    terminal_penalties : bool
        Mark transitions with penalty > 0 as terminal (needs ``penalties``).

    Returns
    -------
    dict of ndarray
        ``observations (M, o)``, ``next_observations (M, o)`` in the observation
        space's dtype, ``actions (M, a)`` float32 in [-1, 1], ``rewards (M,)``,
        ``dones (M,)`` float32, with ``M = sum(N)``.

    Raises
    ------
    ValueError
        Naming the demo and the field: no demos, a missing field, wrong shapes,
        actions outside the action space, another env.
    """
    if len(demos) == 0:
        raise ValueError("RLPD needs at least one demonstration for its demo buffer")
    names = list(names) if names is not None else [f"demonstration {i}" for i in range(len(demos))]
    low, high = _bounds(action_space)
    obs_shape = observation_space.shape
    parts: dict[str, list[np.ndarray]] = {k: [] for k in
                                          ("observations", "next_observations", "actions",
                                           "rewards", "dones")}
    for demo, name in zip(demos, names, strict=True):
        for field in ("actions", "observations", "rewards"):
            if getattr(demo, field) is None:
                raise ValueError(f"{name}: field '{field}' is missing; RLPD needs transitions")
        if env_id is not None and demo.env_id is not None \
                and _strip_module(demo.env_id) != _strip_module(env_id):
            raise ValueError(f"{name}: field 'env_id' is {demo.env_id!r}, training env is {env_id!r}")
        n = len(demo)
        if demo.observations.shape[1:] != obs_shape:
            raise ValueError(f"{name}: field 'observations' has shape {demo.observations.shape}, "
                             f"expected ({n + 1}, {', '.join(map(str, obs_shape))})")
        if demo.actions.shape[1:] != action_space.shape:
            raise ValueError(f"{name}: field 'actions' has shape {demo.actions.shape}, expected "
                             f"({n}, {', '.join(map(str, action_space.shape))}) for {action_space}")
        slack = action_tolerance * (high - low)
        outside = np.any((demo.actions < low - slack) | (demo.actions > high + slack), axis=1)
        if np.any(outside):
            first = int(np.argmax(outside))
            raise ValueError(f"{name}: field 'actions' leaves the action space {action_space} "
                             f"(first at index {first}: {demo.actions[first]}); was it recorded "
                             "in another action mode?")
        dones = np.zeros(n, dtype=np.float32)
        dones[-1] = float(demo.terminated)
        if terminal_penalties:
            dones[np.asarray(demo.penalties) > 0] = 1.0
        parts["observations"].append(demo.observations[:-1])
        parts["next_observations"].append(demo.observations[1:])
        parts["actions"].append(scale_actions(np.clip(demo.actions, low, high), action_space))
        parts["rewards"].append(shaped_rewards(demo.rewards, demo.penalties, lp_weight, lp_window))
        parts["dones"].append(dones)
    out = {k: np.concatenate(v) for k, v in parts.items()}
    obs_dtype = observation_space.dtype
    out["observations"] = out["observations"].astype(obs_dtype)
    out["next_observations"] = out["next_observations"].astype(obs_dtype)
    out["actions"] = out["actions"].astype(np.float32)
    out["rewards"] = out["rewards"].astype(np.float32)
    return out


def replay_rewards(demo: Demonstration, env: gym.Env, name: str = "demonstration",
                   atol: float = 1e-9) -> Demonstration:
    """The demo with its rewards (and observations) those of ``env``, by replaying it.

    The demo's actions are stepped in ``env`` from ``env.reset(seed=demo.meta["seed"])``:
    a deterministic env retraces the demo exactly (checked on every pose), and its
    rewards then come from the training env's own reward function. RLPD needs that: both
    halves of every batch must carry the same reward, and a demo file records the reward
    of the env it was recorded in (the shipped car demos: ``reward="road"``; the RLPD
    runs documented in ``docs/baselines.md``: ``reward="legacy"``).

    Parameters
    ----------
    demo : Demonstration
        With ``actions`` and ``meta["seed"]`` (the reset seed it was recorded with).
    env : gymnasium.Env
        The training env's reward and dynamics, with no early termination (an episode
        that ends at its first penalty cannot replay the rest of a demo).
    name : str
        The demo's name in errors (its file).
    atol : float
        Largest pose difference (pose units) still counted as the same motion.

    Raises
    ------
    ValueError
        Naming the demo: no actions or seed, or the replay leaves the recorded motion
        (another track, other dynamics, or a demo that was not recorded in this env).
    """
    if demo.actions is None or "seed" not in demo.meta:
        raise ValueError(f"{name}: cannot be replayed (needs 'actions' and meta['seed'])")
    obs, _ = env.reset(seed=int(demo.meta["seed"]))
    observations, rewards = [np.asarray(obs, dtype=np.float64)], []
    for n, action in enumerate(demo.actions):
        obs, reward, terminated, truncated, info = env.step(
            np.asarray(action, dtype=env.action_space.dtype))
        if not np.allclose(info["pose"], demo.poses[n], rtol=0.0, atol=atol):
            raise ValueError(
                f"{name}: replayed in the training env it leaves the recorded motion at step "
                f"{n} ({info['pose']} vs {demo.poses[n]}): recorded on another track or "
                "env configuration?")
        observations.append(np.asarray(obs, dtype=np.float64))
        rewards.append(float(reward))
        if (terminated or truncated) and n + 1 < len(demo):
            raise ValueError(f"{name}: the training env ended the replay at step {n + 1} of "
                             f"{len(demo)}")
    return Demonstration(poses=demo.poses, penalties=demo.penalties, actions=demo.actions,
                         observations=np.array(observations), rewards=np.array(rewards),
                         terminated=demo.terminated, truncated=demo.truncated, dt=demo.dt,
                         env_id=demo.env_id,
                         meta={**demo.meta, "rewards": "replayed in the training env"})
