"""RLPD training throughput against the matmul bound: the update paths in the same run.

Env steps per second at UTD 20 with 10 critics (batch 256), after the random warm-up,
for these variants (``--variants``, default the first three), measured in the same run:

- ``eager``: :class:`lopal_baselines.rlpd.RLPD` with ``compile_critic=False`` (the
  default: autograd, fused Adam, ``_foreach`` Polyak update; the batched ensemble);
- ``loss``: ``compile_critic="loss"``, what ``--compile`` did before issue 24 (the
  critic loss's forward and backward through ``torch.compile``; the old path);
- ``step``: ``compile_critic=True`` (each critic update, loss, gradients, Adam and
  Polyak, one compiled :func:`~lopal_baselines.rlpd.sac.critic_step`; the new path);
- ``loop``: the eager update with 10 separate LayerNorm ``nn.Sequential`` critics
  evaluated in a Python loop (isolates the batching);
- ``sb3``: stock SB3 ``SAC`` with ``n_critics=10, gradient_steps=20`` (its default
  critic loop; note it also updates the actor 20 times per env step).

The **matmul bound** is the env steps/s that the ensemble's matrix products alone allow
(20 critic updates, each: forward of all members and of the target pair, weight
gradients of every layer, input gradients of all but the first, timed as ``torch.bmm``
on tensors of those shapes; no layer norm, activations, optimizer, actor or env). No
implementation of this update on this CPU can exceed it. It is measured before and after
every variant and the best is used (the machines are shared: a busy neighbour slows the
matrix products more than the rest), and each rate is the best of ``--repeats`` timed
chunks; the ratios to the bound are what to compare across machines. ``first update``
is the CPU time of the warm-up's first update, which includes compiling.

Run: ``python benchmarks/bench_rlpd.py [--steps 20] [--arch 64 64 --arch 256 256]
[--variants eager loss step loop sb3] [--ship]``; ``--ship`` (the project default net_arch
and the three update paths among those timed) writes the rates into
``docs/results/bench_rlpd.csv`` and the script's row of ``docs/results/benchmarks.csv``
(``benchmarks/_ship.py``).
"""

from __future__ import annotations

import argparse
import time
from functools import partial

import gymnasium as gym
import numpy as np
import torch as th
from _ship import add_options, destination, ship
from stable_baselines3 import SAC
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.torch_layers import create_mlp
from torch import nn

import lopal_envs  # noqa: F401  (registers the envs)
from lopal_baselines.rlpd import RLPD, RLPDPolicy
from lopal_baselines.rlpd.policies import DEFAULT_NET_ARCH
from lopal_envs._parser import positive_int
from lopal_envs.rollout import rollout

#: the update paths the shipped table compares: eager, the compiled loss, the compiled step
PATHS = ("eager", "loss", "step")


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


def steps_per_second(make_model, warmup: int, steps: int, repeats: int
                     ) -> tuple[float, float, float]:
    """Env steps per second of process CPU time and of wall time, after the warm-up.

    The best of ``repeats`` chunks of ``steps`` env steps each; also the CPU seconds of
    the warm-up's first update (compilation included). CPU time is what the ratios use:
    it does not count the time other processes take the cores (the project machines are
    shared), wall time does.
    """
    model = make_model()
    model.learn(warmup)  # random steps only
    cpu = time.process_time()
    model.learn(1, reset_num_timesteps=False)  # the first update (allocations, compiling)
    first = time.process_time() - cpu
    best_cpu = best_wall = 0.0
    for _ in range(repeats):
        cpu, wall = time.process_time(), time.perf_counter()
        model.learn(steps, reset_num_timesteps=False)
        best_cpu = max(best_cpu, steps / (time.process_time() - cpu))
        best_wall = max(best_wall, steps / (time.perf_counter() - wall))
    return best_cpu, best_wall, first


