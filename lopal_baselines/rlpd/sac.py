"""RLPD (Ball, Smith, Kostrikov, Levine, ICML 2023) as a subclass of SB3's SAC.

What differs from stock SAC, all in :meth:`RLPD.train` and the defaults:

- symmetric sampling (:class:`~lopal_baselines.rlpd.buffer.DemoReplayBuffer`);
- a LayerNorm critic ensemble of 10, evaluated as one batched network
  (:class:`~lopal_baselines.rlpd.policies.RLPDPolicy`);
- the TD target is the minimum over a random subset of ``n_target_critics`` (2)
  target critics, the actor loss uses the mean over all critics;
- ``utd`` (20) critic updates per env step, one actor and temperature update;
- target entropy ``-|A| / 2``, initial temperature 1, 5000 random steps first.
"""

from __future__ import annotations

import warnings
from typing import Any, Callable

import numpy as np
import torch as th
from stable_baselines3 import SAC
from torch.nn import functional as F

from lopal_baselines.rlpd.buffer import DemoReplayBuffer
from lopal_baselines.rlpd.policies import RLPDPolicy

__all__ = ["RLPD", "td_target"]


class _CompiledOrEager:
    """``torch.compile(fn)``, falling back to ``fn`` with a warning if compiling fails.

    Inductor fuses the LayerNorm / ReLU / affine element-wise passes of the ensemble's
    forward and backward into a few C++ loops (those passes are ~1/2 of an eager critic
    update); it needs a C++ compiler, hence the fallback. ``fn`` must be pure, so that a
    call that failed while compiling can be repeated eagerly.
    """

    def __init__(self, fn: Callable):
        self.fn = fn
        self.compiled: Callable | None = th.compile(fn, dynamic=False)

    def __call__(self, *args):
        if self.compiled is not None:
            try:
                return self.compiled(*args)
            except Exception as exc:  # noqa: BLE001  (any compiler failure: run eagerly)
                warnings.warn(f"RLPD(compile_critic=True): torch.compile failed ({exc!r:.300}); "
                              "running the critic update eagerly", RuntimeWarning, stacklevel=2)
                self.compiled = None
        return self.fn(*args)


def td_target(next_q: th.Tensor, rewards: th.Tensor, dones: th.Tensor, gamma: float,
              ent_coef: th.Tensor | float, next_log_prob: th.Tensor | None) -> th.Tensor:
    """RLPD's TD target: ``r + gamma (1 - done) (min_e Q_e(s', a') - alpha log pi(a'|s'))``.

    Parameters
    ----------
    next_q : Tensor, shape (E', B, 1)
        Target-critic values of the random member subset at ``(s', a')``.
    rewards, dones : Tensor, shape (B, 1)
        ``dones`` are true terminals only (time-outs bootstrap).
    gamma : float
    ent_coef : Tensor or float
        Temperature alpha.
    next_log_prob : Tensor, shape (B, 1), or None
        ``log pi(a'|s')``; None leaves the entropy term out (``backup_entropy=False``).

    Returns
    -------
    Tensor, shape (B, 1)
    """
    value = next_q.min(dim=0).values
    if next_log_prob is not None:
        value = value - ent_coef * next_log_prob
    return rewards + (1.0 - dones) * gamma * value


