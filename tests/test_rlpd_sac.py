"""RLPD's update rule on top of SB3's SAC: target, update counts, official defaults."""

import warnings

import gymnasium as gym
import pytest
import torch as th
from test_rlpd_envs import ENV_ID, record_demos

from lopal_baselines.rlpd.buffer import DemoReplayBuffer
from lopal_baselines.rlpd.policies import DEFAULT_NET_ARCH, EnsembleCritic
from lopal_baselines.rlpd.sac import RLPD, td_target


@pytest.fixture(scope="module")
def demos():
    return record_demos(2, seed=0)


def _small(demos, **kwargs):
    kwargs.setdefault("policy_kwargs", {"net_arch": [16], "n_critics": 5})
    return RLPD(env=gym.make(ENV_ID), seed=0, batch_size=16,
                replay_buffer_kwargs={"demos": demos}, **kwargs)


def test_td_target_matches_hand_computation():
    next_q = th.tensor([[[1.0], [5.0]], [[3.0], [2.0]]])  # 2 members, 2 samples
    rewards, dones = th.tensor([[0.5], [1.0]]), th.tensor([[0.0], [1.0]])
    log_prob = th.tensor([[1.0], [2.0]])
    # sample 0: 0.5 + 0.9 * (min(1, 3) - 0.2 * 1); sample 1: terminal, reward only
    th.testing.assert_close(td_target(next_q, rewards, dones, 0.9, 0.2, log_prob),
                            th.tensor([[1.22], [1.0]]))
    th.testing.assert_close(td_target(next_q, rewards, dones, 0.9, 0.2, None),
                            th.tensor([[1.4], [1.0]]))


def test_defaults_are_the_official_rlpd_ones(demos):
    model = RLPD(env=gym.make(ENV_ID), replay_buffer_kwargs={"demos": demos})
    assert model.learning_rate == 3e-4 and model.gamma == 0.99 and model.tau == 0.005
    assert model.batch_size == 256 and model.learning_starts == 5000
    assert model.gradient_steps == 20 and model.train_freq.frequency == 1
    assert model.target_entropy == -0.5  # -|A| / 2 with |A| = 1
    assert float(th.exp(model.log_ent_coef.detach())) == pytest.approx(1.0)
    assert isinstance(model.replay_buffer, DemoReplayBuffer)
    assert isinstance(model.critic, EnsembleCritic) and model.critic.n_critics == 10
    assert model.n_target_critics == 2 and model.backup_entropy
    assert model.policy.net_arch == DEFAULT_NET_ARCH


def _adam_steps(optimizer):
    return {int(s["step"]) for s in optimizer.state.values()}


def test_critic_updates_utd_times_per_step_actor_and_temperature_once(demos):
    model = _small(demos, learning_starts=10, utd=3)
    model.learn(15)  # trains after steps 11..15: 5 env steps
    assert _adam_steps(model.critic.optimizer) == {15}
    assert _adam_steps(model.actor.optimizer) == {5}
    assert _adam_steps(model.ent_coef_optimizer) == {5}
    assert model._n_updates == 15


def test_target_is_min_over_a_random_pair_of_target_critics(demos):
    model = _small(demos, learning_starts=10, utd=4)
    seen = []
    original = model.critic_target.ensemble_q

    def spy(obs, actions, members=None):
        seen.append(None if members is None else members.tolist())
        return original(obs, actions, members)

    model.critic_target.ensemble_q = spy
    model.learn(30)
    assert len(seen) == 20 * 4
    assert all(m is not None and len(m) == 2 and len(set(m)) == 2 for m in seen)
    assert len({tuple(sorted(m)) for m in seen}) > 3  # a fresh subset per update


def test_actor_follows_the_mean_over_all_critics_not_their_min(demos):
    # Member 0: Q = 100 a; the other four: Q = -a - 300, below member 0 for every
    # a in [-1, 1]. Their mean rises with the action (slope 19.2), their min falls.
    model = _small(demos, learning_starts=5, learning_rate=1e-2)
    model.learn(6)
    real = model.critic.ensemble_q

    def designed(obs, actions, members=None):
        slopes = th.tensor([100.0, -1.0, -1.0, -1.0, -1.0]).view(5, 1, 1)
        offsets = th.tensor([0.0, -300.0, -300.0, -300.0, -300.0]).view(5, 1, 1)
        q = slopes * actions + offsets + 0.0 * real(obs, actions)
        return q if members is None else q[members]

    model.critic.ensemble_q = designed
    obs = model.replay_buffer.sample(64).observations
    with th.no_grad():
        before = model.actor(obs, deterministic=True).mean()
    for _ in range(20):
        model.train(gradient_steps=1, batch_size=16)
    with th.no_grad():
        after = model.actor(obs, deterministic=True).mean()
    assert after > before + 0.3


