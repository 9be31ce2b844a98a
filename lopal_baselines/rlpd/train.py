"""``lopal-train-rlpd``: train the RLPD baseline with checkpoints that resume exactly.

Writes into ``--out``: ``config.json``, ``episodes.csv`` (one row per training episode),
``eval.csv`` (one row per evaluation), ``checkpoints/`` (see
:mod:`lopal_baselines.rlpd.checkpoint`), ``tensorboard/`` if TensorBoard is installed,
and one row in the leaderboard CSV when the run ends: the number of episodes and env
steps until the first penalty-free complete training episode; ``training.png``, the
learning curve (:func:`lopal_envs.experiments.plots.plot_training`). The CSVs are written
through the experiments layer's leaderboard (file-locked, each row once, a ``seed``
column), and the whole run holds an exclusive lock on ``--out`` (``.<out>.lock`` beside
it): a second launch into the same folder is refused while the first one runs.

``--seeds K1 K2 ...`` trains one such run per seed, each in ``OUT/seed_<k>`` with its
own lock, checkpoints and exact resume, on the runner's backends (``--backend local``
with ``--jobs`` processes, or ``--backend ray [--address ...]``), and writes the
summary over the seeds (:mod:`lopal_baselines.rlpd.seeds`).
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import json
import math
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th
from filelock import FileLock, Timeout
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv
from tqdm import tqdm

import lopal
import lopal_envs  # registers the lopal/ envs, which --env names without a module prefix
from lopal import Demonstration, DemonstrationError
from lopal.atomic import atomic_write
from lopal_baselines.rlpd.checkpoint import (
    CheckpointError,
    EpisodeRecorder,
    episode_complete,
    latest_checkpoint,
    load_checkpoint,
    remove_stale_temporaries,
    save_checkpoint,
)
from lopal_baselines.rlpd.demos import (
    LocalPerformanceReward,
    observation_statistics,
    replay_rewards,
)
from lopal_baselines.rlpd.policies import DEFAULT_NET_ARCH, StandardizedObservation
from lopal_baselines.rlpd.sac import RLPD
from lopal_envs.cli.arguments import OneLineParser, nonnegative_int, one_line, positive_int
from lopal_envs.cli.backend import add_backend_options
from lopal_envs.experiments.leaderboard import Leaderboard, Schema, format_value
from lopal_envs.experiments.provenance import demo_set_hash

__all__ = ["EPISODE_COLUMNS", "EVAL_COLUMNS", "SCHEMA", "build_parser",
           "demo_buffer_kwargs", "leaderboard_key", "main", "run_lock", "train", "train_run"]

EPISODE_COLUMNS = ["seed", "episode", "timesteps", "return", "length", "penalty", "progress",
                   "complete"]
EVAL_COLUMNS = ["seed", "timesteps", "episodes", "return", "penalty", "progress", "length",
                "complete_fraction", "penalty_free_complete_fraction"]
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


def _json_object(text: str) -> dict:
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise argparse.ArgumentTypeError(f"not valid JSON ({exc})") from exc
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError("must be a JSON object, e.g. '{\"track\": 7}'")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="lopal-train-rlpd",
        description="Train RLPD (SAC + symmetric demo sampling, LayerNorm critic ensemble, "
                    "high UTD) on a LOPAL env from its demonstrations; checkpoints atomically "
                    "and resumes a killed run exactly (--resume).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--env", default="lopal/CarTrack-v0",
                        help="Gymnasium env id (lopal envs register on import; "
                             "'module:id' imports module first)")
    parser.add_argument("--env-kwargs", default={}, type=_json_object,
                        help="JSON dict of keyword arguments for gym.make, e.g. '{\"track\": 7}'")
    parser.add_argument("--demos", default=None,
                        help="folder of .npz demonstrations; None: the env's shipped set")
    parser.add_argument("--steps", type=positive_int, default=200_000, help="total env steps")
    parser.add_argument("--out", required=True, help="run folder (created)")
    seeds = parser.add_mutually_exclusive_group()
    seeds.add_argument("--seed", type=nonnegative_int, default=0,
                       help="seed of everything random")
    seeds.add_argument("--seeds", type=nonnegative_int, nargs="+", default=None,
                       metavar="SEED",
                       help="one run per seed, each in OUT/seed_<SEED> (own lock, "
                            "checkpoints, --resume); the rows go to the leaderboard, the "
                            "summary over the seeds to OUT/seeds_summary.csv and "
                            "OUT/seeds.png")
    parser.add_argument("--eval-every", type=nonnegative_int, default=10_000,
                        help="env steps between evaluations (0: only at the end)")
    parser.add_argument("--eval-episodes", type=positive_int, default=1,
                        help="deterministic-policy episodes per evaluation")
    parser.add_argument("--checkpoint-every", type=nonnegative_int, default=10_000,
                        help="env steps between checkpoints (0: only at the end)")
    parser.add_argument("--keep-checkpoints", type=positive_int, default=2,
                        help="number of checkpoints kept")
    parser.add_argument("--resume", action="store_true",
                        help="continue the run in --out from its last checkpoint")
    parser.add_argument("--utd", type=positive_int, default=20,
                        help="critic updates per env step")
    parser.add_argument("--n-critics", type=positive_int, default=10,
                        help="critic ensemble size")
    parser.add_argument("--n-target-critics", type=positive_int, default=2,
                        help="random subset of target critics whose minimum is the TD target")
    parser.add_argument("--net-arch", type=positive_int, nargs="+", default=DEFAULT_NET_ARCH,
                        help="hidden layer sizes of actor and critics (official RLPD: 256 256)")
    parser.add_argument("--batch-size", type=positive_int, default=256,
                        help="batch size (half demonstrations, half online)")
    parser.add_argument("--learning-starts", type=nonnegative_int, default=5000,
                        help="uniformly random env steps before the first update")
    parser.add_argument("--buffer-size", type=positive_int, default=1_000_000,
                        help="online replay buffer capacity")
    parser.add_argument("--gamma", type=float, default=0.99, help="discount")
    parser.add_argument("--lp-weight", type=float, default=1.0,
                        help="weight of the local-performance reward term w * (l_t - 1), "
                             "added to demo and online rewards alike (0: the env's reward)")
    parser.add_argument("--lp-window", type=nonnegative_int, default=0,
                        help="half-window q of the trailing local performance l_t")
    parser.add_argument("--replay-demo-rewards", action=argparse.BooleanOptionalAction,
                        default=True,
                        help="recompute the demos' rewards by replaying their actions in the "
                             "training env (its reward function: --env-kwargs), written to "
                             "OUT/demos/; off: the rewards recorded in the files")
    parser.add_argument("--normalize-observations", action=argparse.BooleanOptionalAction,
                        default=True,
                        help="standardise the networks' inputs with the demonstrations' "
                             "observation mean and std (fixed, saved with the policy)")
    parser.add_argument("--success-progress", type=float, default=1.0,
                        help="final info['progress'] at which a terminated episode counts "
                             "as complete (envs that report info['is_success'] use that)")
    parser.add_argument("--leaderboard", default=None,
                        help="leaderboard CSV to append the result row to; None: "
                             "OUT/leaderboard.csv")
    parser.add_argument("--session", type=nonnegative_int, default=0,
                        help="session label in the leaderboard")
    parser.add_argument("--threads", type=positive_int, default=1,
                        help="torch CPU threads (at 64x64 a second thread gains little; "
                             "threads thrash when other jobs share the cores)")
    parser.add_argument("--compile", action="store_true",
                        help="run the critic update through torch.compile (needs a C++ "
                             "compiler; ~1.3-1.5x faster on a CPU, falls back to eager)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    g = parser.add_argument_group("several seeds (--seeds)")
    add_backend_options(g, "seeds")
    g.add_argument("--jobs", type=positive_int, default=None,
                   help="seeds trained at once (each uses --threads CPUs); default 1, or "
                        "with --address every CPU of the cluster")
    return parser


def _tensorboard_available() -> bool:
    return importlib.util.find_spec("tensorboard") is not None


def _make_env(args, shaped: bool) -> gym.Env:
    env = gym.make(args.env, **args.env_kwargs)
    if shaped and args.lp_weight:
        env = LocalPerformanceReward(env, weight=args.lp_weight, q=args.lp_window)
    return env


def _default_demos_dir(env_id: str) -> Path:
    try:
        return lopal_envs.default_demos_dir(env_id.split(":", 1)[-1])
    except KeyError as exc:
        raise SystemExit(f"lopal-train-rlpd: no shipped demonstrations for {env_id}; "
                         "pass --demos DIR") from exc


def _log(path: Path, columns: list[str], key_columns: list[str]) -> Leaderboard:
    """A training log CSV, written like a leaderboard (locked, each key once)."""
    return Leaderboard(path, columns, key_columns)


def _truncate_log(path: Path, max_timesteps: int) -> None:
    """Drop rows logged after the checkpoint a run resumes from (they will be redone)."""
    if not path.exists():
        return
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        return
    header, body = rows[0], rows[1:]
    col = header.index("timesteps")
    kept = [r for r in body if len(r) == len(header) and int(r[col]) <= max_timesteps]
    with atomic_write(path, "w", newline="") as fh:
        csv.writer(fh, lineterminator="\n").writerows([header, *kept])


def evaluate(model, env: gym.Env, n_episodes: int, seed: int, success_progress: float) -> dict:
    """Run the deterministic actor for ``n_episodes`` (reset seeds ``seed + i``).

    Returns
    -------
    dict
        Means over episodes of the env's ``return``, ``penalty`` (sum of step
        penalties), final ``progress`` and ``length``; ``complete_fraction`` and
        ``penalty_free_complete_fraction``.
    """
    rows = []
    for i in range(n_episodes):
        obs, info = env.reset(seed=seed + i)
        total = penalty = 0.0
        length = 0
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, info = env.step(action)
            total += float(reward)
            penalty += float(info["penalty"])
            length += 1
            done = terminated or truncated
        complete = episode_complete(info, terminated, success_progress)
        rows.append((total, penalty, float(info["progress"]), length, complete,
                     complete and penalty == 0.0))
    r = np.array(rows, dtype=np.float64)
    return {"return": r[:, 0].mean(), "penalty": r[:, 1].mean(), "progress": r[:, 2].mean(),
            "length": r[:, 3].mean(), "complete_fraction": r[:, 4].mean(),
            "penalty_free_complete_fraction": r[:, 5].mean()}


class TrainingMonitor(BaseCallback):
    """Logs episodes, evaluates, checkpoints, and finds the first penalty-free episode.

    Evaluations and checkpoints happen at the start of a rollout, when the step that
    reached the interval has been stored and trained on, so a checkpoint is a
    consistent state.
    """

    def __init__(self, args, out: Path, recorder: EpisodeRecorder, eval_env: gym.Env,
                 state: dict, progress: tqdm | None):
        super().__init__()
        self.args, self.out, self.recorder, self.eval_env = args, out, recorder, eval_env
        self.state = state
        self.progress = progress
        self.episode_log = _log(out / "episodes.csv", EPISODE_COLUMNS, ["seed", "episode"])
        self.eval_log = _log(out / "eval.csv", EVAL_COLUMNS, ["seed", "timesteps"])

    def _on_step(self) -> bool:
        if self.progress is not None:
            self.progress.update(1)
        for info in self.locals["infos"]:
            episode = info.get("lopal_episode")
            if episode is None:
                continue
            self.state["episodes"] += 1
            row = {"seed": self.args.seed, "episode": self.state["episodes"],
                   "timesteps": self.model.num_timesteps, **episode}
            self.episode_log.append([row])
            if self.state["first_penalty_free"] is None and episode["complete"] \
                    and episode["penalty"] == 0.0:
                self.state["first_penalty_free"] = {"episodes": self.state["episodes"],
                                                    "steps": self.model.num_timesteps}
            if self.progress is not None:
                self.progress.set_postfix(ep=self.state["episodes"], ret=f"{episode['return']:.1f}",
                                          pen=f"{episode['penalty']:.0f}")
        return True

    def evaluate_now(self) -> None:
        result = evaluate(self.model, self.eval_env, self.args.eval_episodes,
                          seed=self.args.seed + 1_000_003, success_progress=self.args.success_progress)
        self.state["last_eval"] = result
        t = self.model.num_timesteps
        row = {"seed": self.args.seed, "timesteps": t, "episodes": self.state["episodes"],
               **result}
        self.eval_log.append([row])
        logger = getattr(self.model, "_logger", None)  # unset if learn() never ran
        if logger is not None:
            for key, value in result.items():
                logger.record(f"eval/{key}", value)
            logger.dump(t)

    def checkpoint_now(self) -> None:
        save_checkpoint(self.out / "checkpoints", self.model, self.recorder, self.state,
                        keep=self.args.keep_checkpoints)

    def _on_rollout_start(self) -> None:
        t = self.model.num_timesteps
        if self.args.eval_every and t >= self.state["next_eval"]:
            self.evaluate_now()
            self.state["next_eval"] = (t // self.args.eval_every + 1) * self.args.eval_every
        if self.args.checkpoint_every and t >= self.state["next_checkpoint"]:
            self.state["next_checkpoint"] = (t // self.args.checkpoint_every + 1) \
                * self.args.checkpoint_every
            self.checkpoint_now()


def demo_buffer_kwargs(args, demo_paths: list[str], env: gym.Env) -> dict:
    """``replay_buffer_kwargs`` of the run: the demos, scored and cut like online episodes.

    Demo rewards get the same local-performance term as the online env, and where the
    env ends an episode at the first penalty (``env.unwrapped.terminate_on_penalty``)
    penalised demo transitions are terminal too.
    """
    return {"demo_paths": demo_paths, "lp_weight": args.lp_weight,
            "lp_window": args.lp_window, "env_id": args.env,
            "terminal_penalties": bool(getattr(env.unwrapped, "terminate_on_penalty", False))}


def _validate(args, parser) -> None:
    if not 0.0 < args.gamma <= 1.0:
        parser.error("--gamma must lie in (0, 1]")
    if not args.n_target_critics <= args.n_critics:
        parser.error("--n-target-critics must be <= --n-critics")
    if not (math.isfinite(args.lp_weight) and args.lp_weight >= 0):
        parser.error("--lp-weight must be a finite number >= 0")
    if args.batch_size < 2:
        parser.error("--batch-size must be >= 2 (half demonstrations, half online)")
    if not math.isfinite(args.success_progress) or not 0 < args.success_progress <= 1:
        parser.error("--success-progress must lie in (0, 1]")
    if args.seeds is None:
        given = [o for o, v in (("--backend", args.backend != "local"),
                                ("--address", args.address is not None),
                                ("--jobs", args.jobs is not None)) if v]
        if given:
            parser.error(f"{', '.join(given)}: only with --seeds (one run is one process)")
    else:
        if len(set(args.seeds)) != len(args.seeds):
            parser.error(f"--seeds repeats a seed: {' '.join(map(str, args.seeds))}")
        if args.address is not None and args.backend != "ray":
            parser.error(f"--address {args.address}: only with --backend ray")


def _config(args) -> dict:
    # how fast a run goes, not what it computes: free to change on --resume
    return {k: v for k, v in vars(args).items()
            if k not in ("resume", "quiet", "threads", "compile", "demo_paths", "seeds",
                         "backend", "address", "jobs")}


def _prepare(args, parser) -> list[Demonstration]:
    """Every argument and file checked before anything is written (one line each)."""
    _validate(args, parser)
    # Absolute: the buffer stores these paths, and a resume may start from elsewhere.
    args.demos = str(Path(args.demos or _default_demos_dir(args.env)).resolve())
    demo_paths = sorted(str(p) for p in Path(args.demos).glob("*.npz")) \
        if Path(args.demos).is_dir() else []
    if not demo_paths:
        parser.error(f"--demos {args.demos}: no .npz demonstrations there")
    try:
        demos = [Demonstration.load(p) for p in demo_paths]
    except DemonstrationError as exc:
        parser.error(f"--demos {args.demos}: {one_line(exc)}")
    try:
        _make_env(args, shaped=False).close()
    except Exception as exc:  # unknown id / namespace, the env's own kwarg checks
        parser.error(f"--env {args.env} --env-kwargs {json.dumps(args.env_kwargs)}: "
                     f"{one_line(exc)}")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        parser.error(f"--out {out}: is a file, not a folder")
    board = Path(args.leaderboard) if args.leaderboard else out / "leaderboard.csv"
    if board.exists() and not board.is_file():
        parser.error(f"--leaderboard {board}: is not a file")
    args.demo_paths = demo_paths
    if args.replay_demo_rewards:  # also on --resume: a seed may start afresh there
        try:
            demos = _replayed(args, demos, demo_paths)
        except ValueError as exc:
            parser.error(f"--demos {args.demos}: {one_line(exc)} (--no-replay-demo-rewards "
                         "uses the recorded rewards)")
    return demos


def _replayed(args, demos: list[Demonstration], paths: list[str]) -> list[Demonstration]:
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


def _check_resume(args, parser, out: Path) -> None:
    """A --resume matches the run in ``out``; a fresh run does not overwrite one."""
    config_path = out / "config.json"
    if args.resume:
        if not config_path.exists():
            parser.error(f"--resume: {out} holds no run (no config.json)")
        try:
            saved = json.loads(config_path.read_text())
            if not isinstance(saved, dict):
                raise ValueError("not a JSON object")
        except (OSError, ValueError) as exc:
            parser.error(f"--resume: {config_path} is corrupt ({one_line(exc)})")
        saved = {**_LEGACY_DEFAULTS, **saved}
        changed = [k for k in RESUME_FIXED if saved.get(k) != _config(args).get(k)]
        if changed:
            parser.error(f"--resume: options differ from the run in {out}: "
                         + ", ".join(f"{k} ({saved.get(k)!r} -> {_config(args).get(k)!r})"
                                     for k in changed))
    elif (out / "checkpoints" / "latest").exists():
        parser.error(f"{out} already holds a run; pass --resume to continue it or use "
                     "another --out")


def hold_run_lock(parser, out: Path, what: str) -> FileLock:
    """:func:`run_lock` of ``out``, taken (the caller releases it); one line if it is
    held by another run."""
    lock = run_lock(out)
    try:
        lock.acquire(timeout=0)
    except Timeout:
        parser.error(f"{what} {out}: another lopal-train-rlpd is running in it "
                     f"(lock {lock.lock_file})")
    return lock


def run_lock(out: Path) -> FileLock:
    """The exclusive lock of a run folder (a file beside it, so that it exists before
    the folder does and holds nothing inside it)."""
    out = Path(out).resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    return FileLock(str(out.parent / f".{out.name}.lock"))


def main(argv=None) -> int:
    """Entry point of ``lopal-train-rlpd``; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    demos = _prepare(args, parser)
    if args.seeds is not None:
        from lopal_baselines.rlpd.seeds import train_seeds

        return train_seeds(args, parser, demos)
    out = Path(args.out)
    lock = hold_run_lock(parser, out, "--out")
    try:
        _check_resume(args, parser, out)  # under the lock: no other run can race it
        return train(args, demos, out)
    finally:
        lock.release()


