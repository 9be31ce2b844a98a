"""What ``lopal-train-rlpd`` needs before training, without torch or stable-baselines3.

A run's options, its env, its leaderboard key and the checks of its run folder (the
resume options, the folder's lock), and :class:`CheckpointError`, which they raise: the
command line parses, validates and rejects a bad argument or run folder with these
alone, so that it answers in a fraction of the second torch takes to import.
:mod:`lopal_baselines.rlpd.run`, :mod:`~lopal_baselines.rlpd.checkpoint` and
:mod:`~lopal_baselines.rlpd.policies` import them from here and offer them under their
own names too.
"""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
from filelock import FileLock, Timeout

import lopal_envs  # noqa: F401  (registers the lopal/ envs, which --env names)
from lopal import Demonstration
from lopal_baselines.rlpd.demos import LocalPerformanceReward, replay_rewards
from lopal_envs.experiments.leaderboard import Schema, format_value
from lopal_envs.experiments.provenance import demo_set_hash

__all__ = ["DEFAULT_NET_ARCH", "RESUME_FIXED", "SCHEMA", "CheckpointError", "check_resume",
           "config", "hold_run_lock", "leaderboard_key", "make_env", "replayed_demos",
           "run_lock"]

# Project default for low-dimensional state; the official RLPD code uses [256, 256]
# (pass ``net_arch=[256, 256]``). See benchmarks/bench_rlpd.py for the throughput.
DEFAULT_NET_ARCH = [64, 64]


class CheckpointError(RuntimeError):
    """A run folder or checkpoint is missing, corrupt, in use by another run, or cannot
    be resumed exactly."""


SCHEMA = Schema.for_study("rlpd", ("env", "env_kwargs", "demos", "demo_set", "method",
                                   "params", "n_demos", "session", "seed"))
# Hyperparameters recorded in the leaderboard's "params" column.
_PARAMS = ["utd", "n_critics", "n_target_critics", "net_arch", "batch_size", "learning_starts",
           "gamma", "lp_weight", "lp_window", "success_progress", "normalize_observations"]
# Options a resumed run must share with the run it continues (--steps may grow).
RESUME_FIXED = ["env", "env_kwargs", "demos", "seed", "utd", "n_critics", "n_target_critics",
                "net_arch", "batch_size", "learning_starts", "buffer_size", "lp_weight",
                "lp_window", "gamma", "success_progress", "normalize_observations",
                "replay_demo_rewards"]
# Values of options added later, for run folders written before them.
_LEGACY_DEFAULTS = {"normalize_observations": False, "replay_demo_rewards": False}


def make_env(args, shaped: bool) -> gym.Env:
    """The env of ``args.env`` / ``args.env_kwargs``; ``shaped``: with the run's
    local-performance reward term."""
    env = gym.make(args.env, **args.env_kwargs)
    if shaped and args.lp_weight:
        env = LocalPerformanceReward(env, weight=args.lp_weight, q=args.lp_window)
    return env


def config(args) -> dict:
    """What ``config.json`` records of ``args``: every option that shapes the run."""
    # how fast a run goes, not what it computes: free to change on --resume
    return {k: v for k, v in vars(args).items()
            if k not in ("resume", "quiet", "threads", "compile", "demo_paths", "seeds",
                         "backend", "address", "jobs")}


def replayed_demos(args, demos: list[Demonstration], paths: list[str]) -> list[Demonstration]:
    """The demos with the training env's rewards (:func:`replay_rewards`), each replayed
    with the kwargs it was recorded with, overridden by ``--env-kwargs``, and no early
    termination (a replay must run to the demo's end)."""
    envs: dict[str, gym.Env] = {}
    out = []
    try:
        for demo, path in zip(demos, paths, strict=True):
            kwargs = {**demo.meta.get("env_kwargs", {}), **args.env_kwargs}
            key = json.dumps(kwargs, sort_keys=True, default=str)
            if key not in envs:
                env = gym.make(args.env, **kwargs)
                if getattr(env.unwrapped, "terminate_on_penalty", False):
                    env.close()
                    env = gym.make(args.env, **{**kwargs, "terminate_on_penalty": False})
                envs[key] = env
            out.append(replay_rewards(demo, envs[key].unwrapped, name=path))
    finally:
        for env in envs.values():
            env.close()
    return out


def check_resume(args, out: Path) -> None:
    """A --resume matches the run in ``out``; a fresh run does not overwrite one.

    Raises
    ------
    CheckpointError
        One line naming the folder and what is wrong.
    """
    config_path = out / "config.json"
    if args.resume:
        if not config_path.exists():
            raise CheckpointError(f"--resume: {out} holds no run (no config.json)")
        try:
            saved = json.loads(config_path.read_text())
            if not isinstance(saved, dict):
                raise ValueError("not a JSON object")
        except (OSError, ValueError) as exc:
            raise CheckpointError(f"--resume: {config_path} is corrupt "
                                  f"({' '.join(str(exc).split())})") from exc
        saved, current = {**_LEGACY_DEFAULTS, **saved}, config(args)
        changed = [k for k in RESUME_FIXED if saved.get(k) != current.get(k)]
        if changed:
            raise CheckpointError(
                f"--resume: options differ from the run in {out}: "
                + ", ".join(f"{k} ({saved.get(k)!r} -> {current.get(k)!r})"
                            for k in changed))
    elif (out / "checkpoints" / "latest").exists():
        raise CheckpointError(f"{out} already holds a run; pass --resume to continue it or "
                              "use another --out")


def hold_run_lock(out: Path, what: str) -> FileLock:
    """:func:`run_lock` of ``out``, taken (the caller releases it).

    Raises
    ------
    CheckpointError
        If another run holds it (``what`` names the folder's role in the message).
    """
    lock = run_lock(out)
    try:
        lock.acquire(timeout=0)
    except Timeout:
        raise CheckpointError(f"{what} {out}: another lopal-train-rlpd is running in it "
                              f"(lock {lock.lock_file})") from None
    return lock


def run_lock(out: Path) -> FileLock:
    """The exclusive lock of a run folder (a file beside it, so that it exists before
    the folder does and holds nothing inside it)."""
    out = Path(out).resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    return FileLock(str(out.parent / f".{out.name}.lock"))


def leaderboard_key(args, demos: list[Demonstration]) -> dict:
    """The key columns of a run's leaderboard row."""
    return {
        "env": args.env.split(":", 1)[-1], "env_kwargs": format_value(args.env_kwargs),
        "demos": str(args.demos), "demo_set": demo_set_hash(demos), "method": "rlpd",
        "params": format_value({k: getattr(args, k) for k in _PARAMS}),
        "n_demos": len(demos), "session": args.session, "seed": args.seed,
    }
