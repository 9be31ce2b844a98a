"""The paper's teaching study (Sec. V) on ``lopal/PipeTrace-v0`` with simulated participants.

Protocol, for every teaching mode x participant (a *unit*): the same initial
low-performance demonstration for everyone, then ``trials`` teaching trials (the paper:
3), the model refitted after each (:func:`lopal.teaching.teach`, Algorithm 2). After the
initial fit (trial 0) and after every trial the model is executed *autonomously* (no user)
and scored. Teaching modes (Sec. V-B):

===========  ======================================================================
``gc``       gravity compensation: compliance 0, the user traces the pipe alone. The
             collected data is learnt with ``gc_method`` (LP-GMR+I by default) to
             score the autonomous execution.
``sa-gmr``   shared autonomy (eq. 7-9) executing GMR.
``sa-p-gmr`` shared autonomy executing P-GMR.
``lopal``    shared autonomy executing LP-GMR+I with speed modulation (eq. 6) and the
             red LED (the simulated user corrects when told).
===========  ======================================================================

Units are independent and seeded, so they run in parallel processes in any order; rows
go to a file-locked leaderboard CSV and every trial's demonstration is saved, so a
killed run resumes where it stopped.
"""

from __future__ import annotations

import hashlib
import json
import math
import multiprocessing
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import gymnasium as gym
import numpy as np

import lopal
from lopal import Demonstration
from lopal.atomic import atomic_write
from lopal.autonomy import TABLE_I
from lopal.shared_autonomy import SharedAutonomyPolicy
from lopal.teaching import teach
from lopal_envs.evaluation import leaderboard, statistics
from lopal_envs.rollout import rollout, twist_controller

__all__ = [
    "CLAIMS",
    "COLUMNS",
    "KEY_COLUMNS",
    "METRIC_COLUMNS",
    "StallTruncation",
    "TEACHING_MODES",
    "TeachingConfig",
    "TeachingMode",
    "UnitFailure",
    "check_claims",
    "initial_demonstration",
    "plot_teaching",
    "run_teaching",
    "teaching_statistics",
    "run_unit",
    "traced_without_penalty",
    "trial_seed",
]

ENV_ID = "lopal/PipeTrace-v0"
PHYSICS_DT = 1e-3  # Table I's autonomy gains are per step of the 1 kHz loop


@dataclass(frozen=True)
class TeachingMode:
    """How the robot takes part in a teaching trial.

    Attributes
    ----------
    name : str
    method : str or None
        Registry name of the learner executed under shared autonomy (None: gravity
        compensation, the robot does nothing).
    speed_feedback : bool
        Report eq. 6's speed scale to the user (the LED).
    """

    name: str
    method: str | None
    speed_feedback: bool


TEACHING_MODES = {m.name: m for m in (
    TeachingMode("gc", None, False),
    TeachingMode("sa-gmr", "gmr", False),
    TeachingMode("sa-p-gmr", "p-gmr", False),
    TeachingMode("lopal", "lp-gmr+i", True),
)}

KEY_COLUMNS = ["env", "pipe", "env_kwargs", "initial_demo", "mode", "method", "params",
               "participant", "trial", "seed"]
METRIC_COLUMNS = [
    "n_demos",
    # autonomous execution of the model fitted after the trial (no user)
    "performance", "auto_penalty_fraction", "auto_progress", "auto_steps", "auto_completed",
    # the teaching trial itself (trial 0: the initial demonstration, no participant)
    "user_energy", "user_peak_force", "user_correction_time", "trial_steps",
    "trial_duration", "trial_performance", "trial_penalty_fraction", "trial_mean_compliance",
    "trial_led_time", "trial_max_gap",
]
TIMING_COLUMNS = ["fit_time_s", "trial_time_s", "eval_time_s"]
COLUMNS = KEY_COLUMNS + METRIC_COLUMNS + TIMING_COLUMNS + ["lopal_version", "timestamp"]

ARBITRATION_KEYS = ("a", "b", "c", "r_plus", "r_minus", "r_q_minus", "rise_on")


