"""RLPD's symmetric sampling: every batch is half demonstrations, half online data."""

from __future__ import annotations

import os
from typing import Sequence

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize

from lopal import Demonstration
from lopal_baselines.rlpd.demos import demos_to_transitions

__all__ = ["DemoReplayBuffer"]


class DemoReplayBuffer(ReplayBuffer):
    """SB3 ``ReplayBuffer`` for the online data plus a fixed buffer of demo transitions.

    ``sample(batch_size)`` draws ``batch_size // 2`` transitions uniformly from the
    demonstrations and the rest from the online data (RLPD's symmetric sampling), demo
    rows first. Pass it to SB3 as
    ``replay_buffer_class=DemoReplayBuffer, replay_buffer_kwargs=dict(demo_paths=...)``:
    the kwargs hold file paths, not arrays, so ``model.save()`` stays small.

    Parameters
    ----------
    buffer_size, observation_space, action_space, device, n_envs,
    optimize_memory_usage, handle_timeout_termination
        As ``ReplayBuffer`` (sized for the online data only); ``optimize_memory_usage``
        is not supported.
    demo_paths : sequence of path-like
        ``.npz`` demonstrations (see :class:`lopal.Demonstration`), loaded once here.
    lp_weight, lp_window : float, int
        Local-performance reward term added to the demo rewards; must equal the online
        env's :class:`~lopal_baselines.rlpd.demos.LocalPerformanceReward`.
    env_id : str, optional
        Refuse demos recorded in another env.
    terminal_penalties : bool
        Penalised demo transitions are terminal, for an online env that ends episodes
        at the first penalty (see :func:`~lopal_baselines.rlpd.demos.demos_to_transitions`).
    demos : sequence of Demonstration, optional
        In-memory demonstrations used in addition to ``demo_paths`` (tests, notebooks).
        Passed through ``replay_buffer_kwargs`` they are pickled into ``model.save()``;
        ``lopal-train-rlpd`` passes paths only.

    Attributes
    ----------
    demo_observations, demo_next_observations : ndarray, shape (M, o)
    demo_actions : ndarray, shape (M, a)
        Scaled to [-1, 1] like SB3's stored actions.
    demo_rewards, demo_dones : ndarray, shape (M,)
    """

    def __init__(self, buffer_size: int, observation_space: spaces.Space,
                 action_space: spaces.Box, device: th.device | str = "auto", n_envs: int = 1,
                 optimize_memory_usage: bool = False, handle_timeout_termination: bool = True,
                 demo_paths: Sequence[str | os.PathLike] = (), lp_weight: float = 0.0,
                 lp_window: int = 0, env_id: str | None = None,
                 demos: Sequence[Demonstration] = (), terminal_penalties: bool = False):
        if optimize_memory_usage:
            raise ValueError("DemoReplayBuffer does not support optimize_memory_usage=True")
        super().__init__(buffer_size, observation_space, action_space, device=device,
                         n_envs=n_envs, optimize_memory_usage=optimize_memory_usage,
                         handle_timeout_termination=handle_timeout_termination)
        paths = [str(p) for p in demo_paths]
        loaded = [Demonstration.load(p) for p in paths]
        names = paths + [f"in-memory demonstration {i}" for i in range(len(demos))]
        demo = demos_to_transitions([*loaded, *demos], observation_space, action_space,
                                    lp_weight=lp_weight, lp_window=lp_window, env_id=env_id,
                                    names=names, terminal_penalties=terminal_penalties)
        self.demo_observations = demo["observations"]
        self.demo_next_observations = demo["next_observations"]
        self.demo_actions = demo["actions"]
        self.demo_rewards = demo["rewards"]
        self.demo_dones = demo["dones"]

    @property
    def n_demo_transitions(self) -> int:
        """Number of demo transitions M."""
        return int(self.demo_rewards.shape[0])

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> ReplayBufferSamples:
        """Draw ``batch_size // 2`` demo and ``batch_size - batch_size // 2`` online transitions.

        Returns
        -------
        ReplayBufferSamples
            ``observations (B, o)``, ``actions (B, a)``, ``next_observations (B, o)``,
            ``dones (B, 1)`` (terminals only, time-outs excluded), ``rewards (B, 1)``;
            the demo rows come first.
        """
        batches = self.sample_minibatches(1, batch_size, env)
        return ReplayBufferSamples(*(field[0] for field in batches[:5]))

    def sample_minibatches(self, n_batches: int, batch_size: int,
                           env: VecNormalize | None = None) -> ReplayBufferSamples:
        """``n_batches`` minibatches at once, the same as ``n_batches`` calls of :meth:`sample`.

        The indices are drawn in the order of successive :meth:`sample` calls (SB3's online
        rows and env indices, then the demo rows, per minibatch), so the batches are
        identical; the rows are then gathered in one pass per field into one tensor
        (RLPD's 20 critic minibatches per env step spend most of a per-call sampling
        on Python and small-array overhead).

        Returns
        -------
        ReplayBufferSamples
            Fields of shape ``(n_batches, B, ...)`` as in :meth:`sample`; minibatch ``k``
            is ``field[k]``.
        """
        if self.size() == 0:
            raise RuntimeError("the online buffer is empty: collect steps before sampling")
        n_demo = batch_size // 2
        n_online = batch_size - n_demo
        upper = self.buffer_size if self.full else self.pos
        online = np.empty((n_batches, n_online), dtype=np.int64)
        env_indices = np.empty((n_batches, n_online), dtype=np.int64)
        demo = np.empty((n_batches, n_demo), dtype=np.int64)
        # SB3's buffers draw from numpy's global RNG (seeded by set_random_seed): so do we.
        for k in range(n_batches):
            online[k] = np.random.randint(0, upper, size=n_online)  # noqa: NPY002
            env_indices[k] = np.random.randint(0, self.n_envs, size=n_online)  # noqa: NPY002
            demo[k] = np.random.randint(0, self.n_demo_transitions, size=n_demo)  # noqa: NPY002

        def gather(demo_values, online_values):
            """Rows of one field: demo rows first in each minibatch, then the online ones."""
            out = np.empty((n_batches, batch_size, *demo_values.shape[1:]),
                           dtype=np.result_type(demo_values, online_values))
            out[:, :n_demo] = demo_values[demo]
            out[:, n_demo:] = online_values
            return out

        def rows(values):
            return values[online, env_indices]

        fields = (
            self._normalize_obs(gather(self.demo_observations, rows(self.observations)), env),
            gather(self.demo_actions, rows(self.actions)),
            self._normalize_obs(gather(self.demo_next_observations, rows(self.next_observations)),
                                env),
            # as SB3: time-outs are not terminals
            gather(self.demo_dones, rows(self.dones) * (1 - rows(self.timeouts)))[..., None],
            self._normalize_reward(gather(self.demo_rewards, rows(self.rewards))[..., None], env),
        )
        return ReplayBufferSamples(*(self.to_torch(f, copy=False) for f in fields))

    # Checkpoints store only the filled part of the online arrays (a pickled 1e6-row
    # buffer would be mostly zeros) and the demo arrays, as plain arrays.
    _ONLINE = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")
    _DEMO = ("demo_observations", "demo_next_observations", "demo_actions", "demo_rewards",
             "demo_dones")

    def state_arrays(self) -> dict[str, np.ndarray]:
        """Content of both buffers as plain arrays (for ``np.savez``)."""
        filled = self.buffer_size if self.full else self.pos
        state = {name: getattr(self, name)[:filled] for name in self._ONLINE}
        state.update({name: getattr(self, name) for name in self._DEMO})
        state["pos"] = np.int64(self.pos)
        state["full"] = np.bool_(self.full)
        return state

    def load_state_arrays(self, state) -> None:
        """Restore the content written by :meth:`state_arrays` (same buffer size)."""
        filled = self.buffer_size if bool(state["full"]) else int(state["pos"])
        for name in self._ONLINE:
            values = np.asarray(state[name])
            target = getattr(self, name)
            if values.shape != (filled, *target.shape[1:]):
                raise ValueError(f"buffer checkpoint: '{name}' has shape {values.shape}, "
                                 f"expected {(filled, *target.shape[1:])}")
            target[:filled] = values
        for name in self._DEMO:
            setattr(self, name, np.array(state[name]))
        self.pos = int(state["pos"])
        self.full = bool(state["full"])
