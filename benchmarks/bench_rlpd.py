"""RLPD training throughput: batched critic ensemble vs critics in a Python loop.

Env steps per second at UTD 20 with 10 critics (batch 256), after the random warm-up,
for three variants measured in the same run:

- ``batched``: :class:`lopal_baselines.rlpd.RLPD` (one batched LayerNorm ensemble);
- ``compiled``: the same with ``compile_critic=True`` (critic loss through
  ``torch.compile``; its compilation happens in the warm-up, outside the timing);
- ``loop``: the same RLPD update with 10 separate LayerNorm ``nn.Sequential`` critics
  evaluated in a Python loop (isolates the batching);
- ``sb3``: stock SB3 ``SAC`` with ``n_critics=10, gradient_steps=20`` (its default
  critic loop; note it also updates the actor 20 times per env step).

It also prints the **matmul bound**: the env steps/s that the ensemble's matrix
products alone allow (20 critic updates, each: forward of all members and of the
target pair, weight gradients of every layer, input gradients of all but the first,
timed as ``torch.bmm`` on tensors of those shapes; no layer norm, activations, optimizer,
actor or env). No implementation of this update on this CPU can exceed it.

Run: ``python benchmarks/bench_rlpd.py [--steps 20] [--arch 256 256 --arch 64 64]``.
"""

from __future__ import annotations

import argparse
import time
from functools import partial

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.torch_layers import create_mlp
from torch import nn

import lopal_envs  # noqa: F401  (registers the envs)
from lopal_baselines.rlpd import RLPD, RLPDPolicy
from lopal_baselines.rlpd.policies import DEFAULT_NET_ARCH
from lopal_envs.rollout import rollout


class LoopCritic(ContinuousCritic):
    """SB3's per-critic loop, with RLPD's LayerNorm and the ``ensemble_q`` interface."""

    def __init__(self, observation_space, action_space, net_arch, features_extractor,
                 features_dim, activation_fn=nn.ReLU, normalize_images=True, n_critics=10,
                 share_features_extractor=True):
        super().__init__(observation_space, action_space, net_arch, features_extractor,
                         features_dim, activation_fn, normalize_images, n_critics=0,
                         share_features_extractor=share_features_extractor)
        self.n_critics = n_critics
        in_dim = features_dim + int(np.prod(action_space.shape))
        self.q_networks = nn.ModuleList(
            nn.Sequential(*create_mlp(in_dim, 1, net_arch, activation_fn,
                                      post_linear_modules=[nn.LayerNorm]))
            for _ in range(n_critics))

    def ensemble_q(self, obs, actions, members=None):
        x = th.cat([self.extract_features(obs, self.features_extractor), actions], dim=1)
        nets = self.q_networks if members is None else [self.q_networks[int(i)] for i in members]
        return th.stack([q(x) for q in nets])

    def forward(self, obs, actions):
        return tuple(self.ensemble_q(obs, actions).unbind(0))


class LoopPolicy(RLPDPolicy):
    def make_critic(self, features_extractor=None):
        kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        return LoopCritic(**kwargs).to(self.device)


def _demos(env_id: str, n: int, seed: int):
    env = gym.make(env_id)
    rng = np.random.default_rng(seed)
    space = env.action_space

    def random_controller(obs, info):
        return rng.uniform(space.low, space.high).astype(np.float32)

    demos = [rollout(env, random_controller, seed=seed + i, max_steps=300) for i in range(n)]
    env.close()
    return demos


def steps_per_second(make_model, warmup: int, steps: int) -> tuple[float, float]:
    """Env steps per second of process CPU time and of wall time, after the warm-up.

    CPU time is what the ratios use: it does not count the time other processes take
    the cores (the project machines are shared), wall time does.
    """
    model = make_model()
    model.learn(warmup + 1)  # random steps, then the first update (allocations, caches)
    cpu, wall = time.process_time(), time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    return steps / (time.process_time() - cpu), steps / (time.perf_counter() - wall)