@dataclass(frozen=True)
class TeachingConfig:
    """Everything that determines the results of a teaching run.

    Parameters
    ----------
    env_kwargs : dict
        ``gym.make`` kwargs of ``lopal/PipeTrace-v0`` (e.g. ``{"pipe": 0}``); ``user``
        is set per participant.
    modes : tuple of str
        Keys of :data:`TEACHING_MODES`.
    participants : tuple of str
        Presets of :data:`lopal_envs.pipe.user.PARTICIPANTS`.
    trials : int
        Teaching trials per unit (the paper: 3).
    seed : int
        Base seed of every episode (:func:`trial_seed`).
    gc_method : str
        Learner for the data collected in gravity compensation.
    method_params : dict
        ``{method: {param: value}}`` for ``lopal.fit``.
    arbitration : dict
        Overrides of eq. 7-9's parameters (keys ``a b c r_plus r_minus r_q_minus
        rise_on``); Table I by default.
    max_steps : int or None
        Cut episodes shorter than the env's limit (tests, quick looks).
    initial_demo : str or None
        ``.npz`` of the initial demonstration; None generates it
        (:func:`initial_demonstration`).
    stall_time : float or None
        End an episode (truncated) once ``info["progress"]`` has not grown for this
        many seconds (a DS at the end of a reference that stops short of the pipe's
        end); None: only the env's own limit.
    """

    env_kwargs: dict = field(default_factory=dict)
    modes: tuple = tuple(TEACHING_MODES)
    participants: tuple = ("P1", "P2", "P3", "P4", "P5", "P6", "P7", "P8")
    trials: int = 3
    seed: int = 0
    gc_method: str = "lp-gmr+i"
    method_params: dict = field(default_factory=dict)
    arbitration: dict = field(default_factory=dict)
    max_steps: int | None = None
    initial_demo: str | None = None
    stall_time: float | None = 2.0

    def __post_init__(self):
        from lopal_envs.pipe.user import PARTICIPANTS

        unknown = [m for m in self.modes if m not in TEACHING_MODES]
        if unknown or not self.modes:
            raise ValueError(f"unknown teaching mode(s) {unknown}; known: "
                             f"{', '.join(TEACHING_MODES)}")
        unknown = [p for p in self.participants if p not in PARTICIPANTS]
        if unknown or not self.participants:
            raise ValueError(f"unknown participant(s) {unknown}; known: "
                             f"{', '.join(PARTICIPANTS)}")
        if int(self.trials) != self.trials or self.trials < 1:
            raise ValueError(f"trials must be a positive integer, got {self.trials}")
        if self.max_steps is not None and self.max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {self.max_steps}")
        bad = [k for k in self.arbitration if k not in ARBITRATION_KEYS]
        if bad:
            raise ValueError(f"unknown arbitration parameter(s) {bad}; known: "
                             f"{', '.join(ARBITRATION_KEYS)}")
        if self.stall_time is not None and not self.stall_time > 0:
            raise ValueError(f"stall_time must be positive or None, got {self.stall_time}")
        if "user" in self.env_kwargs:
            raise ValueError("env_kwargs must not set 'user': it is set per participant")

    def learner(self, mode: str) -> str:
        return TEACHING_MODES[mode].method or self.gc_method

    def arbitration_params(self) -> dict:
        params = {k: TABLE_I[k] for k in ("a", "b", "c", "r_plus", "r_minus", "r_q_minus")}
        params["rise_on"] = "wrench"
        params.update(self.arbitration)
        return params

    def key(self, mode: str, participant: str, trial: int) -> dict:
        """The key columns of one leaderboard row."""
        method = self.learner(mode)
        params = {"fit": self.method_params.get(method, {}),
                  "arbitration": self.arbitration_params(), "max_steps": self.max_steps,
                  "stall_time": self.stall_time}
        return {
            "env": ENV_ID,
            "pipe": leaderboard.format_value(self.env_kwargs.get("pipe", 0)),
            "env_kwargs": leaderboard.format_value(dict(self.env_kwargs)),
            "initial_demo": self.initial_demo or "generated",
            "mode": mode, "method": method, "params": leaderboard.format_value(params),
            "participant": participant, "trial": trial, "seed": self.seed,
        }