def train(args, demos: list[Demonstration], out: Path) -> int:
    """One run (the caller holds :func:`run_lock` of ``out``); returns the exit status."""
    try:
        train_run(args, demos, out)
    except CheckpointError as exc:
        print(f"lopal-train-rlpd: error: {one_line(exc)}", file=sys.stderr)
        return 1
    return 0


def train_run(args, demos: list[Demonstration], out: Path) -> dict:
    """One run (the caller holds :func:`run_lock` of ``out``); returns its leaderboard row.

    Raises
    ------
    CheckpointError
        The checkpoint to resume from is unusable.
    """
    th.set_num_threads(args.threads)
    ckpt = latest_checkpoint(out / "checkpoints") if args.resume else None
    out.mkdir(parents=True, exist_ok=True)
    removed = remove_stale_temporaries(out / "checkpoints")
    if removed:
        print(f"lopal-train-rlpd: removed {len(removed)} temporary checkpoint folder(s) of "
              "a killed run", file=sys.stderr)
    (out / "config.json").write_text(json.dumps(_config(args), indent=2))

    recorder = EpisodeRecorder(Monitor(_make_env(args, shaped=True)),
                               success_progress=args.success_progress)
    vec_env = DummyVecEnv([lambda: recorder])
    eval_env = _make_env(args, shaped=False)
    tensorboard = str(out / "tensorboard") if _tensorboard_available() else None
    demo_paths = args.demo_paths
    if args.replay_demo_rewards and ckpt is None:  # the buffer reads the replayed files
        demo_paths = [str(d.save(out / "demos" / Path(p).name))
                      for d, p in zip(demos, args.demo_paths, strict=True)]

    if ckpt is not None:
        model, state = load_checkpoint(ckpt, RLPD, vec_env, recorder)
        model.tensorboard_log = tensorboard
        model.compile_critic = args.compile  # a speed option: may differ from the run's
        model._setup_critic_loss()
        for name in ("episodes.csv", "eval.csv"):
            _truncate_log(out / name, model.num_timesteps)
    else:
        for name in ("episodes.csv", "eval.csv"):
            (out / name).unlink(missing_ok=True)
        policy_kwargs = {"net_arch": list(args.net_arch), "n_critics": args.n_critics}
        if args.normalize_observations:
            mean, scale = observation_statistics(demos)
            policy_kwargs.update(features_extractor_class=StandardizedObservation,
                                 features_extractor_kwargs={"mean": mean.tolist(),
                                                            "scale": scale.tolist()})
        model = RLPD(
            env=vec_env, seed=args.seed, utd=args.utd, batch_size=args.batch_size,
            learning_starts=args.learning_starts, buffer_size=args.buffer_size, gamma=args.gamma,
            n_target_critics=args.n_target_critics, tensorboard_log=tensorboard,
            compile_critic=args.compile,
            policy_kwargs=policy_kwargs,
            replay_buffer_kwargs=demo_buffer_kwargs(args, demo_paths, eval_env),
        )
        state = {"episodes": 0, "first_penalty_free": None, "last_eval": None,
                 "next_eval": args.eval_every, "next_checkpoint": args.checkpoint_every}

    progress = None if args.quiet else tqdm(
        total=args.steps, initial=model.num_timesteps, unit="step", desc="rlpd",
        dynamic_ncols=True,
        mininterval=0.1 if sys.stderr.isatty() else 30.0)  # a log file: a line per 30 s
    monitor = TrainingMonitor(args, out, recorder, eval_env, state, progress)
    remaining = args.steps - model.num_timesteps
    if remaining > 0:
        model.learn(total_timesteps=remaining, callback=monitor, reset_num_timesteps=False,
                    log_interval=None)
    monitor.init_callback(model)
    if state.get("final_step") != model.num_timesteps:
        monitor.evaluate_now()
        state["final_step"] = model.num_timesteps
        monitor.checkpoint_now()
    if progress is not None:
        progress.close()
    row = _leaderboard_row(args, model, state, demos)
    path = Path(args.leaderboard) if args.leaderboard else Path(args.out) / "leaderboard.csv"
    Leaderboard.of(path, SCHEMA).append([row])  # a resumed, finished run: already there
    _plot_training(out, state, title=f"RLPD on {args.env}, seed {args.seed}")
    first = state["first_penalty_free"]
    print(f"lopal-train-rlpd: {model.num_timesteps} steps, {state['episodes']} episodes; first "
          "penalty-free complete episode: "
          + (f"episode {first['episodes']} (step {first['steps']})" if first else "none"))
    return row


