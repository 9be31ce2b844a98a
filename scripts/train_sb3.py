"""Train stock stable-baselines3 PPO or SAC on ``lopal/CarTrack-v0`` from an rl-zoo style YAML.

The shipped files (``scripts/hyperparams/ppo.yml``, ``sac.yml``) hold the same settings
for ``lopal/CarTrack-v0`` (the default ``--env``), ``lopal/CarTrackStrict-v0`` and
``lopal/CarTrackRandom-v0``:

    python scripts/train_sb3.py --algo ppo --out runs/ppo_seed0 [--seed 0]
        [--hyperparams scripts/hyperparams/ppo.yml] [--env lopal/CarTrack-v0]
        [--env-kwargs '{"track": 3}'] [--n-timesteps N] [--eval-tracks 7,101,102]
        [--eval-every 50000]

The YAML holds, per env id, the keys of rl-baselines3-zoo's hyperparameter files:
``n_envs``, ``n_timesteps``, ``policy``, ``normalize`` (``true`` or a mapping of
``VecNormalize`` kwargs), ``policy_kwargs`` (a mapping, not a Python string) and every
other key is passed to the algorithm's constructor (``lin_<x>`` means a linear schedule
from ``x`` to 0, as in the zoo); ``env_kwargs`` (a mapping) is passed to ``gym.make``.

Every finished training episode is logged (``episodes.csv``: env steps so far, return,
length, lap completed, share of the driven path off the road, lap fraction reached,
penalised steps); ``--n-timesteps 200`` makes a smoke run of any command. Every ``--eval-every``
steps the deterministic policy drives one episode on each ``--eval-tracks`` track
of ``--eval-env`` (``evaluations.csv``; default ``lopal/CarTrack-v0``, so a policy
trained on the strict variant is judged on whole laps). ``summary.json`` gives the env steps (and wall time) to the
first lap completed with at most 5 % of the path off-road, in training and in the
evaluations, and ``learning_curve.png`` plots both. Files are written atomically.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import lopal_envs  # noqa: F401  (registers the env ids)
from lopal.atomic import atomic_write

DEFAULT_ENV = "lopal/CarTrack-v0"  # --env and --eval-env; both YAML files cover it
OFF_ROAD_GOAL = 0.05  # a "good lap": completed with <= 5 % of the driven path off-road
HERE = Path(__file__).resolve().parent


class LapStats(gym.Wrapper):
    """Adds ``info["lap"]`` at the end of an episode: whether the lap was completed, the
    share of the driven path (by distance) that was off the road, the lap fraction
    reached (``info["progress"]``) and the number of penalised steps."""

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._pose = np.asarray(info["pose"], dtype=np.float64)
        self._path = self._off = 0.0
        self._penalised = 0
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        pose = np.asarray(info["pose"], dtype=np.float64)
        travelled = float(np.linalg.norm(pose - self._pose))
        self._pose = pose
        self._path += travelled
        if info["penalty"] > 0:
            self._off += travelled
            self._penalised += 1
        if terminated or truncated:
            info = dict(info, lap={
                "completed": bool(info.get("is_success", False)),
                "off_road_path_fraction": self._off / self._path if self._path > 0 else 0.0,
                "lap_time": float(info.get("lap_time", math.nan)),
                "progress": float(info["progress"]),
                "penalised_steps": self._penalised})
        return obs, reward, terminated, truncated, info


def good_lap(lap: dict) -> bool:
    return lap["completed"] and lap["off_road_path_fraction"] <= OFF_ROAD_GOAL


def load_hyperparams(path: Path, env_id: str) -> dict:
    import yaml

    with open(path) as fh:
        table = yaml.safe_load(fh)
    if not isinstance(table, dict) or env_id not in table:
        raise SystemExit(f"train_sb3: error: {path} has no entry for {env_id!r}")
    return dict(table[env_id])


def _schedule(value):
    if isinstance(value, str) and value.startswith("lin_"):
        start = float(value[4:])
        return lambda remaining: remaining * start
    return value


def build(algo: str, env_id: str, hyper: dict, env_kwargs: dict, seed: int):
    """The model and its (normalised) training vec env, from the YAML entry."""
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    hyper = dict(hyper)
    n_envs = int(hyper.pop("n_envs", 1))
    hyper.pop("n_timesteps", None)
    policy = hyper.pop("policy", "MlpPolicy")
    normalize = hyper.pop("normalize", False)
    env_kwargs = {**hyper.pop("env_kwargs", {}), **env_kwargs}
    venv = make_vec_env(env_id, n_envs=n_envs, seed=seed, env_kwargs=env_kwargs,
                        wrapper_class=LapStats)
    if normalize:
        norm_kwargs = normalize if isinstance(normalize, dict) else {}
        norm_kwargs.setdefault("gamma", hyper.get("gamma", 0.99))
        venv = VecNormalize(venv, **norm_kwargs)
    for key in ("learning_rate", "clip_range"):
        if key in hyper:
            hyper[key] = _schedule(hyper[key])
    cls = {"ppo": PPO, "sac": SAC}[algo]
    model = cls(policy, venv, seed=seed, device="cpu", verbose=0, **hyper)
    return model, venv, env_kwargs


def evaluate(model, venv, env_id: str, env_kwargs: dict, track, seed: int) -> dict:
    """One deterministic episode on ``track`` (observations normalised like training)."""
    env = LapStats(gym.make(env_id, **{**env_kwargs, "track": track}))
    obs, _ = env.reset(seed=seed)
    ret, steps = 0.0, 0
    while True:
        if hasattr(venv, "normalize_obs"):
            obs = venv.normalize_obs(obs)
        action, _ = model.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, info = env.step(action)
        ret += reward
        steps += 1
        if terminated or truncated:
            env.close()
            return {"track": track, "return": ret, "length": steps, **info["lap"]}


def write_csv(path: Path, rows: list[dict]) -> None:
    if not rows:
        return
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    with atomic_write(path, "w") as fh:
        fh.write(buf.getvalue())


def plot(path: Path, episodes: list[dict], evaluations: list[dict], title: str,
         eval_env: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    if episodes:
        steps = np.array([e["timesteps"] for e in episodes])
        returns = np.array([e["return"] for e in episodes])
        top.plot(steps, returns, ".", ms=2, alpha=0.3, color="tab:blue",
                 label="training episode")
        window = max(1, len(returns) // 30)
        smooth = np.convolve(returns, np.ones(window) / window, mode="valid")
        top.plot(steps[window - 1:], smooth, color="tab:blue", label=f"mean of {window}")
        good = np.array([good_lap(e) for e in episodes])
        if good.any():
            top.plot(steps[good], returns[good], "*", color="tab:green", ms=6,
                     label="lap, <= 5 % off-road")
        top.legend(loc="lower right", fontsize=8)
    top.set_ylabel("episode return")
    top.set_title(title, fontsize=10)
    for track in sorted({e["track"] for e in evaluations}, key=str):
        rows = [e for e in evaluations if e["track"] == track]
        xs = [e["timesteps"] for e in rows]
        bottom.plot(xs, [e["return"] for e in rows], "o-", ms=3, label=f"eval track {track}")
        done = [e for e in rows if good_lap(e)]
        bottom.plot([e["timesteps"] for e in done], [e["return"] for e in done], "*",
                    color="tab:green", ms=8)
    bottom.set_xlabel("env steps")
    bottom.set_ylabel(f"deterministic return\n{eval_env}", fontsize=9)
    if evaluations:
        bottom.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    with atomic_write(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=110)
    plt.close(fig)


def parse_tracks(text: str) -> list:
    return [int(t) for t in text.split(",") if t.strip()]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="train_sb3", description=__doc__.splitlines()[0])
    parser.add_argument("--algo", choices=["ppo", "sac"], required=True)
    parser.add_argument("--env", default=DEFAULT_ENV)
    parser.add_argument("--env-kwargs", type=json.loads, default={},
                        help="JSON kwargs for gym.make (over the YAML's env_kwargs)")
    parser.add_argument("--hyperparams", type=Path, default=None,
                        help="YAML file (default: scripts/hyperparams/<algo>.yml)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--n-timesteps", type=int, default=None,
                        help="env steps (default: the YAML's n_timesteps)")
    parser.add_argument("--eval-env", default=DEFAULT_ENV,
                        help="env id of the deterministic evaluations (default: the plain "
                             "car env, whatever variant trains), with the training kwargs")
    parser.add_argument("--eval-tracks", type=parse_tracks, default=[7],
                        help="comma-separated track seeds of the deterministic evaluations")
    parser.add_argument("--eval-every", type=int, default=50_000)
    parser.add_argument("--time-budget", type=float, default=None, metavar="S",
                        help="stop training after this many seconds of wall time (the run "
                             "is sized to what fits; summary.json says how far it got)")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    hyper_path = args.hyperparams or HERE / "hyperparams" / f"{args.algo}.yml"
    hyper = load_hyperparams(hyper_path, args.env)
    n_timesteps = int(args.n_timesteps or float(hyper.get("n_timesteps", 1e6)))
    args.out.mkdir(parents=True, exist_ok=True)

    from stable_baselines3.common.callbacks import BaseCallback

    model, venv, env_kwargs = build(args.algo, args.env, hyper, args.env_kwargs, args.seed)
    episodes, evaluations = [], []
    start = time.perf_counter()
    title = (f"stock SB3 {args.algo.upper()} on {args.env} {json.dumps(env_kwargs)}, "
             f"seed {args.seed}")

    def first(rows):
        hit = next((r for r in rows if good_lap(r)), None)
        return None if hit is None else {"timesteps": hit["timesteps"],
                                         "wall_s": round(hit["wall_s"], 1)}

    def save():
        write_csv(args.out / "episodes.csv", episodes)
        write_csv(args.out / "evaluations.csv", evaluations)
        summary = {
            "algo": args.algo, "env": args.env, "env_kwargs": env_kwargs, "seed": args.seed,
            "eval_env": args.eval_env, "eval_tracks": args.eval_tracks,
            "hyperparams": str(hyper_path), "timesteps": model.num_timesteps,
            "wall_s": round(time.perf_counter() - start, 1), "episodes": len(episodes),
            "first_good_training_lap": first(episodes),
            "first_good_evaluation_lap": first(evaluations),
            "off_road_goal": OFF_ROAD_GOAL, "time_budget_s": args.time_budget,
        }
        with atomic_write(args.out / "summary.json", "w") as fh:
            json.dump(summary, fh, indent=2)
        plot(args.out / "learning_curve.png", episodes, evaluations, title, args.eval_env)
        return summary

    class Log(BaseCallback):
        next_eval = args.eval_every

        def _on_step(self) -> bool:
            wall = time.perf_counter() - start
            for info in self.locals["infos"]:
                if "episode" in info:
                    episodes.append({"timesteps": self.num_timesteps, "wall_s": wall,
                                     "return": info["episode"]["r"],
                                     "length": info["episode"]["l"], **info["lap"]})
            if self.num_timesteps >= self.next_eval:
                self.next_eval += args.eval_every
                for k, track in enumerate(args.eval_tracks):
                    row = evaluate(self.model, venv, args.eval_env, env_kwargs, track,
                                   10_000 + k)
                    evaluations.append({"timesteps": self.num_timesteps, "wall_s": wall, **row})
                summary = save()
                print(f"{self.num_timesteps:>9,d} steps {summary['wall_s']:7.0f} s  "
                      f"episodes {len(episodes):5d}  eval "
                      + "  ".join(f"t{e['track']}: {e['return']:6.1f} "
                                  f"{'lap' if e['completed'] else '---'} "
                                  f"{100 * e['off_road_path_fraction']:4.1f}%"
                                  for e in evaluations[-len(args.eval_tracks):]),
                      flush=True)
            return args.time_budget is None or wall < args.time_budget

    model.learn(total_timesteps=n_timesteps, callback=Log())
    model.save(args.out / "model.zip")
    if hasattr(venv, "save"):
        venv.save(str(args.out / "vecnormalize.pkl"))
    summary = save()
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