def _digest(value) -> str:
    text = json.dumps(value, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:10]


def _write_json(path: Path, value) -> None:
    """Atomic write: a killed run never leaves a torn cache file."""
    with atomic_write(path, "w") as fh:
        fh.write(json.dumps(value))


def initial_path_of(out_dir, config: TeachingConfig) -> Path:
    """Where a run folder keeps (or ``config.initial_demo`` names) the initial demo."""
    if config.initial_demo is not None:
        return Path(config.initial_demo)
    what = [config.seed, config.env_kwargs, config.max_steps, config.stall_time]
    return Path(out_dir) / f"initial_demo_{_digest(what)}.npz"


def trial_seed(seed: int, participant: str, trial: int, autonomous: bool = False) -> int:
    """Env reset seed of one episode: the same in every mode (paired comparisons)."""
    name = int.from_bytes(hashlib.sha256(participant.encode()).digest()[:4], "little")
    words = [int(seed), name, int(trial), int(autonomous)]
    return int(np.random.SeedSequence(words).generate_state(1)[0])


def traced_without_penalty(progress, penalties) -> float:
    """Percentage of the pipe traced without penalty in one episode.

    The progress gained by each step counts if the step ended in contact: ``100 *
    sum(diff(progress) * (1 - penalty))``.

    Parameters
    ----------
    progress : ndarray, shape (N + 1,)
        ``info["progress"]`` at reset and after every step (non-decreasing, in [0, 1]).
    penalties : ndarray, shape (N,)
        ``info["penalty"]`` after every step.

    Returns
    -------
    float
        In [0, 100].
    """
    progress = np.asarray(progress, dtype=np.float64)
    penalties = np.asarray(penalties, dtype=np.float64)
    if progress.ndim != 1 or penalties.shape != (progress.size - 1,):
        raise ValueError(f"traced_without_penalty: need progress (N + 1,) and penalties "
                         f"(N,), got {progress.shape} and {penalties.shape}")
    gained = np.clip(np.diff(progress), 0.0, None)
    return float(100.0 * np.sum(gained * (1.0 - penalties)))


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


def _make_env(config: TeachingConfig, user=None):
    import lopal_envs  # noqa: F401  (registers the env ids)

    env = gym.make(ENV_ID, user=user, **config.env_kwargs)
    return env if config.stall_time is None else StallTruncation(env, config.stall_time)


def initial_demonstration(config: TeachingConfig) -> Demonstration:
    """The low-performance demonstration every unit starts from (Sec. V-A).

    Read from ``config.initial_demo`` if given; otherwise recorded in gravity
    compensation from a careless instructor (participant ``P4`` with an attention lapse
    every ~1.3 s), with a fixed seed, so it is the same for every mode and participant
    of a run and contact is lost along a good part of the pipe.
    """
    if config.initial_demo is not None:
        return Demonstration.load(config.initial_demo)
    from lopal_envs.pipe.user import SimulatedUser

    instructor = SimulatedUser("P4", lapse_rate=0.8, mode="kinesthetic")
    env = _make_env(config, instructor)
    try:
        demo = rollout(env, _gc_controller(env), seed=trial_seed(config.seed, "P0", 0),
                       max_steps=config.max_steps,
                       meta={"demonstrator": "instructor P4, lapse_rate=0.8, gc"})
    finally:
        env.close()
    return demo


def _gc_controller(env):
    unwrapped = env.unwrapped
    still = np.zeros(6)

    def controller(obs, info):
        return unwrapped.twist_to_action(still, compliance=0.0)
    return controller


def _shared_controller(env, policy: SharedAutonomyPolicy):
    unwrapped = env.unwrapped
    policy.reset()

    def controller(obs, info):
        twist = policy.act(info["pose"], info["wrench"])
        return unwrapped.twist_to_action(twist, speed_scale=policy.speed_scale,
                                         compliance=policy.compliance)
    return controller


class _Recorder:
    """Collects per-step info values for the metrics of one episode."""

    def __init__(self):
        self.progress, self.compliance, self.speed_scale, self.gap = [], [], [], []
        self.last = {}

    def start(self, info):
        self.progress = [float(info["progress"])]

    def __call__(self, obs, reward, terminated, truncated, info):
        self.progress.append(float(info["progress"]))
        self.compliance.append(float(info["compliance"]))
        self.speed_scale.append(float(info["speed_scale"]))
        self.gap.append(float(info["gap"]))
        self.last = info


