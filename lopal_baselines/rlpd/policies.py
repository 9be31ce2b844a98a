"""RLPD's critic: an ensemble of LayerNorm MLPs evaluated as one batched network.

Stock SB3 builds ``n_critics`` separate ``nn.Sequential`` critics and runs them in a
Python loop; with RLPD's 10 critics and 20 critic updates per env step that loop (and
the per-tensor optimizer and Polyak updates over 10x more parameter tensors) dominates
the CPU time. Here each layer holds the weights of all members in one tensor of shape
(E, in, out) and is applied with ``torch.baddbmm``, so one forward pass costs a few
batched matmuls whatever the ensemble size. SB3 has no batched ensemble layer, hence
the small hand-written modules below.
"""

from __future__ import annotations

import json
import math
from typing import Callable, Sequence

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.preprocessing import get_action_dim, get_flattened_obs_dim
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.sac.policies import SACPolicy
from torch import nn
from torch.nn import functional as F

from lopal_baselines.rlpd.options import DEFAULT_NET_ARCH  # torch-free, for the CLI's --help

__all__ = [
    "DEFAULT_NET_ARCH",
    "BatchedLayerNorm",
    "BatchedLinear",
    "EnsembleCritic",
    "EnsembleMLP",
    "RLPDPolicy",
    "StandardizedObservation",
    "ensemble_mlp",
    "load_policy",
    "policy_file",
    "save_policy",
]

POLICY_FORMAT = "lopal-rlpd-policy"
POLICY_VERSION = 2  # 1: SB3's policy.save (pickled spaces and classes)

def _member_rows(param: th.Tensor, members: th.Tensor | None) -> th.Tensor:
    return param if members is None else param[members]


def _batched_linear(x, weight, bias, members):
    return th.baddbmm(_member_rows(bias, members), x, _member_rows(weight, members))


def _batched_layer_norm(x, scale, shift, members, eps):
    normed = F.layer_norm(x, x.shape[-1:], eps=eps)
    return th.addcmul(_member_rows(shift, members), normed, _member_rows(scale, members))


def ensemble_mlp(params: Sequence[th.Tensor], x: th.Tensor, members: th.Tensor | None = None,
                 activation: Callable[[th.Tensor], th.Tensor] = F.relu,
                 eps: float = 1e-5) -> th.Tensor:
    """:class:`EnsembleMLP`'s forward as a pure function of its parameters.

    A function of tensors only, so that ``torch.compile`` guards on tensors and not on
    a tree of modules (:func:`~lopal_baselines.rlpd.sac.critic_step` calls it).

    Parameters
    ----------
    params : sequence of Tensor
        :meth:`EnsembleMLP.layer_parameters`: per hidden layer the dense weight
        (E, in, out) and bias (E, 1, out) and the layer norm's scale and shift
        (E, 1, out); then the head's weight (E, in, 1) and bias (E, 1, 1).
    x : Tensor, shape (B, input_dim)
    members : LongTensor, shape (E',), optional
        Which members to apply (all when ``None``).
    activation : callable
    eps : float
        The layer norms' epsilon.

    Returns
    -------
    Tensor, shape (E', B, 1)
    """
    n = params[0].shape[0] if members is None else members.shape[0]
    h = x.unsqueeze(0).expand(n, *x.shape)
    for i in range(0, len(params) - 2, 4):
        weight, bias, scale, shift = params[i:i + 4]
        h = activation(_batched_layer_norm(_batched_linear(h, weight, bias, members), scale,
                                           shift, members, eps))
    return _batched_linear(h, params[-2], params[-1], members)


class BatchedLinear(nn.Module):
    """``E`` independent affine layers applied at once: ``y[e] = x[e] @ W[e] + b[e]``.

    Initialised like ``nn.Linear`` (uniform in +-1/sqrt(in_features)), member by member.

    Parameters
    ----------
    n_members, in_features, out_features : int
    """

    def __init__(self, n_members: int, in_features: int, out_features: int):
        super().__init__()
        bound = 1.0 / math.sqrt(in_features)
        self.weight = nn.Parameter(th.empty(n_members, in_features, out_features).uniform_(-bound, bound))
        self.bias = nn.Parameter(th.empty(n_members, 1, out_features).uniform_(-bound, bound))

    def forward(self, x: th.Tensor, members: th.Tensor | None = None) -> th.Tensor:
        """Apply the layer.

        Parameters
        ----------
        x : Tensor, shape (E', B, in_features)
        members : LongTensor, shape (E',), optional
            Which members to apply (all when ``None``, then E' = E).

        Returns
        -------
        Tensor, shape (E', B, out_features)
        """
        return _batched_linear(x, self.weight, self.bias, members)


