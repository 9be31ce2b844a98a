"""The batched LayerNorm critic ensemble equals independent critics."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import create_mlp
from torch import nn

from lopal_baselines.rlpd.policies import (
    EnsembleCritic,
    EnsembleMLP,
    RLPDPolicy,
    StandardizedObservation,
    load_policy,
    save_policy,
)

OBS = spaces.Box(-1.0, 1.0, (5,), dtype=np.float32)
ACT = spaces.Box(np.array([-1.0, 0.0, 0.0], np.float32), np.ones(3, np.float32))


def _independent_critics(n, input_dim, arch, seed=0):
    th.manual_seed(seed)
    mlps = [nn.Sequential(*create_mlp(input_dim, 1, arch, nn.ReLU,
                                      post_linear_modules=[nn.LayerNorm])) for _ in range(n)]
    with th.no_grad():  # LayerNorm starts at identity affine: randomise it too
        for mlp in mlps:
            for m in mlp:
                if isinstance(m, nn.LayerNorm):
                    m.weight.uniform_(0.5, 1.5)
                    m.bias.uniform_(-0.5, 0.5)
    return mlps


def test_batched_ensemble_equals_a_loop_of_layernorm_critics():
    mlps = _independent_critics(10, 8, [16, 12])
    ensemble = EnsembleMLP(10, 8, [16, 12])
    ensemble.load_members(mlps)
    x = th.randn(33, 8)
    expected = th.stack([mlp(x) for mlp in mlps])
    got = ensemble(x)
    assert got.shape == (10, 33, 1)
    th.testing.assert_close(got, expected, rtol=1e-5, atol=1e-5)

    # the same gradients, member by member
    (got ** 2).sum().backward()
    (expected ** 2).sum().backward()
    for e, mlp in enumerate(mlps):
        th.testing.assert_close(ensemble.linears[0].weight.grad[e], mlp[0].weight.grad.T,
                                rtol=1e-4, atol=1e-5)
        th.testing.assert_close(ensemble.norms[1].weight.grad[e, 0], mlp[4].weight.grad,
                                rtol=1e-4, atol=1e-5)
        th.testing.assert_close(ensemble.head.bias.grad[e, 0], mlp[-1].bias.grad,
                                rtol=1e-4, atol=1e-5)


def test_member_subset_evaluates_only_those_members():
    ensemble = EnsembleMLP(6, 4, [8])
    x = th.randn(5, 4)
    members = th.tensor([4, 1])
    th.testing.assert_close(ensemble(x, members), ensemble(x)[members])


def test_members_are_initialised_independently():
    th.manual_seed(0)
    ensemble = EnsembleMLP(4, 3, [8])
    w = ensemble.linears[0].weight
    assert not th.allclose(w[0], w[1])
    assert float(w.detach().abs().max()) <= 1 / np.sqrt(3)  # nn.Linear's bound


def test_load_members_refuses_another_architecture():
    with pytest.raises(ValueError, match="architecture"):
        EnsembleMLP(2, 8, [16, 12]).load_members(_independent_critics(2, 8, [16]))


def test_policy_critic_is_a_ten_member_layernorm_ensemble():
    policy = RLPDPolicy(OBS, ACT, lambda _: 3e-4)
    assert isinstance(policy.critic, EnsembleCritic) and policy.critic.n_critics == 10
    assert isinstance(policy.critic_target, EnsembleCritic)
    obs, act = th.randn(7, 5), th.rand(7, 3) * 2 - 1
    qs = policy.critic(obs, act)
    assert len(qs) == 10 and all(q.shape == (7, 1) for q in qs)
    th.testing.assert_close(th.stack(qs), policy.critic_target.ensemble_q(obs, act))
    # LayerNorm right after the first Dense: scaling that layer leaves Q unchanged
    before = policy.critic.ensemble_q(obs, act)
    with th.no_grad():
        first = policy.critic.q_ensemble.linears[0]
        first.weight.mul_(10.0)
        first.bias.mul_(10.0)
    th.testing.assert_close(policy.critic.ensemble_q(obs, act), before, rtol=1e-4, atol=1e-4)


def test_critic_rejects_an_empty_ensemble():
    with pytest.raises(ValueError, match="n_critics"):
        RLPDPolicy(OBS, ACT, lambda _: 3e-4, n_critics=0)


def test_policy_save_load_round_trip(tmp_path):
    policy = RLPDPolicy(OBS, ACT, lambda _: 3e-4, net_arch=[32, 16], n_critics=4)
    save_policy(policy, tmp_path / "policy.pt")
    loaded = load_policy(tmp_path / "policy.pt")
    obs, act = th.randn(3, 5), th.rand(3, 3)
    th.testing.assert_close(loaded.critic.ensemble_q(obs, act), policy.critic.ensemble_q(obs, act))
    assert loaded.critic.n_critics == 4
    np.testing.assert_allclose(loaded.predict(obs[0].numpy(), deterministic=True)[0],
                               policy.predict(obs[0].numpy(), deterministic=True)[0])


def test_standardized_observation_features_and_their_round_trip(tmp_path):
    mean, scale = [1.0, -2.0, 0.0, 10.0, 0.5], [2.0, 0.5, 1.0, 100.0, 1.0]
    extractor = StandardizedObservation(OBS, mean, scale)
    obs = th.tensor([[3.0, -1.0, 0.25, 60.0, 0.5]])
    th.testing.assert_close(extractor(obs), th.tensor([[1.0, 2.0, 0.25, 0.5, 0.0]]))
    policy = RLPDPolicy(OBS, ACT, lambda _: 3e-4, net_arch=[8], n_critics=2,
                        features_extractor_class=StandardizedObservation,
                        features_extractor_kwargs={"mean": mean, "scale": scale})
    # actor and critic (separate extractors in SAC) both standardise
    th.testing.assert_close(policy.actor.extract_features(obs, policy.actor.features_extractor),
                            extractor(obs))
    th.testing.assert_close(policy.critic.extract_features(obs, policy.critic.features_extractor),
                            extractor(obs))
    save_policy(policy, tmp_path / "policy.pt")
    loaded = load_policy(tmp_path / "policy.pt")  # the statistics travel with the weights
    th.testing.assert_close(loaded.critic.ensemble_q(obs, th.zeros(1, 3)),
                            policy.critic.ensemble_q(obs, th.zeros(1, 3)))
    th.testing.assert_close(loaded.actor.features_extractor.scale, th.tensor(scale))


@pytest.mark.parametrize("mean, scale, message", [
    ([0.0] * 4, [1.0] * 5, "mean must be 5"),
    ([0.0] * 5, [1.0, 1.0, float("nan"), 1.0, 1.0], "scale must be 5 finite"),
    ([0.0] * 5, [1.0, 0.0, 1.0, 1.0, 1.0], "scale must be > 0"),
])
def test_standardized_observation_rejects_bad_statistics(mean, scale, message):
    with pytest.raises(ValueError, match=message):
        StandardizedObservation(OBS, mean, scale)


class _RunsCode:
    """Unpickling this creates ``self.path``: a file from elsewhere running code."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


@pytest.mark.parametrize("payload", ["pickled_policy", "code"])
def test_a_policy_file_that_needs_unpickling_is_refused_without_running_it(tmp_path, payload):
    policy = RLPDPolicy(OBS, ACT, lambda _: 3e-4, net_arch=[8], n_critics=2)
    path, marker = tmp_path / "policy.pt", tmp_path / "ran"
    if payload == "pickled_policy":
        policy.save(path)  # SB3's format: pickles the spaces and classes
    else:
        th.save({"state_dict": policy.state_dict(), "data": _RunsCode(marker)}, path)
    with pytest.raises(ValueError, match="weights-only"):
        load_policy(path)
    assert not marker.exists()