def _episode(env, controller, seed, max_steps, meta=None):
    recorder = _Recorder()

    def start_then_control(obs, info):
        if not recorder.progress:
            recorder.start(info)
        return controller(obs, info)

    demo = rollout(env, start_then_control, seed=seed, max_steps=max_steps, meta=meta,
                   on_step=recorder)
    return demo, recorder


def _trial_metrics(demo: Demonstration, recorder: _Recorder, led_threshold: float) -> dict:
    info, dt = recorder.last, demo.dt
    return {
        "user_energy": float(info["user_energy"]),
        "user_peak_force": float(info["user_peak_force"]),
        "user_correction_time": float(info["user_correction_time"]),
        "trial_steps": len(demo),
        "trial_duration": len(demo) * dt,
        "trial_performance": traced_without_penalty(recorder.progress, demo.penalties),
        "trial_penalty_fraction": float(demo.penalties.mean()),
        "trial_mean_compliance": float(np.mean(recorder.compliance)),
        "trial_led_time": float(np.sum(np.array(recorder.speed_scale) < led_threshold) * dt),
        "trial_max_gap": float(np.max(recorder.gap)),
    }


def _initial_metrics(demo: Demonstration) -> dict:
    """Trial-0 columns: the initial demonstration was given, no participant taught."""
    return {
        "user_energy": math.nan, "user_peak_force": math.nan,
        "user_correction_time": math.nan, "trial_steps": len(demo),
        "trial_duration": len(demo) * demo.dt if demo.dt else math.nan,
        "trial_performance": math.nan,
        "trial_penalty_fraction": float(demo.penalties.mean()),
        "trial_mean_compliance": 0.0, "trial_led_time": 0.0, "trial_max_gap": math.nan,
    }