class BatchedLayerNorm(nn.Module):
    """LayerNorm over the last dimension with a separate affine transform per member."""

    def __init__(self, n_members: int, features: int, eps: float = 1e-5):
        super().__init__()
        self.eps = eps
        self.weight = nn.Parameter(th.ones(n_members, 1, features))
        self.bias = nn.Parameter(th.zeros(n_members, 1, features))

    def forward(self, x: th.Tensor, members: th.Tensor | None = None) -> th.Tensor:
        """Normalise ``x`` (E', B, F) and apply the members' scale and shift."""
        return _batched_layer_norm(x, self.weight, self.bias, members, self.eps)


class EnsembleMLP(nn.Module):
    """``E`` MLPs ``Dense -> LayerNorm -> activation`` per hidden layer, then ``Dense -> 1``.

    Parameters
    ----------
    n_members : int
    input_dim : int
    net_arch : sequence of int
        Hidden layer sizes.
    activation_fn : type of nn.Module
    """

    def __init__(self, n_members: int, input_dim: int, net_arch: Sequence[int],
                 activation_fn: type[nn.Module] = nn.ReLU):
        super().__init__()
        self.n_members = n_members
        sizes = [input_dim, *net_arch]
        self.linears = nn.ModuleList(
            BatchedLinear(n_members, a, b) for a, b in zip(sizes[:-1], sizes[1:], strict=True)
        )
        self.eps = 1e-5  # the layer norms' (nn.LayerNorm's default)
        self.norms = nn.ModuleList(BatchedLayerNorm(n_members, b, self.eps) for b in net_arch)
        self.activation = activation_fn()
        self.head = BatchedLinear(n_members, sizes[-1], 1)

    def forward(self, x: th.Tensor, members: th.Tensor | None = None) -> th.Tensor:
        """Evaluate the members on the same input.

        Parameters
        ----------
        x : Tensor, shape (B, input_dim)
        members : LongTensor, shape (E',), optional

        Returns
        -------
        Tensor, shape (E', B, 1)
        """
        return ensemble_mlp(self.layer_parameters(), x, members, self.activation, self.eps)

    def layer_parameters(self) -> list[nn.Parameter]:
        """The parameters in :func:`ensemble_mlp`'s order."""
        params = []
        for linear, norm in zip(self.linears, self.norms, strict=True):
            params += [linear.weight, linear.bias, norm.weight, norm.bias]
        return [*params, self.head.weight, self.head.bias]

    @th.no_grad()
    def load_members(self, mlps: Sequence[nn.Sequential]) -> None:
        """Copy the weights of ``E`` independent critics into the ensemble.

        Parameters
        ----------
        mlps : sequence of nn.Sequential
            Each as built by ``create_mlp(input_dim, 1, net_arch, activation_fn,
            post_linear_modules=[nn.LayerNorm])``: Linear, LayerNorm, activation per
            hidden layer, then the output Linear.
        """
        if len(mlps) != self.n_members:
            raise ValueError(f"expected {self.n_members} critics, got {len(mlps)}")
        for e, mlp in enumerate(mlps):
            linears = [m for m in mlp if isinstance(m, nn.Linear)]
            norms = [m for m in mlp if isinstance(m, nn.LayerNorm)]
            if len(linears) != len(self.linears) + 1 or len(norms) != len(self.norms):
                raise ValueError(f"critic {e} does not have this ensemble's architecture")
            for dst, src in zip([*self.linears, self.head], linears, strict=True):
                dst.weight[e].copy_(src.weight.T)
                dst.bias[e, 0].copy_(src.bias)
            for dst, src in zip(self.norms, norms, strict=True):
                dst.weight[e, 0].copy_(src.weight)
                dst.bias[e, 0].copy_(src.bias)


