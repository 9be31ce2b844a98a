"""The RLPD run library: one training run in a run folder, with exact resume.

Writes into the run folder: ``config.json``, ``episodes.csv`` (one row per training
episode), ``eval.csv`` (one row per evaluation), ``checkpoints/`` (see
:mod:`lopal_baselines.rlpd.checkpoint`), ``tensorboard/`` if TensorBoard is installed,
and one row in the leaderboard CSV when the run ends: the number of episodes and env
steps until the first penalty-free complete training episode; ``training.png``, the
learning curve (:func:`lopal_envs.experiments.plots.plot_training`). The CSVs are written
through the experiments layer's leaderboard (file-locked, each row once, a ``seed``
column), and the whole run holds an exclusive lock on the folder (:func:`run_lock`).

The command line is :mod:`lopal_baselines.rlpd.cli` (``lopal-train-rlpd``), several
seeds :mod:`lopal_baselines.rlpd.seeds`; both call :func:`train_run`. Problems with a
run folder raise :class:`~lopal_baselines.rlpd.options.CheckpointError`, which the
CLI prints as one line. The run's options, env and folder checks (:func:`check_resume`,
:func:`run_lock`, ...) live in the torch-free :mod:`lopal_baselines.rlpd.options`, which
the CLI checks its arguments with before torch is imported; they are importable from
here too.
"""

from __future__ import annotations

import csv
import importlib.util
import json
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv
from tqdm import tqdm

from lopal import Demonstration
from lopal.atomic import atomic_write
from lopal_baselines.rlpd.checkpoint import (
    EpisodeRecorder,
    episode_complete,
    latest_checkpoint,
    load_checkpoint,
    read_checkpoint,
    remove_stale_temporaries,
    save_checkpoint,
)
from lopal_baselines.rlpd.demos import observation_statistics
from lopal_baselines.rlpd.options import (  # the torch-free part, for the CLI's checks
    RESUME_FIXED,
    SCHEMA,
    check_resume,
    config,
    hold_run_lock,
    leaderboard_key,
    make_env,
    replayed_demos,
    run_lock,
)
from lopal_baselines.rlpd.policies import StandardizedObservation
from lopal_baselines.rlpd.sac import RLPD
from lopal_envs.experiments.leaderboard import Leaderboard
from lopal_envs.experiments.provenance import row_provenance

__all__ = ["EPISODE_COLUMNS", "EVAL_COLUMNS", "RESUME_FIXED", "SCHEMA", "check_resume",
           "config", "demo_buffer_kwargs", "evaluate", "hold_run_lock", "leaderboard_key",
           "make_env", "replayed_demos", "run_lock", "train_run"]

EPISODE_COLUMNS = ["seed", "episode", "timesteps", "return", "length", "penalty", "progress",
                   "complete"]
EVAL_COLUMNS = ["seed", "timesteps", "episodes", "return", "penalty", "progress", "length",
                "complete_fraction", "penalty_free_complete_fraction"]
def _tensorboard_available() -> bool:
    return importlib.util.find_spec("tensorboard") is not None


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
        self.started = (time.perf_counter(), float(state.get("train_time_s", 0.0)))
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
                if self.args.stop_at_penalty_free:
                    self.model.request_stop()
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
        clock, before = self.started
        self.state["train_time_s"] = before + time.perf_counter() - clock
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


def train_run(args, demos: list[Demonstration], out: Path) -> dict:
    """One run (the caller holds :func:`run_lock` of ``out``); returns its leaderboard row.

    Raises
    ------
    CheckpointError
        The checkpoint to resume from is unusable.
    """
    th.set_num_threads(args.threads)
    ckpt = latest_checkpoint(out / "checkpoints") if args.resume else None
    if ckpt is not None:  # read before the model is built: a bad one is refused at once
        ckpt = read_checkpoint(ckpt)
    out.mkdir(parents=True, exist_ok=True)
    removed = remove_stale_temporaries(out / "checkpoints")
    if removed:
        print(f"lopal-train-rlpd: removed {len(removed)} temporary checkpoint folder(s) of "
              "a killed run", file=sys.stderr)
    (out / "config.json").write_text(json.dumps(config(args), indent=2))

    recorder = EpisodeRecorder(Monitor(make_env(args, shaped=True)),
                               success_progress=args.success_progress)
    vec_env = DummyVecEnv([lambda: recorder])
    eval_env = make_env(args, shaped=False)
    tensorboard = str(out / "tensorboard") if _tensorboard_available() else None
    demo_paths = args.demo_paths
    if args.replay_demo_rewards and ckpt is None:  # the buffer reads the replayed files
        demo_paths = [str(d.save(out / "demos" / Path(p).name))
                      for d, p in zip(demos, args.demo_paths, strict=True)]

    policy_kwargs = {"net_arch": list(args.net_arch), "n_critics": args.n_critics}
    if args.normalize_observations:
        mean, scale = observation_statistics(demos)
        policy_kwargs.update(features_extractor_class=StandardizedObservation,
                             features_extractor_kwargs={"mean": mean.tolist(),
                                                        "scale": scale.tolist()})
    # Built from the options on a resume too (check_resume: the run's own), and the
    # checkpoint's state loaded into it: no pickled model file is ever read.
    model = RLPD(
        env=vec_env, seed=args.seed, utd=args.utd, batch_size=args.batch_size,
        learning_starts=args.learning_starts, buffer_size=args.buffer_size, gamma=args.gamma,
        n_target_critics=args.n_target_critics, tensorboard_log=tensorboard,
        compile_critic=args.compile,  # a speed option: may differ from the run's
        policy_kwargs=policy_kwargs,
        replay_buffer_kwargs=demo_buffer_kwargs(args, demo_paths, eval_env),
    )
    if ckpt is not None:
        state = load_checkpoint(ckpt, model, recorder)
        for name in ("episodes.csv", "eval.csv"):
            _truncate_log(out / name, model.num_timesteps)
    else:
        for name in ("episodes.csv", "eval.csv"):
            (out / name).unlink(missing_ok=True)
        state = {"episodes": 0, "first_penalty_free": None, "last_eval": None,
                 "next_eval": args.eval_every, "next_checkpoint": args.checkpoint_every}

    progress = None if args.quiet else tqdm(
        total=args.steps, initial=model.num_timesteps, unit="step", desc="rlpd",
        dynamic_ncols=True,
        mininterval=0.1 if sys.stderr.isatty() else 30.0)  # a log file: a line per 30 s
    monitor = TrainingMonitor(args, out, recorder, eval_env, state, progress)
    remaining = args.steps - model.num_timesteps
    if args.stop_at_penalty_free and state["first_penalty_free"] is not None:
        remaining = 0  # a resumed run that had stopped there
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


def _leaderboard_row(args, model, state: dict, demos: list[Demonstration]) -> dict:

    first = state["first_penalty_free"] or {}
    last = state["last_eval"] or {}
    return {
        **leaderboard_key(args, demos),
        "episodes_to_penalty_free": first.get("episodes"),
        "steps_to_penalty_free": first.get("steps"),
        "episodes": state["episodes"], "steps": int(model.num_timesteps),
        "eval_return": last.get("return"), "eval_penalty": last.get("penalty"),
        "eval_progress": last.get("progress"), **row_provenance(),
    }


