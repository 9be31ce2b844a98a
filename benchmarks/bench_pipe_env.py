"""Throughput of ``lopal/PipeTrace-v0`` against a minimal raw PyBullet impedance loop.

Both run on the same robot in the same scene, in the same process, interleaved: the raw
loop does only joint-state read + Jacobian + inverse dynamics (on the controller's model
client, as the env: PyBullet's inverse dynamics cannot take the arm with its rotor
inertias) + torque command + physics step per 1 kHz control step, holding the probe still
1 mm above the pipe, with the env's default joint friction (velocity motors) in the
physics of both; the env adds
the impedance law, energy tank, nullspace task, desired-pose integration and, once per
policy step, sensing, penalty, progress, observation and info. "holding" is the same
physical situation as the raw loop (the ratio the speed goal refers to); "tracing" and
"user" add the cost of the probe-pipe contact in the physics (and of the simulated user).

    python benchmarks/bench_pipe_env.py [--steps 600] [--repeats 3] [--ship]

``--ship`` writes the figures into the script's row of ``docs/results/benchmarks.csv``
(``benchmarks/_ship.py``).
"""

from __future__ import annotations

import argparse
import functools
import time

import numpy as np
import pybullet
from _ship import add_options, destination, ship
from tqdm import tqdm

from lopal_envs._parser import positive_int
from lopal_envs.pipe.env import PipeTraceEnv
from lopal_envs.pipe.robot import ARM_JOINTS, TIP_LINK
from lopal_envs.pipe.task import PIPE_RADIUS, TIP_RADIUS


def raw_loop(env: PipeTraceEnv, n: int) -> float:
    """Control steps per second of the minimal loop on ``env``'s robot and scene."""
    env.reset(seed=0)
    cid, uid = env.sim.client._client, env.robot.uid
    mid, model = env.robot.model._client, env.robot.model_uid
    states = functools.partial(pybullet.getJointStates, physicsClientId=cid)
    jacobian = functools.partial(pybullet.calculateJacobian, physicsClientId=mid)
    inverse_dynamics = functools.partial(pybullet.calculateInverseDynamics, physicsClientId=mid)
    command = functools.partial(pybullet.setJointMotorControlArray, physicsClientId=cid)
    step = functools.partial(pybullet.stepSimulation, physicsClientId=cid)
    zeros, origin = [0.0] * 7, [0.0, 0.0, 0.0]
    start = time.perf_counter()
    for _ in range(n):
        js = states(uid, ARM_JOINTS)
        q, qd = [s[0] for s in js], [s[1] for s in js]
        jacobian(model, TIP_LINK, origin, q, qd, zeros)
        tau = inverse_dynamics(model, q, qd, zeros)
        command(uid, ARM_JOINTS, pybullet.TORQUE_CONTROL, forces=tau)
        step()
    return n / (time.perf_counter() - start)


def tracer(env: PipeTraceEnv):
    """Scripted controller sliding the probe along the pipe's top (5 cm/s, in contact)."""
    pipe = env.pipe

    def controller(info):
        pos = info["pose"][:3]
        s = pipe.project(pos[None])[1][0]
        t = pipe.tangent(s)
        ahead = min(s + 0.01, pipe.length)
        err = pipe.at(ahead) + pipe.top_normal(ahead) * (PIPE_RADIUS + TIP_RADIUS - 0.003) - pos
        v = 0.05 * t + 20.0 * (err - (err @ t) * t)
        return env.twist_to_action(np.concatenate([v, -5.0 * info["pose"][3:]]))
    return controller


def env_loop(env: PipeTraceEnv, n_env_steps: int, controller) -> float:
    """Control (1 kHz) steps per second of the env, excluding resets."""
    _, info = env.reset(seed=0)
    elapsed = 0.0
    for _ in range(n_env_steps):
        action = controller(info)
        start = time.perf_counter()
        _, _, terminated, _, info = env.step(action)
        elapsed += time.perf_counter() - start
        if terminated:
            _, info = env.reset(seed=0)
    return n_env_steps * env.n_substeps / elapsed


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=positive_int, default=600,
                        help="env steps per measurement (x10 control steps; default 600)")
    parser.add_argument("--repeats", type=positive_int, default=3,
                        help="interleaved repetitions; the best of each is reported (default 3)")
    add_options(parser)
    args = parser.parse_args(argv)
    if args.steps < 1 or args.repeats < 1:
        parser.error("--steps and --repeats must be positive")

    plain, with_user = PipeTraceEnv(), PipeTraceEnv(user="P1")
    hold = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])  # stiff, still: as the raw loop
    gc = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0])  # gravity compensation
    rows = {
        "raw": ("raw PyBullet loop (no contact)", lambda: raw_loop(plain, args.steps * 10)),
        "hold": ("env, holding (no contact)", lambda: env_loop(plain, args.steps, lambda i: hold)),
        "trace": ("env, scripted tracing", lambda: env_loop(plain, args.steps, tracer(plain))),
        "user": ("env, user P1 in GC mode", lambda: env_loop(with_user, args.steps,
                                                             lambda i: gc)),
    }
    results = {name: [] for name in rows}
    for _ in tqdm(range(args.repeats), desc="repeats"):
        for name, (_, run) in rows.items():
            results[name].append(run())
    plain.close()
    with_user.close()

    raw = max(results["raw"])
    print(f"{'loop':34s} {'control steps/s':>16s} {'x real time':>12s} {'vs raw':>8s}")
    for name, (label, _) in rows.items():
        best = max(results[name])
        print(f"{label:34s} {best:16,.0f} {best / 1000.0:12.1f} {best / raw:8.2f}")
    print("(env rows: env.step only, the controller's own time excluded; policy rate 100 Hz,"
          " so env steps/s = control steps/s / 10)")
    folder = destination(args)
    if folder:
        ship(folder, __file__, argv, summary({name: max(rates) for name, rates in results.items()}))


def summary(best: dict) -> dict:
    """The row of ``docs/results/benchmarks.csv`` from the best control steps/s of every
    loop (``raw``, ``hold``, ``trace``, ``user``)."""
    k = {name: rate / 1e3 for name, rate in best.items()}
    envs = [k["hold"], k["trace"], k["user"]]
    ratios = [rate / k["raw"] for rate in envs]
    return {"headline": f"{min(envs):.1f}-{max(envs):.1f}k 1 kHz control steps/s "
                        f"({min(ratios):.2f}-{max(ratios):.2f}x a raw PyBullet loop)",
            "measured": f"{k['hold']:.1f}k control steps/s holding, {k['trace']:.1f}k tracing in "
                        f"contact, {k['user']:.1f}k with user P1 in GC (FR3 friction on; "
                        f"{min(envs):.1f}-{max(envs):.1f}x real time)",
            "baseline": " / ".join(f"{r:.2f}x" for r in ratios)
                        + f" a raw PyBullet impedance loop ({k['raw']:.1f}k)"}


if __name__ == "__main__":
    main()