def _plot_training(out: Path, state: dict, title: str) -> None:
    from lopal_envs.experiments.leaderboard import read_rows
    from lopal_envs.experiments.plots import plot_training, plt

    fig = plot_training(read_rows(out / "episodes.csv"), read_rows(out / "eval.csv"),
                        first_penalty_free=state["first_penalty_free"], title=title)
    with atomic_write(out / "training.png", "wb") as fh:
        fig.savefig(fh, format="png", dpi=110)
    plt.close(fig)


def leaderboard_key(args, demos: list[Demonstration]) -> dict:
    """The key columns of a run's leaderboard row."""
    return {
        "env": args.env.split(":", 1)[-1], "env_kwargs": format_value(args.env_kwargs),
        "demos": str(args.demos), "demo_set": demo_set_hash(demos), "method": "rlpd",
        "params": format_value({k: getattr(args, k) for k in _PARAMS}),
        "n_demos": len(demos), "session": args.session, "seed": args.seed,
    }


def _leaderboard_row(args, model, state: dict, demos: list[Demonstration]) -> dict:
    from datetime import datetime, timezone

    first = state["first_penalty_free"] or {}
    last = state["last_eval"] or {}
    return {
        **leaderboard_key(args, demos),
        "episodes_to_penalty_free": first.get("episodes"),
        "steps_to_penalty_free": first.get("steps"),
        "episodes": state["episodes"], "steps": int(model.num_timesteps),
        "eval_return": last.get("return"), "eval_penalty": last.get("penalty"),
        "eval_progress": last.get("progress"), "lopal_version": lopal.__version__,
        "timestamp": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }


if __name__ == "__main__":
    sys.exit(main())