class RLPD(SAC):
    """SAC with RLPD's update rule; arguments not listed are those of ``SAC``.

    Parameters
    ----------
    policy : str or type
        Default :class:`RLPDPolicy` (its critic must provide ``ensemble_q``).
    env : gymnasium.Env or VecEnv or str
    utd : int
        Critic updates per env step (the update-to-data ratio), default 20; SB3's
        ``gradient_steps``.
    n_target_critics : int
        Size of the random subset of target critics whose minimum is the TD target
        (2; 1 for sparse rewards in the RLPD paper).
    backup_entropy : bool
        Subtract the entropy term in the TD target (True; False for sparse rewards).
    learning_starts : int
        Uniformly random env steps before the first update (5000).
    target_entropy : "auto" or float
        ``"auto"``: ``-|A| / 2``.
    ent_coef : str or float
        ``"auto_1.0"``: learnt temperature starting at 1.
    compile_critic : bool
        Run the critic loss (forward and backward) through ``torch.compile`` (False).
        Same update, about 1.6x faster on a CPU at 64x64 (``benchmarks/bench_rlpd.py``);
        the first update compiles (~10 s, cached by torch afterwards), and without a
        working C++ compiler it falls back to eager with a warning. Numerics match the
        eager update to float32 rounding, not bit for bit.
    replay_buffer_class, replay_buffer_kwargs
        Default :class:`DemoReplayBuffer` (``train`` draws the ``utd`` minibatches of an
        env step with its ``sample_minibatches``); its kwargs must name the
        demonstrations (``demo_paths=[...]``).
    """

    def __init__(self, policy=RLPDPolicy, env=None, learning_rate: float = 3e-4,
                 buffer_size: int = 1_000_000, learning_starts: int = 5000,
                 batch_size: int = 256, tau: float = 0.005, gamma: float = 0.99,
                 utd: int = 20, n_target_critics: int = 2, backup_entropy: bool = True,
                 replay_buffer_class=DemoReplayBuffer,
                 replay_buffer_kwargs: dict[str, Any] | None = None,
                 ent_coef: str | float = "auto_1.0", target_entropy: str | float = "auto",
                 policy_kwargs: dict[str, Any] | None = None, seed: int | None = None,
                 device: str | th.device = "cpu", compile_critic: bool = False,
                 _init_setup_model: bool = True, **kwargs):
        if utd < 1:
            raise ValueError(f"utd must be >= 1, got {utd}")
        self.compile_critic = bool(compile_critic)
        self.n_target_critics = int(n_target_critics)
        self.backup_entropy = bool(backup_entropy)
        super().__init__(policy, env, learning_rate=learning_rate, buffer_size=buffer_size,
                         learning_starts=learning_starts, batch_size=batch_size, tau=tau,
                         gamma=gamma, train_freq=1, gradient_steps=utd,
                         replay_buffer_class=replay_buffer_class,
                         replay_buffer_kwargs=replay_buffer_kwargs, ent_coef=ent_coef,
                         target_entropy=target_entropy, policy_kwargs=policy_kwargs,
                         seed=seed, device=device, _init_setup_model=_init_setup_model,
                         **kwargs)

    def _setup_model(self) -> None:
        if isinstance(self.target_entropy, str) and self.target_entropy == "auto":
            self.target_entropy = -float(np.prod(self.action_space.shape)) / 2.0
        super()._setup_model()
        n_critics = self.critic.n_critics
        if not 1 <= self.n_target_critics <= n_critics:
            raise ValueError(f"n_target_critics must lie in [1, {n_critics}], "
                             f"got {self.n_target_critics}")
        self._setup_critic_loss()

    def _setup_critic_loss(self) -> None:
        self._critic_loss_fn = _CompiledOrEager(self._critic_loss) if self.compile_critic \
            else self._critic_loss

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_critic_loss_fn"]

    def _critic_loss(self, observations: th.Tensor, actions: th.Tensor,
                     next_observations: th.Tensor, next_actions: th.Tensor,
                     next_log_prob: th.Tensor, rewards: th.Tensor, dones: th.Tensor,
                     members: th.Tensor, ent_coef: th.Tensor) -> th.Tensor:
        """Sum over members of each member's SB3 critic loss ``0.5 mean((Q_e - y)^2)``.

        Shapes: ``observations``, ``next_observations`` (B, o); ``actions``,
        ``next_actions`` (B, a); ``next_log_prob``, ``rewards``, ``dones`` (B, 1);
        ``members`` (n_target_critics,), the random target subset. Returns a scalar.
        """
        with th.no_grad():
            next_q = self.critic_target.ensemble_q(next_observations, next_actions, members)
            target_q = td_target(next_q, rewards, dones, self.gamma, ent_coef,
                                 next_log_prob if self.backup_entropy else None)
        current_q = self.critic.ensemble_q(observations, actions)
        return (0.5 / observations.shape[0]) * F.mse_loss(
            current_q, target_q.expand_as(current_q), reduction="sum")

    def train(self, gradient_steps: int, batch_size: int = 256) -> None:
        """``gradient_steps`` critic updates, then one actor and one temperature update.

        As the official implementation orders them: all critic minibatches use next
        actions from the same (not yet updated) actor, so those are drawn in one pass.
        The minibatches are sampled at once (``sample_minibatches``), the Polyak update
        is one fused op over all target parameters, and the losses are read out once.
        """
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)

        batches = self.replay_buffer.sample_minibatches(gradient_steps, batch_size,
                                                        env=self._vec_normalize_env)
        if self.log_ent_coef is not None:
            ent_coef = th.exp(self.log_ent_coef.detach())
        else:
            ent_coef = self.ent_coef_tensor
        with th.no_grad():
            next_actions, next_log_prob = self.actor.action_log_prob(
                batches.next_observations.flatten(0, 1))
            next_actions = next_actions.unflatten(0, (gradient_steps, batch_size))
            next_log_prob = next_log_prob.reshape(gradient_steps, batch_size, 1)

        critic_losses = []
        n_critics = self.critic.n_critics
        params = list(self.critic.parameters())
        target_params = list(self.critic_target.parameters())
        for k in range(gradient_steps):
            members = th.randperm(n_critics)[: self.n_target_critics]
            critic_loss = self._critic_loss_fn(
                batches.observations[k], batches.actions[k], batches.next_observations[k],
                next_actions[k], next_log_prob[k], batches.rewards[k], batches.dones[k],
                members, ent_coef)
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()
            with th.no_grad():  # SB3's polyak_update, fused over the parameter list
                th._foreach_mul_(target_params, 1.0 - self.tau)
                th._foreach_add_(target_params, params, alpha=self.tau)
            critic_losses.append(critic_loss.detach())

        # One actor + temperature update on the last minibatch; the critic is frozen so
        # that the actor loss spends no work on critic weight gradients.
        obs = batches.observations[-1]
        actions_pi, log_prob = self.actor.action_log_prob(obs)
        log_prob = log_prob.reshape(-1, 1)
        self.critic.requires_grad_(False)
        q_pi = self.critic.ensemble_q(obs, actions_pi).mean(dim=0)
        self.critic.requires_grad_(True)
        actor_loss = (ent_coef * log_prob - q_pi).mean()
        self.actor.optimizer.zero_grad()
        actor_loss.backward()
        self.actor.optimizer.step()

        if self.ent_coef_optimizer is not None:
            ent_coef_loss = -(self.log_ent_coef * (log_prob.detach() + self.target_entropy)).mean()
            self.ent_coef_optimizer.zero_grad()
            ent_coef_loss.backward()
            self.ent_coef_optimizer.step()
            self.logger.record("train/ent_coef_loss", ent_coef_loss.item())

        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/ent_coef", ent_coef.item())
        self.logger.record("train/actor_loss", actor_loss.item())
        self.logger.record("train/critic_loss", th.stack(critic_losses).mean().item())
