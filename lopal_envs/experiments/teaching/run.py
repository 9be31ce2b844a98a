"""Running the teaching study (Sec. V) on ``lopal/PipeTrace-v0`` with simulated participants.

Protocol, for every teaching mode x participant: the same initial low-performance
demonstration for everyone, then ``trials`` teaching trials (the paper: 3), the model
refitted after each (:func:`lopal.teaching.teach`, Algorithm 2). After the initial fit
(trial 0) and after every trial the model is executed *autonomously* (no user) and
scored.

Units of the runner (:mod:`lopal_envs.experiments.runner`):

- ``initial <mode>``: the initial model of the mode's learner, executed autonomously
  once; its score is the trial-0 row of every participant;
- ``<mode> <participant>``: the participant's teaching trials 1..T; every trial's
  demonstration is returned as an artifact (``demos/<mode>/<participant>/trial_<k>.npz``,
  written by the driver, with the trial's metrics in ``meta``).

Units are independent and seeded: they run in any order, on any backend.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np

import lopal
from lopal import Demonstration
from lopal.shared_autonomy import SharedAutonomyPolicy
from lopal.teaching import teach
from lopal_envs.experiments import leaderboard
from lopal_envs.experiments.contract import EnvCache, make_study_env
from lopal_envs.experiments.metrics import study_metrics, traced_without_penalty
from lopal_envs.experiments.provenance import demo_hash, row_provenance
from lopal_envs.experiments.runner import run_study, study_rows
from lopal_envs.experiments.teaching.config import (
    ENV_ID,
    HUMAN,
    PHYSICS_DT,
    SCHEMA,
    TEACHING_MODES,
    TeachingConfig,
    trial_seed,
)
from lopal_envs.experiments.units import Unit, UnitResult
from lopal_envs.rollout import rollout, shared_autonomy_controller, twist_controller

__all__ = ["StallTruncation", "TeachingStudy", "initial_demonstration", "run_teaching"]


class StallTruncation(gym.Wrapper):
    """Truncate an episode once ``info["progress"]`` has not grown for ``stall_time`` s.

    A DS at the end of a reference that stops short of the pipe's end would otherwise
    sit there until the env's step limit.
    """

    def __init__(self, env, stall_time: float):
        super().__init__(env)
        self.stall_steps = int(math.ceil(stall_time / env.unwrapped.dt))
        self.best, self.stalled = 0.0, 0

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.best, self.stalled = info["progress"], 0
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if info["progress"] > self.best + 1e-4:
            self.best, self.stalled = info["progress"], 0
        else:
            self.stalled += 1
        return obs, reward, terminated, truncated or self.stalled >= self.stall_steps, info


def make_env(config: TeachingConfig, user=None):
    """The pipe env of a run (with the stall truncation), for one user or none."""
    import lopal_envs  # noqa: F401  (registers the env ids)

    env = make_study_env(ENV_ID, config.env_kwargs, user=user)  # 20 s at any n_substeps
    return env if config.stall_time is None else StallTruncation(env, config.stall_time)


def initial_demonstration(config: TeachingConfig) -> Demonstration:
    """The low-performance demonstration every unit starts from (Sec. V-A).

    Recorded in gravity compensation from a careless instructor (participant ``P4``
    with an attention lapse every ~1.3 s), with a fixed seed, so it is the same for
    every mode and participant of a run and contact is lost along a good part of the
    pipe.
    """
    from lopal_envs.pipe.user import SimulatedUser

    instructor = SimulatedUser("P4", lapse_rate=0.8, mode="kinesthetic")
    env = make_env(config, instructor)
    try:
        return rollout(env, shared_autonomy_controller(env),
                       seed=trial_seed(config.seed, "P0", 0),
                       max_steps=config.max_steps,
                       meta={"demonstrator": "instructor P4, lapse_rate=0.8, gc"})
    finally:
        env.close()


class _Recorder:
    """Collects per-step info values for the metrics of one episode."""

    def __init__(self):
        self.reset(None, None)

    def reset(self, obs, info):
        """Start over (a person's restarted attempt, or the recorder's first step)."""
        self.progress = [] if info is None else [float(info["progress"])]
        self.compliance, self.speed_scale, self.gap = [], [], []
        self.last = {}

    def __call__(self, obs, reward, terminated, truncated, info):
        self.progress.append(float(info["progress"]))
        self.compliance.append(float(info["compliance"]))
        self.speed_scale.append(float(info["speed_scale"]))
        self.gap.append(float(info["gap"]))
        self.last = info


def _episode(env, controller, seed, max_steps, meta=None):
    recorder = _Recorder()
    demo = rollout(env, controller, seed=seed, max_steps=max_steps, meta=meta,
                   on_reset=recorder.reset, on_step=recorder)
    return demo, recorder


#: per-episode totals the pipe env accumulates in ``info`` (at 1 kHz), copied per trial
EFFORT_KEYS = ("user_energy", "user_peak_force", "user_correction_time", "user_impulse",
               "user_force_sq_integral", "user_cocontraction_time", "user_corrections",
               "led_red_unattended_time", "friction_energy")


def _trial_metrics(demo: Demonstration, recorder: _Recorder, led_threshold: float) -> dict:
    info, dt = recorder.last, demo.dt
    return {
        **{key: float(info[key]) for key in EFFORT_KEYS},
        "trial_steps": len(demo),
        "trial_duration": len(demo) * dt,
        "trial_performance": traced_without_penalty(recorder.progress, demo.penalties),
        "trial_progress": float(recorder.progress[-1]),
        "trial_penalty_fraction": float(demo.penalties.mean()),
        "trial_mean_compliance": float(np.mean(recorder.compliance)),
        "trial_led_time": float(np.sum(np.array(recorder.speed_scale) < led_threshold) * dt),
        "trial_max_gap": float(np.max(recorder.gap)),
    }


def _initial_metrics(demo: Demonstration) -> dict:
    """Trial-0 columns: the initial demonstration was given, no participant taught."""
    return {
        "trial_steps": len(demo),
        "trial_duration": len(demo) * demo.dt if demo.dt else math.nan,
        "trial_penalty_fraction": float(demo.penalties.mean()),
        "trial_mean_compliance": 0.0, "trial_led_time": 0.0, "trial_time_s": 0.0,
        "trial_rejected": 0,
    }


def _autonomous(config: TeachingConfig, env, model) -> dict:
    start = time.perf_counter()
    demo, recorder = _episode(env, twist_controller(env, model.policy()),
                              trial_seed(config.seed, "autonomous", 0, autonomous=True),
                              config.max_steps)
    return {
        "performance": traced_without_penalty(recorder.progress, demo.penalties),
        "auto_penalty_fraction": float(demo.penalties.mean()),
        "auto_progress": recorder.progress[-1], "auto_steps": len(demo),
        "auto_completed": bool(demo.terminated),
        "eval_time_s": time.perf_counter() - start,
    }


@dataclass(frozen=True)
class TeachingStudy:
    """The teaching study as a :class:`~lopal_envs.experiments.runner.Study` (picklable).

    Parameters
    ----------
    config : TeachingConfig
    initial : Demonstration
        The initial demonstration of every unit.
    initial_label : str
        Its name in the leaderboard (``"generated"`` or the file).
    countdown : float
        Seconds shown before each trial of a person starts (no part of the results).
    """

    config: TeachingConfig
    initial: Demonstration
    initial_label: str = "generated"
    schema: leaderboard.Schema = SCHEMA
    countdown: float = 3.0

    def key(self, mode: str, participant: str, trial: int) -> dict:
        return self.config.key(mode, participant, trial, self.initial_label,
                               demo_hash(self.initial))

    def row_key(self, mode: str, participant: str, trial: int) -> tuple:
        return self.schema.key(self.key(mode, participant, trial))

    def plan(self) -> list[Unit]:
        c = self.config
        units = [Unit(f"initial {m}", tuple(self.row_key(m, p, 0) for p in c.participants),
                      ("initial", m)) for m in c.modes]
        units += [Unit(f"{m} {p}", tuple(self.row_key(m, p, t)
                                         for t in range(1, c.trials + 1)), (m, p))
                  for m in c.modes for p in c.participants]
        return units

    def open(self) -> EnvCache:
        # a worker's envs, one per simulated participant (None: the autonomous runs)
        return EnvCache(lambda user: make_env(self.config, user))

    def close(self, context: EnvCache) -> None:
        context.close()

    def _row(self, mode, participant, trial, n_demos, values: dict) -> dict:
        row = {m.name: math.nan for m in study_metrics("teaching")}
        row.update(values)
        row.update(self.key(mode, participant, trial), n_demos=n_demos, **row_provenance())
        return row

    def run(self, spec, todo: frozenset, context) -> UnitResult:
        if spec[0] == "initial":
            return self._run_initial(spec[1], todo, context)
        return self._run_participant(*spec, context)

    def _fit(self, method, demos):
        start = time.perf_counter()
        model = lopal.fit(demos, method, **self.config.method_params.get(method, {}))
        return model, time.perf_counter() - start

    def _run_initial(self, mode: str, todo: frozenset, envs: EnvCache) -> UnitResult:
        model, fit_time = self._fit(self.config.learner(mode), [self.initial])
        scores = _autonomous(self.config, envs.get(), model)
        values = {**scores, **_initial_metrics(self.initial), "fit_time_s": fit_time}
        rows = [self._row(mode, p, 0, 1, values) for p in self.config.participants
                if self.row_key(mode, p, 0) in todo]
        return UnitResult(rows=rows)

    def _run_participant(self, mode: str, participant: str, envs: EnvCache) -> UnitResult:
        config = self.config
        teaching_mode = TEACHING_MODES[mode]
        method = config.learner(mode)
        arbitration = config.arbitration_params()
        human = participant == HUMAN
        auto_env = envs.get()
        if human:  # a person in the pipe env's window (no stall cut: a person may pause)
            from lopal_envs.pipe.human import human_env, run_human_trial

            user_env, _ = human_env(**config.env_kwargs)
        else:
            user_env = envs.get(participant)
        # eq. 8-9's gains are per 1 kHz step: one update per env step stands for this many
        substeps = max(1, int(round(user_env.unwrapped.dt / PHYSICS_DT)))
        led_threshold = user_env.unwrapped.led_threshold
        rows, artifacts, fit_time = [], {}, [math.nan]

        def fit_fn(demos):
            fit_time[0] = math.nan  # a refused trial's row must not show the last fit's time
            model, fit_time[0] = self._fit(method, demos)
            return model

        def run_trial(model):
            trial = len(artifacts) + 1
            policy = None if teaching_mode.method is None else SharedAutonomyPolicy(
                model.policy(), speed_feedback=teaching_mode.speed_feedback,
                substeps=substeps, **arbitration)
            seed = trial_seed(config.seed, participant, trial)
            start = time.perf_counter()
            if human:
                recorder = _Recorder()
                demo = run_human_trial(user_env, policy, seed=seed, max_steps=config.max_steps,
                                       countdown=self.countdown, mode=mode,
                                       on_reset=recorder.reset, on_step=recorder)
                if trial == config.trials:
                    # the person is done: their window (a core busy drawing) closes now,
                    # not after the last fit and scoring
                    user_env.close()
            else:
                demo, recorder = _episode(user_env, shared_autonomy_controller(user_env, policy),
                                          seed, config.max_steps)
            metrics = _trial_metrics(demo, recorder, led_threshold)
            metrics["trial_time_s"] = time.perf_counter() - start
            demo.meta.update(mode=mode, participant=participant, trial=trial, method=method,
                             metrics=metrics)
            artifacts[f"demos/{mode}/{participant}/trial_{trial}.npz"] = demo
            return demo

        def on_trial(trial):
            if trial.rejected is not None:
                trial.demonstration.meta["rejected"] = trial.rejected
                if human:  # the person is watching: say why the trial did not count
                    print(f"trial {trial.index} was not added to the dataset: "
                          f"{trial.rejected}", file=sys.stderr)
            values = {**trial.demonstration.meta["metrics"],
                      **_autonomous(config, auto_env, trial.model), "fit_time_s": fit_time[0],
                      "trial_rejected": int(trial.rejected is not None)}
            rows.append(self._row(mode, participant, trial.index, trial.n_demos, values))

        try:
            teach([self.initial], run_trial, fit_fn, config.trials, on_trial=on_trial)
        finally:
            if human:
                user_env.close()
        return UnitResult(rows=rows, artifacts=artifacts)


def run_teaching(config: TeachingConfig, out_dir, *, initial: Demonstration | None = None,
                 initial_label: str = "generated", jobs: int = 1, backend=None,
                 progress: bool = True, countdown: float = 3.0) -> tuple[list, list]:
    """Run every unit of ``config`` not yet in ``out_dir/leaderboard.csv``.

    Parameters
    ----------
    config : TeachingConfig
    out_dir : path-like
        Run folder: ``leaderboard.csv``, ``demos/``, ``failures.log``.
    initial : Demonstration, optional
        The initial demonstration; None records it (:func:`initial_demonstration`).
    initial_label : str
        Its name in the leaderboard.
    jobs : int
        Worker processes of the local backend.
    backend : runner backend, optional
    progress : bool
    countdown : float
        Seconds shown before each trial of a person (:data:`HUMAN`) starts.

    Returns
    -------
    rows : list of dict
        The leaderboard rows of this configuration (text cells), old and new.
    failures : list of UnitFailure
    """
    out_dir = Path(out_dir)
    if initial is None:
        initial = initial_demonstration(config)
    study = TeachingStudy(config, initial, initial_label, countdown=countdown)
    board = out_dir / "leaderboard.csv"
    failures = run_study(study, board, jobs=jobs, backend=backend, progress=progress,
                         out_dir=out_dir)
    return study_rows(study, board), failures