def run_unit(config: TeachingConfig, mode: str, participant: str, out_dir,
             initial: Demonstration, done_keys=frozenset()) -> list[dict]:
    """Teach one participant in one mode; append every trial's row as it is finished.

    Parameters
    ----------
    config : TeachingConfig
    mode, participant : str
    out_dir : path-like
        Run folder: rows go to ``leaderboard.csv``, demonstrations (with their trial
        metrics in ``meta``) to ``demos/<mode>/<participant>/trial_<k>.npz``.
    initial : Demonstration
    done_keys : set of tuple
        Row keys already in the leaderboard: not recomputed, not written again; trials
        whose demonstration was saved are replayed, not rerun.

    Returns
    -------
    list of dict
        The rows written by this call.
    """
    out_dir = Path(out_dir)
    csv_path = out_dir / "leaderboard.csv"
    demo_dir = out_dir / "demos" / mode / participant
    keys = [config.key(mode, participant, t) for t in range(config.trials + 1)]
    todo = [leaderboard.row_key(k, KEY_COLUMNS) not in done_keys for k in keys]
    if not any(todo):
        return []
    teaching_mode = TEACHING_MODES[mode]
    method = config.learner(mode)
    fit_params = config.method_params.get(method, {})
    arbitration = config.arbitration_params()
    written: list[dict] = []
    auto_env, user_env = _make_env(config), _make_env(config, participant)
    substeps = max(1, int(round(user_env.unwrapped.dt / PHYSICS_DT)))
    led_threshold = user_env.unwrapped.led_threshold
    fit_time = [math.nan]

    def fit_fn(demos):
        start = time.perf_counter()
        model = lopal.fit(demos, method, **fit_params)
        fit_time[0] = time.perf_counter() - start
        return model

    def run_trial(model):
        trial = len(completed) + 1
        if teaching_mode.method is None:
            controller = _gc_controller(user_env)
        else:
            policy = SharedAutonomyPolicy(
                model.policy(), speed_feedback=teaching_mode.speed_feedback,
                substeps=substeps, **arbitration)
            controller = _shared_controller(user_env, policy)
        start = time.perf_counter()
        demo, recorder = _episode(
            user_env, controller, trial_seed(config.seed, participant, trial),
            config.max_steps)
        metrics = _trial_metrics(demo, recorder, led_threshold)
        metrics["trial_time_s"] = time.perf_counter() - start
        demo.meta.update(mode=mode, participant=participant, trial=trial, method=method,
                         metrics=metrics)
        demo.save(demo_dir / f"trial_{trial}.npz")
        completed.append(demo)
        return demo

    def autonomous(model) -> dict:
        start = time.perf_counter()
        demo, recorder = _episode(
            auto_env, twist_controller(auto_env, model.policy()),
            trial_seed(config.seed, "autonomous", 0, autonomous=True), config.max_steps)
        return {
            "performance": traced_without_penalty(recorder.progress, demo.penalties),
            "auto_penalty_fraction": float(demo.penalties.mean()),
            "auto_progress": recorder.progress[-1], "auto_steps": len(demo),
            "auto_completed": bool(demo.terminated),
            "eval_time_s": time.perf_counter() - start,
        }

    def evaluate(trial: int, model, n_demos: int, trial_metrics: dict) -> None:
        if not todo[trial]:
            return
        if trial == 0:
            # the initial model is the same for every participant (and every mode with
            # the same learner): executed once per run folder, then read back
            cache = out_dir / "initial_models" / (_digest(
                [method, fit_params, config.env_kwargs, config.max_steps,
                 config.stall_time, config.seed, str(initial_path_of(out_dir, config))])
                + ".json")
            if cache.exists():
                scores = json.loads(cache.read_text())
            else:
                scores = autonomous(model)
                _write_json(cache, scores)
        else:
            scores = autonomous(model)
        row = {
            **keys[trial], "n_demos": n_demos, **scores,
            **trial_metrics,
            "fit_time_s": fit_time[0],
            "lopal_version": lopal.__version__,
            "timestamp": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        }
        leaderboard.append_rows(csv_path, [row], COLUMNS)
        written.append(row)

    completed: list[Demonstration] = []
    for trial in range(1, config.trials + 1):
        path = demo_dir / f"trial_{trial}.npz"
        if not path.exists():
            break
        completed.append(Demonstration.load(path))
    replayed = list(completed)
    try:
        initial_model = fit_fn([initial])
        evaluate(0, initial_model, 1, {**_initial_metrics(initial), "trial_time_s": 0.0})

        def fit_or_reuse(demos):  # teach() starts by fitting the initial demo again
            return initial_model if len(demos) == 1 and demos[0] is initial else fit_fn(demos)

        def on_trial(trial):
            metrics = trial.demonstration.meta.get("metrics", {})
            evaluate(trial.index, trial.model, trial.n_demos,
                     {c: metrics.get(c, math.nan) for c in _TRIAL_COLUMNS})

        if any(todo[1:]):
            teach([initial], run_trial, fit_or_reuse, config.trials, completed=replayed,
                  on_trial=on_trial)
    finally:
        auto_env.close()
        user_env.close()
    return written


_TRIAL_COLUMNS = METRIC_COLUMNS[6:] + ["trial_time_s"]


# ---------------------------------------------------------------------- whole protocol
class UnitFailure(RuntimeError):
    """Some units raised; the others finished and their rows are in the leaderboard."""


def _unit_worker(config, mode, participant, out_dir, initial_path, done_keys):
    from threadpoolctl import threadpool_limits  # a scikit-learn dependency

    # One BLAS thread: EM on small covariances is ~20x slower with OpenBLAS threads
    # competing for 2 cores (solve_triangular on 8 x 8 matrices took 36 ms).
    with threadpool_limits(limits=1):
        initial = Demonstration.load(initial_path)
        return run_unit(config, mode, participant, out_dir, initial, done_keys)