def matmul_bound(arch, obs_dim: int, act_dim: int, batch: int = 256, n_critics: int = 10,
                 n_target: int = 2, utd: int = 20, repeats: int = 20) -> float:
    """Env steps/s allowed by the critic updates' batched matmuls alone (best of 3)."""
    sizes = [obs_dim + act_dim, *arch, 1]
    calls = []  # (batch of matrices, rows, inner, cols) of each product of one update
    for e in (n_critics, n_target):  # forward: online members, target pair
        calls += [(e, batch, a, b) for a, b in zip(sizes[:-1], sizes[1:], strict=True)]
    layers = list(zip(sizes[:-1], sizes[1:], strict=True))
    calls += [(n_critics, a, batch, b) for a, b in layers]  # dW = x^T dy
    calls += [(n_critics, batch, b, a) for a, b in layers[1:]]  # dx = dy W^T
    operands = [(th.randn(e, m, k), th.randn(e, k, n)) for e, m, k, n in calls]
    best = float("inf")
    for _ in range(3):
        start = time.perf_counter()
        for _ in range(repeats):
            for x, w in operands:
                th.bmm(x, w)
        best = min(best, (time.perf_counter() - start) / repeats)
    return 1.0 / (utd * best)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="lopal/CarTrack-v0", help="env id")
    parser.add_argument("--steps", type=int, default=20, help="timed env steps per variant")
    parser.add_argument("--warmup", type=int, default=300, help="random steps before timing")
    parser.add_argument("--arch", type=int, nargs="+", action="append",
                        help="hidden sizes (repeatable); default: 256 256 and the project default")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    args = parser.parse_args(argv)
    th.set_num_threads(args.threads)
    archs = args.arch or [[256, 256], list(DEFAULT_NET_ARCH)]
    demos = _demos(args.env, 2, seed=0)
    common = dict(learning_starts=args.warmup, batch_size=256, buffer_size=20_000, seed=0,
                  device="cpu")

    print(f"env {args.env}, UTD 20, 10 critics, batch 256, {args.steps} timed steps, "
          f"{args.threads} torch thread(s)")
    print(f"{'net_arch':>10} {'batched':>9} {'compiled':>9} {'loop':>9} {'sb3':>9} "
          f"{'matmul bound':>13} {'compiled/batched':>17} {'batched/loop':>13} "
          f"{'batched/sb3':>12} {'compiled/bound':>15}   (env steps per CPU second; wall)")
    space = gym.make(args.env)
    obs_dim, act_dim = space.observation_space.shape[0], space.action_space.shape[0]
    rlpd_kwargs = dict(common, utd=20, replay_buffer_kwargs={"demos": demos})
    for arch in archs:
        policy_kwargs = {"net_arch": arch, "n_critics": 10}
        variants = (
            partial(RLPD, RLPDPolicy, gym.make(args.env), policy_kwargs=policy_kwargs,
                    **rlpd_kwargs),
            partial(RLPD, RLPDPolicy, gym.make(args.env), policy_kwargs=policy_kwargs,
                    compile_critic=True, **rlpd_kwargs),
            partial(RLPD, LoopPolicy, gym.make(args.env), policy_kwargs=policy_kwargs,
                    **rlpd_kwargs),
            partial(SAC, "MlpPolicy", gym.make(args.env), train_freq=1, gradient_steps=20,
                    policy_kwargs=policy_kwargs, **common),
        )
        cpu, wall = zip(*(steps_per_second(make, args.warmup, args.steps) for make in variants),
                        strict=True)
        bound = matmul_bound(arch, obs_dim, act_dim)
        print(f"{'x'.join(map(str, arch)):>10} {cpu[0]:9.2f} {cpu[1]:9.2f} {cpu[2]:9.2f} "
              f"{cpu[3]:9.2f} {bound:13.2f} {cpu[1] / cpu[0]:17.2f} {cpu[0] / cpu[2]:13.2f} "
              f"{cpu[0] / cpu[3]:12.2f} {cpu[1] / bound:15.2f}   (wall: "
              + " ".join(f"{w:.2f}" for w in wall) + " steps/s)")


if __name__ == "__main__":
    main()
