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
from stable_baselines3.common.type_aliases import RolloutReturn
from torch.func import grad_and_value
from torch.nn import functional as F

from lopal_baselines.rlpd.buffer import DemoReplayBuffer
from lopal_baselines.rlpd.policies import RLPDPolicy, ensemble_mlp

__all__ = ["RLPD", "critic_step", "td_target"]


class _CompiledOrEager:
    """``torch.compile(fn)``, falling back to ``fn`` with a warning if compiling fails.

    Inductor fuses the LayerNorm / ReLU / affine element-wise passes of the ensemble's
    forward and backward (and, for :func:`critic_step`, Adam and the Polyak update) into
    a few C++ loops; it needs a C++ compiler, hence the fallback. A call that failed
    while compiling is repeated eagerly: compiling traces ``fn`` on fake tensors, so it
    has changed nothing yet.
    """

    def __init__(self, fn: Callable, **compile_kwargs):
        self.fn = fn
        self.compiled: Callable | None = th.compile(fn, dynamic=False, **compile_kwargs)

    def __call__(self, *args):
        if self.compiled is not None:
            try:
                return self.compiled(*args)
            except Exception as exc:  # noqa: BLE001  (any compiler failure: run eagerly)
                warnings.warn(f"RLPD(compile_critic=...): torch.compile failed ({exc!r:.300}); "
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


def critic_step(params: list[th.Tensor], target_params: list[th.Tensor],
                exp_avgs: list[th.Tensor], exp_avg_sqs: list[th.Tensor], steps: list[th.Tensor],
                x: th.Tensor, next_x: th.Tensor, next_log_prob: th.Tensor | None,
                rewards: th.Tensor, dones: th.Tensor, members: th.Tensor, ent_coef: th.Tensor,
                lr: th.Tensor, gamma: float, tau: float, beta1: float, beta2: float, eps: float,
                activation: Callable[[th.Tensor], th.Tensor], norm_eps: float) -> th.Tensor:
    """One whole critic update as a pure function: loss, gradients, Adam, Polyak.

    What ``RLPD(compile_critic=False)`` does with autograd, ``torch.optim.Adam`` and the
    ``_foreach`` Polyak update, written so that ``torch.compile`` traces all of it into
    one graph guarded on tensors only (one call per gradient step instead of dozens of
    small kernels and Python-level autograd and optimizer bookkeeping). ``params``,
    ``target_params`` and the Adam state (``exp_avgs``, ``exp_avg_sqs``, ``steps``: the
    optimizer's own state tensors) are updated in place. Adam follows torch's update rule
    (no weight decay, amsgrad or maximize), so the result equals the eager one to float32
    rounding.

    Parameters
    ----------
    params, target_params : list of Tensor
        Online and target ensembles' :meth:`~lopal_baselines.rlpd.policies.EnsembleMLP.layer_parameters`.
    exp_avgs, exp_avg_sqs, steps : list of Tensor
        Adam's state of each of ``params``.
    x, next_x : Tensor, shape (B, features + a)
        Critic inputs ``[features(s), a]`` and ``[features(s'), a']``.
    next_log_prob : Tensor, shape (B, 1), or None
        None leaves the entropy term out of the target.
    rewards, dones : Tensor, shape (B, 1)
    members : LongTensor, shape (n_target_critics,)
    ent_coef, lr : Tensor, 0-d
    gamma, tau, beta1, beta2, eps : float
    activation : callable
        The ensembles' activation; ``norm_eps`` their layer norms' epsilon.

    Returns
    -------
    Tensor, 0-d
        The critic loss before the update.
    """
    with th.no_grad():
        next_q = ensemble_mlp(target_params, next_x, members, activation, norm_eps)
        target_q = td_target(next_q, rewards, dones, gamma, ent_coef, next_log_prob)

    def loss_fn(online):
        current_q = ensemble_mlp(online, x, None, activation, norm_eps)
        return (0.5 / x.shape[0]) * F.mse_loss(current_q, target_q.expand_as(current_q),
                                               reduction="sum")

    grads, loss = grad_and_value(loss_fn)(params)
    with th.no_grad():  # torch.optim.Adam's step, then SB3's polyak_update
        th._foreach_add_(steps, 1)
        th._foreach_lerp_(exp_avgs, grads, 1 - beta1)
        th._foreach_mul_(exp_avg_sqs, beta2)
        th._foreach_addcmul_(exp_avg_sqs, grads, grads, 1 - beta2)
        step = steps[0]  # all parameters of the group share the count
        step_size = lr / (1 - beta1 ** step)
        denom = th._foreach_add(th._foreach_div(th._foreach_sqrt(exp_avg_sqs),
                                                th.sqrt(1 - beta2 ** step)), eps)
        th._foreach_sub_(params, th._foreach_mul(th._foreach_div(exp_avgs, denom), step_size))
        th._foreach_mul_(target_params, 1.0 - tau)
        th._foreach_add_(target_params, params, alpha=tau)
    return loss.detach()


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
    compile_critic : bool or "loss"
        ``True``: each critic update (loss, gradients, Adam, Polyak) is one
        ``torch.compile``-d call of :func:`critic_step`; ``"loss"``: only the critic
        loss's forward and backward go through ``torch.compile`` (what ``--compile``
        did before issue 24, kept for comparison); ``False`` (default): eager. The same update
        and the same random draws in all three, equal to float32 rounding (not bit for
        bit); ``benchmarks/bench_rlpd.py`` times them. The first update compiles (tens
        of seconds, cached by torch afterwards); without a working C++ compiler it falls
        back to eager with a warning. ``True`` needs the critic optimizer to be
        ``torch.optim.Adam`` without weight decay, amsgrad or maximize (the default).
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
                 device: str | th.device = "cpu", compile_critic: bool | str = False,
                 _init_setup_model: bool = True, **kwargs):
        if utd < 1:
            raise ValueError(f"utd must be >= 1, got {utd}")
        if isinstance(compile_critic, str) and compile_critic != "loss":
            raise ValueError(f"compile_critic must be True, False or 'loss', got {compile_critic!r}")
        self.compile_critic = compile_critic if compile_critic == "loss" else bool(compile_critic)
        self.n_target_critics = int(n_target_critics)
        self.backup_entropy = bool(backup_entropy)
        self._stop_requested = False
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
        self._critic_loss_fn = _CompiledOrEager(self._critic_loss) \
            if self.compile_critic == "loss" else self._critic_loss
        self._critic_step_fn = None
        if self.compile_critic is True:
            optimizer = self.critic.optimizer
            group = optimizer.param_groups[0]
            if type(optimizer) is not th.optim.Adam or len(optimizer.param_groups) != 1 \
                    or group["weight_decay"] or group["amsgrad"] or group["maximize"] \
                    or {id(p) for p in group["params"]} \
                    != {id(p) for p in self.critic.q_ensemble.parameters()}:
                raise ValueError("compile_critic=True needs the critic optimizer to be Adam "
                                 "over the ensemble's parameters without weight decay, amsgrad "
                                 "or maximize; compile_critic='loss' works with any")
            self._critic_step_fn = _CompiledOrEager(critic_step, fullgraph=True)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_critic_loss_fn", "_critic_step_fn",
                "_stop_requested"]

    def request_stop(self) -> None:
        """End ``learn`` before the next env step (e.g. from a callback's ``_on_step``).

        SB3's own way, ``_on_step`` returning False, ends it before the step is stored;
        here the step is stored and trained on first, so the model stops in the state
        ``learn`` with that many ``total_timesteps`` would have left: a checkpoint of it
        resumes exactly.
        """
        self._stop_requested = True

    def collect_rollouts(self, *args, **kwargs) -> RolloutReturn:
        if self._stop_requested:
            self._stop_requested = False
            return RolloutReturn(0, 0, continue_training=False)
        return super().collect_rollouts(*args, **kwargs)

    def _compiled_critic_updates(self, batches, next_actions: th.Tensor,
                                 next_log_prob: th.Tensor, ent_coef: th.Tensor) -> list[th.Tensor]:
        """:meth:`train`'s critic updates as :func:`critic_step` calls; returns the losses.

        The critic inputs of all minibatches are built in one pass, the target subsets
        drawn in the same order as the eager loop, and Adam's state is the critic
        optimizer's own (created as torch does at its first step), so checkpoints and
        the eager path see the same optimizer.
        """
        optimizer = self.critic.optimizer
        group = optimizer.param_groups[0]
        ensemble = self.critic.q_ensemble
        params = ensemble.layer_parameters()
        target_params = self.critic_target.q_ensemble.layer_parameters()
        for p in params:
            if not optimizer.state[p]:
                optimizer.state[p] = {"step": th.tensor(0.0),
                                      "exp_avg": th.zeros_like(p, memory_format=th.preserve_format),
                                      "exp_avg_sq": th.zeros_like(p, memory_format=th.preserve_format)}
        states = [optimizer.state[p] for p in params]
        exp_avgs = [s["exp_avg"] for s in states]
        exp_avg_sqs = [s["exp_avg_sq"] for s in states]
        steps = [s["step"] for s in states]
        n_batches, batch_size = batches.observations.shape[:2]

        def critic_inputs(critic, obs, actions):
            features = critic.extract_features(obs.flatten(0, 1), critic.features_extractor)
            return th.cat([features.unflatten(0, (n_batches, batch_size)), actions], dim=2)

        with th.no_grad():
            x = critic_inputs(self.critic, batches.observations, batches.actions)
            next_x = critic_inputs(self.critic_target, batches.next_observations, next_actions)
        lr = th.tensor(group["lr"])
        beta1, beta2 = group["betas"]
        losses = []
        for k in range(n_batches):
            members = th.randperm(self.critic.n_critics)[: self.n_target_critics]
            losses.append(self._critic_step_fn(
                params, target_params, exp_avgs, exp_avg_sqs, steps, x[k], next_x[k],
                next_log_prob[k] if self.backup_entropy else None, batches.rewards[k],
                batches.dones[k], members, ent_coef, lr, self.gamma, self.tau, beta1, beta2,
                group["eps"], ensemble.activation, ensemble.eps))
        return losses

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

    def _eager_critic_updates(self, batches, next_actions: th.Tensor, next_log_prob: th.Tensor,
                              ent_coef: th.Tensor) -> list[th.Tensor]:
        """:meth:`train`'s critic updates with autograd, Adam and a fused Polyak update."""
        critic_losses = []
        n_critics = self.critic.n_critics
        params = list(self.critic.parameters())
        target_params = list(self.critic_target.parameters())
        for k in range(batches.observations.shape[0]):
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

        return critic_losses

    def train(self, gradient_steps: int, batch_size: int = 256) -> None:
        """``gradient_steps`` critic updates, then one actor and one temperature update.

        As the official implementation orders them: all critic minibatches use next
        actions from the same (not yet updated) actor, so those are drawn in one pass.
        The minibatches are sampled at once (``sample_minibatches``), the Polyak update
        is one fused op over all target parameters (with ``compile_critic=True`` each
        critic update is one compiled :func:`critic_step`), and the losses are read out
        once.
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

        if self._critic_step_fn is not None:
            critic_losses = self._compiled_critic_updates(batches, next_actions, next_log_prob,
                                                          ent_coef)
        else:
            critic_losses = self._eager_critic_updates(batches, next_actions, next_log_prob,
                                                       ent_coef)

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