def run_teaching(config: TeachingConfig, out_dir, *, jobs: int = 1,
                 progress: bool = True) -> list[dict]:
    """Run every mode x participant unit not yet in ``out_dir/leaderboard.csv``.

    Parameters
    ----------
    config : TeachingConfig
    out_dir : path-like
        Run folder (created): ``leaderboard.csv``, ``demos/``, the initial demonstration.
    jobs : int
        Worker processes (units run in parallel; each is sequential).
    progress : bool
        tqdm bar over units.

    Returns
    -------
    list of dict
        The leaderboard rows of this configuration (text cells), old and new.

    Raises
    ------
    UnitFailure
        After all units ran, if some raised (their tracebacks are in the message and in
        ``out_dir/failures.log``).
    """
    from tqdm.auto import tqdm

    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path = out_dir / "leaderboard.csv"
    initial_path = initial_path_of(out_dir, config)
    if not initial_path.exists():
        initial_demonstration(config).save(initial_path)
    (out_dir / "config.json").write_text(json.dumps(asdict(config), indent=1, default=str))
    done = leaderboard.existing_keys(csv_path, KEY_COLUMNS)
    units = [(m, p) for m in config.modes for p in config.participants
             if any(leaderboard.row_key(config.key(m, p, t), KEY_COLUMNS) not in done
                    for t in range(config.trials + 1))]
    failures = []
    bar = tqdm(total=len(units), desc="teaching units", unit="unit", disable=not progress)
    if jobs == 1 or len(units) <= 1:
        for mode, participant in units:
            bar.set_postfix_str(f"{mode} {participant}")
            try:
                _unit_worker(config, mode, participant, out_dir, initial_path, done)
            except Exception:
                failures.append((mode, participant, traceback.format_exc()))
            bar.update()
    else:
        # spawn: PyBullet clients and BLAS threads must not be inherited by a fork
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=jobs, mp_context=context) as pool:
            pending = {pool.submit(_unit_worker, config, m, p, out_dir, initial_path, done):
                       (m, p) for m, p in units}
            while pending:
                finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in finished:
                    mode, participant = pending.pop(future)
                    try:
                        future.result()
                    except Exception:
                        failures.append((mode, participant, traceback.format_exc()))
                    bar.set_postfix_str(f"{mode} {participant}")
                    bar.update()
    bar.close()
    if failures:
        text = "\n".join(f"== {m} {p}\n{tb}" for m, p, tb in failures)
        (out_dir / "failures.log").write_text(text)
        raise UnitFailure(f"{len(failures)} of {len(units)} units failed; see "
                          f"{out_dir / 'failures.log'}\n{text}")
    return config_rows(config, csv_path)


def config_rows(config: TeachingConfig, csv_path) -> list[dict]:
    """Rows of ``csv_path`` that belong to ``config`` (its modes, participants, trials)."""
    wanted = {leaderboard.row_key(config.key(m, p, t), KEY_COLUMNS)
              for m in config.modes for p in config.participants
              for t in range(config.trials + 1)}
    return [r for r in leaderboard.read_rows(csv_path)
            if leaderboard.row_key(r, KEY_COLUMNS) in wanted]


# ---------------------------------------------------------------------- analysis
STAT_COLUMNS = ["comparison", "trial"] + statistics.STATISTICS_COLUMNS


def per_participant(rows, metric: str, trials=None) -> list[dict]:
    """Mean of ``metric`` over ``trials`` (default: the teaching trials 1..T) per
    (mode, participant)."""
    values: dict[tuple, list[float]] = {}
    for row in rows:
        trial = int(row["trial"])
        if (trials is None and trial == 0) or (trials is not None and trial not in trials):
            continue
        values.setdefault((row["mode"], row["participant"]), []).append(
            leaderboard.parse_float(row[metric]))
    return [{"env": ENV_ID, "mode": m, "participant": p, metric: float(np.mean(v))}
            for (m, p), v in values.items()]