def test_too_many_target_critics_is_an_error(demos):
    with pytest.raises(ValueError, match="n_target_critics"):
        _small(demos, n_target_critics=6)


def test_utd_must_be_positive(demos):
    with pytest.raises(ValueError, match="utd"):
        _small(demos, utd=0)


def test_critic_optimizer_is_fused_adam_and_targets_follow_polyak(demos):
    model = _small(demos, learning_starts=10, utd=1)
    model.learn(11)
    assert model.critic.optimizer.defaults["fused"] and model.actor.optimizer.defaults["fused"]
    target_before = [p.detach().clone() for p in model.critic_target.parameters()]
    model.train(gradient_steps=1, batch_size=16)
    for old, new, online in zip(target_before, model.critic_target.parameters(),
                                model.critic.parameters(), strict=True):
        th.testing.assert_close(new, (1 - model.tau) * old + model.tau * online.detach())
        assert not th.equal(new, old)


def _critic_inputs(model, seed=0):
    g = th.Generator().manual_seed(seed)
    obs_dim, act_dim, b = model.observation_space.shape[0], model.action_space.shape[0], 16
    return (th.randn(b, obs_dim, generator=g), th.rand(b, act_dim, generator=g) * 2 - 1,
            th.randn(b, obs_dim, generator=g), th.rand(b, act_dim, generator=g) * 2 - 1,
            -th.rand(b, 1, generator=g), th.randn(b, 1, generator=g),
            (th.rand(b, 1, generator=g) < 0.2).float(), th.tensor([3, 1]), th.tensor(0.3))


# torch's own compiler stack imports a deprecated torch.jit helper
@pytest.mark.filterwarnings("ignore:`torch.jit.script_method` is deprecated:DeprecationWarning")
def test_compiled_critic_loss_and_gradients_equal_the_eager_ones(demos):
    model = _small(demos, compile_critic="loss")
    inputs = _critic_inputs(model)
    grads = []
    for fn in (model._critic_loss, model._critic_loss_fn):
        model.critic.zero_grad()
        loss = fn(*inputs)
        loss.backward()
        grads.append((loss.detach(), [p.grad.clone() for p in model.critic.parameters()]))
    assert model._critic_loss_fn.compiled is not None  # it did compile
    th.testing.assert_close(grads[1][0], grads[0][0], rtol=1e-5, atol=1e-6)
    for compiled, eager in zip(grads[1][1], grads[0][1], strict=True):
        th.testing.assert_close(compiled, eager, rtol=1e-4, atol=1e-6)
    # the compiled function is not pickled into a save, and comes back on load
    assert "_critic_loss_fn" in model._excluded_save_params()


def test_compile_failure_falls_back_to_eager_with_a_warning(demos, monkeypatch):
    def broken_compile(fn, **kwargs):
        def run(*args):
            raise RuntimeError("no C++ compiler")
        return run

    monkeypatch.setattr(th, "compile", broken_compile)
    model = _small(demos, compile_critic="loss")
    inputs = _critic_inputs(model)
    with pytest.warns(RuntimeWarning, match="no C.. compiler"):
        loss = model._critic_loss_fn(*inputs)
    th.testing.assert_close(loss, model._critic_loss(*inputs))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # warned once, then eager without retrying
        model._critic_loss_fn(*inputs)


def test_compiled_step_failure_falls_back_to_the_eager_step(demos, monkeypatch):
    def broken_compile(fn, **kwargs):
        def run(*args):
            raise RuntimeError("no C++ compiler")
        return run

    monkeypatch.setattr(th, "compile", broken_compile)
    model = _small(demos, compile_critic=True, learning_starts=10, utd=2)
    with pytest.warns(RuntimeWarning, match="no C.. compiler"):
        model.learn(11)
    assert model._critic_step_fn.compiled is None and model._n_updates == 2