class EnsembleCritic(ContinuousCritic):
    """SB3 ``ContinuousCritic`` whose ``n_critics`` Q-networks form one :class:`EnsembleMLP`.

    ``forward`` keeps SB3's contract (a tuple of ``n_critics`` tensors of shape (B, 1));
    :meth:`ensemble_q` returns them stacked, optionally for a subset of members only.
    Arguments are those of ``ContinuousCritic``.
    """

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Box,
                 net_arch: list[int], features_extractor: BaseFeaturesExtractor,
                 features_dim: int, activation_fn: type[nn.Module] = nn.ReLU,
                 normalize_images: bool = True, n_critics: int = 10,
                 share_features_extractor: bool = True):
        # n_critics=0: the parent builds no per-critic Sequential, the ensemble replaces them.
        super().__init__(observation_space, action_space, net_arch, features_extractor,
                         features_dim, activation_fn, normalize_images, n_critics=0,
                         share_features_extractor=share_features_extractor)
        if n_critics < 1:
            raise ValueError(f"n_critics must be >= 1, got {n_critics}")
        self.n_critics = n_critics
        self.q_ensemble = EnsembleMLP(
            n_critics, features_dim + get_action_dim(action_space), net_arch, activation_fn
        )

    def ensemble_q(self, obs: th.Tensor, actions: th.Tensor,
                   members: th.Tensor | None = None) -> th.Tensor:
        """Q-values of all (or the given) members.

        Parameters
        ----------
        obs : Tensor, shape (B, obs_dim)
        actions : Tensor, shape (B, action_dim)
            Scaled to [-1, 1] as SB3 stores them.
        members : LongTensor, shape (E',), optional

        Returns
        -------
        Tensor, shape (E', B, 1)
        """
        with th.set_grad_enabled(th.is_grad_enabled() and not self.share_features_extractor):
            features = self.extract_features(obs, self.features_extractor)
        return self.q_ensemble(th.cat([features, actions], dim=1), members)

    def forward(self, obs: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor, ...]:
        return tuple(self.ensemble_q(obs, actions).unbind(0))

    def q1_forward(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        with th.no_grad():
            return self.ensemble_q(obs, actions, th.zeros(1, dtype=th.long))[0]


class StandardizedObservation(BaseFeaturesExtractor):
    """Features ``(obs - mean) / scale`` with fixed statistics (SB3 features extractor).

    Some envs mix scales (the car: positions in the hundreds of metres beside
    curvatures of ~0.05 1/m), which the first dense layer sees unnormalised. Fixed
    statistics, unlike a running ``VecNormalize``, do not drift while the replay buffer
    holds old data, and they travel with the policy's weights (registered buffers), so
    a loaded actor standardises its input itself. Pass as
    ``policy_kwargs={"features_extractor_class": StandardizedObservation,
    "features_extractor_kwargs": {"mean": m, "scale": s}}``; see
    :func:`~lopal_baselines.rlpd.demos.observation_statistics`.

    Parameters
    ----------
    observation_space : gymnasium.spaces.Box
    mean, scale : array_like, shape (obs_dim,)
        Finite; ``scale > 0``.
    """

    def __init__(self, observation_space: spaces.Box, mean, scale):
        dim = get_flattened_obs_dim(observation_space)
        super().__init__(observation_space, dim)
        mean = np.asarray(mean, dtype=np.float64).reshape(-1)
        scale = np.asarray(scale, dtype=np.float64).reshape(-1)
        for name, value in (("mean", mean), ("scale", scale)):
            if value.shape != (dim,) or not np.all(np.isfinite(value)):
                raise ValueError(f"{name} must be {dim} finite numbers (the observation "
                                 f"size), got shape {value.shape}")
        if np.any(scale <= 0):
            raise ValueError("scale must be > 0 in every dimension")
        self.register_buffer("mean", th.as_tensor(mean, dtype=th.float32))
        self.register_buffer("scale", th.as_tensor(scale, dtype=th.float32))

    def forward(self, observations: th.Tensor) -> th.Tensor:
        return (th.flatten(observations, 1) - self.mean) / self.scale


class RLPDPolicy(SACPolicy):
    """SAC policy whose critic (and target critic) is an :class:`EnsembleCritic`.

    Same arguments as ``SACPolicy``; ``net_arch`` defaults to :data:`DEFAULT_NET_ARCH`,
    ``n_critics`` to 10 (the RLPD paper), and Adam's ``optimizer_kwargs`` to
    ``{"fused": True}`` (the same update rule in one kernel).
    """

    def __init__(self, *args, net_arch=None, n_critics: int = 10,
                 optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
                 optimizer_kwargs: dict | None = None, **kwargs):
        if optimizer_kwargs is None and optimizer_class is th.optim.Adam:
            # One fused kernel per step instead of a dozen small ops per parameter tensor:
            # with 20 critic updates per env step that loop is a large part of the time.
            optimizer_kwargs = {"fused": True}
        super().__init__(*args, net_arch=list(DEFAULT_NET_ARCH) if net_arch is None else net_arch,
                         n_critics=n_critics, optimizer_class=optimizer_class,
                         optimizer_kwargs=optimizer_kwargs, **kwargs)

    def make_critic(self, features_extractor: BaseFeaturesExtractor | None = None) -> EnsembleCritic:
        critic_kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        return EnsembleCritic(**critic_kwargs).to(self.device)


def _box_json(space: spaces.Box) -> dict:
    return {"low": space.low.tolist(), "high": space.high.tolist(), "dtype": str(space.dtype)}


def _box(value: dict) -> spaces.Box:
    return spaces.Box(low=np.asarray(value["low"], dtype=value["dtype"]),
                      high=np.asarray(value["high"], dtype=value["dtype"]),
                      dtype=np.dtype(value["dtype"]))


def policy_file(policy: RLPDPolicy) -> dict:
    """``policy`` as a dict of tensors and one JSON string, for ``torch.save``.

    Unlike SB3's ``policy.save`` (which pickles the spaces, the classes and the
    schedule), the result loads with ``torch.load(weights_only=True)``: reading it
    runs no code from the file. Holds what the ``lopal-train-rlpd`` options vary
    (spaces, ``net_arch``, ``n_critics``, the observation statistics); the other
    ``SACPolicy`` arguments must be their defaults.
    """
    params = policy._get_constructor_parameters()
    standardized = params["features_extractor_class"] is StandardizedObservation
    if not standardized and params["features_extractor_kwargs"]:
        raise ValueError("policy_file: only StandardizedObservation's kwargs are stored")
    description = {
        "observation_space": _box_json(params["observation_space"]),
        "action_space": _box_json(params["action_space"]),
        "net_arch": params["net_arch"], "n_critics": params["n_critics"],
        "standardize": dict(params["features_extractor_kwargs"]) if standardized else None,
    }
    return {"format": POLICY_FORMAT, "version": POLICY_VERSION,
            "description": json.dumps(description), "state_dict": policy.state_dict()}


def save_policy(policy: RLPDPolicy, path) -> None:
    """Write :func:`policy_file` of ``policy`` to ``path`` (``policy.pt``)."""
    th.save(policy_file(policy), path)


def load_policy(path) -> RLPDPolicy:
    """Read a policy written by :func:`save_policy`, weights only (no unpickling).

    Raises
    ------
    ValueError
        If ``path`` is not such a file: another format (SB3's pickled ``policy.save``,
        as lopal 0.2.0 wrote), corrupt, or weights that do not fit the description.
    """
    try:
        data = th.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for foreign or corrupt files
        raise ValueError(f"not a weights-only RLPD policy file ({' '.join(str(exc).split())[:200]}"
                         "); files that need unpickling are refused") from exc
    if not isinstance(data, dict) or data.get("format") != POLICY_FORMAT \
            or data.get("version") != POLICY_VERSION:
        raise ValueError(f"not an RLPD policy file of version {POLICY_VERSION}")
    try:
        description = json.loads(data["description"])
        extractor = {}
        if description["standardize"] is not None:
            extractor = {"features_extractor_class": StandardizedObservation,
                         "features_extractor_kwargs": description["standardize"]}
        policy = RLPDPolicy(_box(description["observation_space"]),
                            _box(description["action_space"]), lambda _: 0.0,
                            net_arch=description["net_arch"],
                            n_critics=description["n_critics"], **extractor)
        policy.load_state_dict(data["state_dict"])
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise ValueError(f"RLPD policy file does not fit its description ({exc})") from exc
    return policy