def teaching_statistics(rows, modes, *, n_resamples: int = 9999) -> list[dict]:
    """The paper's comparisons between teaching modes (Wilcoxon, rank-biserial r, CI).

    - ``user_energy``: mean over the teaching trials, per participant (Fig. 10);
    - ``user_peak_force`` of trial 1 (the trial that needed the most correction);
    - ``user_correction_time``: mean over the teaching trials;
    - ``performance`` after every trial (trial 0: the initial model).

    Pairs are participants; ``r > 0`` means ``method_a`` (the mode listed first) has
    the larger values.
    """
    rows = list(rows)
    kwargs = dict(method_column="mode", pair_columns=("participant",), methods=list(modes),
                  n_resamples=n_resamples)
    out = []
    for metric in ("user_energy", "user_correction_time"):
        for r in statistics.compare_methods(per_participant(rows, metric), metric,
                                            group_columns=("env",), **kwargs):
            out.append({**r, "comparison": f"{metric} (mean of trials)", "trial": "1-T"})
    first = [r for r in rows if int(r["trial"]) == 1]
    for r in statistics.compare_methods(first, "user_peak_force", group_columns=("trial",),
                                        **kwargs):
        out.append({**r, "comparison": "user_peak_force (trial 1)"})
    for r in statistics.compare_methods(rows, "performance", group_columns=("trial",),
                                        **kwargs):
        out.append({**r, "comparison": "performance (autonomous)"})
    return out


#: The paper's claims on teaching (Sec. V-C), as (comparison, lower mode, higher mode).
CLAIMS = (
    ("user_energy (mean of trials)", "sa-p-gmr", "gc"),
    ("user_energy (mean of trials)", "sa-p-gmr", "sa-gmr"),
    ("user_energy (mean of trials)", "lopal", "gc"),
    ("user_energy (mean of trials)", "lopal", "sa-gmr"),
    ("user_peak_force (trial 1)", "lopal", "sa-p-gmr"),
)


def check_claims(stats_rows) -> list[dict]:
    """For each of :data:`CLAIMS`: the measured medians, r, CI, p and whether it holds
    (the claimed lower mode has the lower median and p < 0.05)."""
    out = []
    for comparison, low, high in CLAIMS:
        match = [r for r in stats_rows if r["comparison"] == comparison
                 and {r["method_a"], r["method_b"]} == {low, high}]
        if not match:
            continue
        r = match[0]
        flip = r["method_a"] != low
        median_low = r["median_b"] if flip else r["median_a"]
        median_high = r["median_a"] if flip else r["median_b"]
        effect = -r["r"] if flip else r["r"]
        ci = (-r["ci_high"], -r["ci_low"]) if flip else (r["ci_low"], r["ci_high"])
        direction = median_low < median_high
        out.append({"claim": f"{comparison}: {low} < {high}", "median_low": median_low,
                    "median_high": median_high, "r": effect, "ci_low": ci[0],
                    "ci_high": ci[1], "p_value": r["p_value"], "n_pairs": r["n_pairs"],
                    "direction": direction,
                    "holds": bool(direction and r["p_value"] < 0.05)})
    return out


def plot_teaching(rows, modes, out_dir) -> list[Path]:
    """Energy per mode (the paper's Fig. 10) and autonomous performance per trial."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    rows = list(rows)
    paths = []
    energy = per_participant(rows, "user_energy")
    fig, ax = plt.subplots(figsize=(5, 3.5))
    data = [[e["user_energy"] for e in energy if e["mode"] == m] for m in modes]
    ax.boxplot(data, tick_labels=list(modes))
    for i, values in enumerate(data, start=1):
        ax.scatter(np.full(len(values), i), values, s=12, alpha=0.7)
    ax.set_ylabel("user energy per trial (J)")
    ax.set_title("Energy injected by the participants")
    fig.tight_layout()
    paths.append(out_dir / "user_energy.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(5, 3.5))
    for mode in modes:
        by_trial: dict[int, list[float]] = {}
        for r in rows:
            if r["mode"] == mode:
                by_trial.setdefault(int(r["trial"]), []).append(
                    leaderboard.parse_float(r["performance"]))
        trials = sorted(by_trial)
        mean = np.array([np.nanmean(by_trial[t]) for t in trials])
        std = np.array([np.nanstd(by_trial[t]) for t in trials])
        ax.errorbar(trials, mean, yerr=std, marker="o", capsize=3, label=mode)
    ax.set_xlabel("teaching trial (0: initial demonstration)")
    ax.set_ylabel("pipe traced without penalty (%)")
    ax.set_title("Autonomous execution after each trial")
    ax.legend()
    fig.tight_layout()
    paths.append(out_dir / "performance_per_trial.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)
    return paths