def matmul_bound(arch, obs_dim: int, act_dim: int, batch: int = 256, n_critics: int = 10,
                 n_target: int = 2, utd: int = 20, repeats: int = 20) -> float:
    """Env steps/s allowed by the critic updates' batched matmuls alone (best of 3).

    Per second of process CPU time, as the variants' rates (wall time would count the
    other processes on a shared machine against the bound only).
    """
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
        start = time.process_time()
        for _ in range(repeats):
            for x, w in operands:
                th.bmm(x, w)
        best = min(best, (time.process_time() - start) / repeats)
    return 1.0 / (utd * best)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="lopal/CarTrack-v0", help="env id")
    parser.add_argument("--steps", type=positive_int, default=20, help="timed env steps per chunk")
    parser.add_argument("--repeats", type=positive_int, default=3, help="timed chunks per variant (best)")
    parser.add_argument("--warmup", type=int, default=300, help="random steps before timing")
    parser.add_argument("--arch", type=int, nargs="+", action="append",
                        help="hidden sizes (repeatable); default: the project default and 256 256")
    parser.add_argument("--variants", nargs="+", default=["eager", "loss", "step"],
                        choices=["eager", "loss", "step", "loop", "sb3"], help="what to time")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    add_options(parser)
    args = parser.parse_args(argv)
    th.set_num_threads(args.threads)
    archs = args.arch or [list(DEFAULT_NET_ARCH), [256, 256]]
    folder = destination(args)
    if folder and not (list(DEFAULT_NET_ARCH) in archs and set(PATHS) <= set(args.variants)):
        parser.error(f"--ship needs the default --arch {' '.join(map(str, DEFAULT_NET_ARCH))} "
                     f"and the variants {' '.join(PATHS)}")
    demos = _demos(args.env, 2, seed=0)
    common = dict(learning_starts=args.warmup, batch_size=256, buffer_size=20_000, seed=0,
                  device="cpu")
    space = gym.make(args.env)
    obs_dim, act_dim = space.observation_space.shape[0], space.action_space.shape[0]
    rlpd_kwargs = dict(common, utd=20, replay_buffer_kwargs={"demos": demos})
    print(f"env {args.env}, UTD 20, 10 critics, batch 256, best of {args.repeats} x "
          f"{args.steps} timed steps, {args.threads} torch thread(s); env steps per CPU "
          "second, its ratio to the matmul bound, the first update's CPU seconds")
    table = []
    for arch in archs:
        policy_kwargs = {"net_arch": arch, "n_critics": 10}
        makers = {
            "eager": partial(RLPD, RLPDPolicy, gym.make(args.env), policy_kwargs=policy_kwargs,
                             **rlpd_kwargs),
            "loss": partial(RLPD, RLPDPolicy, gym.make(args.env), policy_kwargs=policy_kwargs,
                            compile_critic="loss", **rlpd_kwargs),
            "step": partial(RLPD, RLPDPolicy, gym.make(args.env), policy_kwargs=policy_kwargs,
                            compile_critic=True, **rlpd_kwargs),
            "loop": partial(RLPD, LoopPolicy, gym.make(args.env), policy_kwargs=policy_kwargs,
                            **rlpd_kwargs),
            "sb3": partial(SAC, "MlpPolicy", gym.make(args.env), train_freq=1,
                           gradient_steps=20, policy_kwargs=policy_kwargs, **common),
        }
        bounds = [matmul_bound(arch, obs_dim, act_dim)]
        rates = {}
        for name in args.variants:
            rates[name] = steps_per_second(makers[name], args.warmup, args.steps, args.repeats)
            bounds.append(matmul_bound(arch, obs_dim, act_dim))
        bound = max(bounds)
        print(f"net_arch {'x'.join(map(str, arch))}: matmul bound {bound:.2f} env steps/s "
              f"(measured {' '.join(f'{b:.1f}' for b in bounds)})")
        for name, (cpu, wall, first) in rates.items():
            print(f"  {name:>6} {cpu:8.2f} steps/s  {cpu / bound:5.2f}x bound  "
                  f"(wall {wall:.2f} steps/s, first update {first:.1f} s)")
        for new, old in (("step", "loss"), ("step", "eager"), ("loss", "eager"),
                         ("eager", "loop"), ("eager", "sb3")):
            if new in rates and old in rates:
                print(f"  {new}/{old} {rates[new][0] / rates[old][0]:.2f}")
        table += table_rows(arch, bound, {name: cpu for name, (cpu, _, _) in rates.items()})
    if folder:
        ship(folder, __file__, argv, summary(table), tables={"bench_rlpd.csv": table})


def table_rows(arch: list[int], bound: float, rates: dict) -> list[dict]:
    """The rows of ``docs/results/bench_rlpd.csv`` of one net_arch: each variant's env
    steps per CPU second (``rates``) and its ratio to the matmul ``bound``."""
    note = "default" if list(arch) == list(DEFAULT_NET_ARCH) else ""
    return [{"net_arch": "x".join(map(str, arch)), "note": note, "variant": name,
             "steps_per_s": f"{rate:.2f}", "ratio_to_bound": f"{rate / bound:.3f}",
             "matmul_bound": f"{bound:.4g}"} for name, rate in rates.items()]


def summary(table: list[dict]) -> dict:
    """The row of ``docs/results/benchmarks.csv``: the update paths (:data:`PATHS`) at
    the default net_arch against its matmul bound, from :func:`table_rows`' rows."""
    rate = {r["variant"]: float(r["steps_per_s"]) for r in table if r["note"] == "default"}
    default = next(r for r in table if r["note"] == "default")
    eager, loss, step = (rate[name] for name in PATHS)
    bound = float(default["matmul_bound"])
    return {"headline": f"{step / bound:.2f}x the matmul bound at UTD 20 with `--compile` "
                        f"({step / loss:.2f}x the previous `--compile`, {step / eager:.2f}x eager)",
            "measured": f"{default['net_arch']}, UTD 20, 10 critics: {step:.2f} env steps/s with "
                        f"`--compile` (one compiled critic step), {loss:.2f} the previous "
                        f"compiled loss, {eager:.2f} eager",
            "baseline": f"{step / bound:.2f}x the matmul bound of the same run ({bound:.3g})"}


if __name__ == "__main__":
    main()
