"""The paper's incremental LfD protocol (Sec. IV; Sec. V-C for the pipe): sessions x growing
demo sets x methods.

Two ways to form the sessions' training sets, both seeded:

- **orders** (the car, Sec. IV-A): in each of S sessions all D demonstrations are put in
  a random order (``numpy.random.default_rng([seed, session])``); the first ``n`` of
  them, n = 1, 2, ..., form the training set of one *unit* ``(session, n)``;
- **datasets** (the pipe, Sec. V-A: "six datasets of four demonstrations"): the demos
  are shuffled once (``default_rng([seed, DATASETS_STREAM])``) and cut into disjoint
  datasets of ``dataset_size``; session s grows dataset s one demonstration at a time.

Every method is fitted on a unit's training set through the registry (``lopal.fit``)
and evaluated through its capabilities, never its name:

- open loop, when the model has ``reference``: M points evenly spaced in phase, scored
  by the env's ``pose_penalties``;
- closed loop, when the model has ``policy``: one episode with
  :func:`lopal_envs.rollout.rollout`, in the env's twist action space
  (``twist_action_kwargs``) for ``"twist"`` policies and its default one for ``"raw"``
  policies, scored by step and by driven distance.

Units are independent (everything is seeded per session), so they run in any order and
on any backend of :mod:`lopal_envs.experiments.runner`.
"""

from __future__ import annotations

import math
import time
import traceback
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

import lopal
from lopal.gmm import FitCache, shared_fits
from lopal_envs.experiments import leaderboard
from lopal_envs.experiments.contract import EnvCache, check_contract, make_study_env
from lopal_envs.experiments.metrics import (
    demo_set_metrics,
    path_penalty_fraction,
    penalty_metrics,
    rollout_metrics,
)
from lopal_envs.experiments.provenance import demo_set_hash, row_provenance
from lopal_envs.experiments.runner import run_study
from lopal_envs.experiments.units import FileBytes, Unit, UnitFailure, UnitResult

__all__ = [
    "DEFAULT_METHODS",
    "KEY_COLUMNS",
    "SCHEMA",
    "TWIST",
    "EvaluationConfig",
    "LfDStudy",
    "VideoOptions",
    "WorkerCache",
    "evaluate_unit",
    "import_plugins",
    "lfd_envs",
    "rollout_seed",
    "run_protocol",
    "session_order",
]

DEFAULT_METHODS = ("gmr", "p-gmr", "lp-gmr", "lp-gmr+i")

KEY_COLUMNS = ("env", "env_kwargs", "demos", "demo_set", "method", "params", "settings",
               "n_demos", "session", "seed")
SCHEMA = leaderboard.Schema.for_study("lfd", KEY_COLUMNS)

DATASETS_STREAM = 0xDA7A  # the seed word of the one shuffle that forms disjoint datasets
# A lap counts as completed when the env says so (``info["is_success"]``, the Gymnasium
# robotics convention) or, for envs without that key, when it terminates at full progress.
_FULL_PROGRESS = 1.0 - 1e-6


def import_plugins(modules: Sequence[str]) -> None:
    """Import ``modules`` (which register methods or envs); a missing one is named."""
    import importlib

    for name in modules:
        try:
            importlib.import_module(name)
        except ImportError as exc:
            raise ImportError(f"cannot import plugin module '{name}': {exc}") from exc


@dataclass(frozen=True)
class VideoOptions:
    """Which closed-loop episodes of a protocol run are filmed, and how.

    No result depends on them: they are not part of the leaderboard's key.

    Parameters
    ----------
    units : int
        Film every method's closed-loop episode of the first ``units`` units (in plan
        order) to ``videos/<method>_session<s>_n<n>.mp4``; 0: none.
    fps, speed : float
        Frame rate and playback speed (x real time) of the videos.
    detail : {"fast", "full"}
        The pipe's frames (:func:`lopal_envs.video.episode_painter`).
    """

    units: int = 0
    fps: float = 10.0
    speed: float = 8.0
    detail: str = "fast"

    def __post_init__(self):
        if int(self.units) != self.units or self.units < 0:
            raise ValueError(f"videos must be an integer >= 0, got {self.units}")
        for name in ("fps", "speed"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"video_{name} must be a positive number, got "
                                 f"{getattr(self, name)}")
        from lopal_envs.render_details import DETAILS

        if self.detail not in DETAILS:
            raise ValueError(f"video_detail must be one of {DETAILS}, got {self.detail!r}")


@dataclass(frozen=True)
class EvaluationConfig:
    """Everything that determines the results of a protocol run, and its videos.

    The protocol's fields make the leaderboard's key (:meth:`key`); ``videos`` (which
    episodes are filmed) changes no result.

    Parameters
    ----------
    env_id : str
    env_kwargs : dict
        Passed to ``gym.make`` (e.g. ``{"track": 3}``).
    methods : tuple of str
        Registry names.
    sessions : int or None
        Sessions; None: 3 with orders, every dataset with ``dataset_size``.
    max_demos : int or None
        Largest training-set size (default: all demos, or the dataset size).
    seed : int
        Base seed of the demo orders, datasets and rollout seeds (>= 0).
    method_params : dict
        ``{method: {param: value}}`` for ``lopal.fit``.
    policy_params : dict
        ``{method: {param: value}}`` for ``model.policy``.
    ref_points : int
        M, the number of reference points scored open loop.
    rollout : bool
        Run the closed-loop episode.
    rollout_max_steps : int or None
        Cut episodes shorter than the env's own limit.
    demos_label : str
        Name of the demo set in the leaderboard (``"default"`` or the folder).
    dataset_size : int or None
        None: every session orders all demos. k: disjoint datasets of k demos (the
        pipe study's six datasets of four).
    plugins : tuple of str
        Modules imported before fitting, in this process and in every worker: they
        register extra methods or envs (``lopal.register_method``, ``gym.register``).
    videos : VideoOptions
        The closed-loop episodes filmed (default: none).
    """

    env_id: str = "lopal/CarTrack-v0"
    env_kwargs: dict = field(default_factory=dict)
    methods: tuple = DEFAULT_METHODS
    sessions: int | None = None
    max_demos: int | None = None
    seed: int = 0
    method_params: dict = field(default_factory=dict)
    policy_params: dict = field(default_factory=dict)
    ref_points: int = 1000
    rollout: bool = True
    rollout_max_steps: int | None = None
    demos_label: str = "default"
    dataset_size: int | None = None
    plugins: tuple = ()
    videos: VideoOptions = field(default_factory=VideoOptions)

    def __post_init__(self):
        for name in ("sessions", "max_demos", "dataset_size", "rollout_max_steps"):
            value = getattr(self, name)
            if value is not None and (int(value) != value or value < 1):
                raise ValueError(f"{name} must be a positive integer, got {value}")
        if int(self.seed) != self.seed or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {self.seed}")
        if int(self.ref_points) != self.ref_points or self.ref_points < 2:
            raise ValueError(f"ref_points must be an integer >= 2, got {self.ref_points}")
        if not isinstance(self.videos, VideoOptions):
            raise TypeError(f"videos must be a VideoOptions, got {self.videos!r}")
        if self.videos.units and not self.rollout:
            raise ValueError("videos film the closed-loop episodes: they need rollout=True")
        if not self.methods:
            raise ValueError("no method to evaluate")
        if len(set(self.methods)) != len(self.methods):
            raise ValueError(f"methods are repeated: {list(self.methods)}")

    def n_sessions(self, n_available: int) -> int:
        if self.dataset_size is None:
            return 3 if self.sessions is None else self.sessions
        n_sets = n_available // self.dataset_size
        if n_sets < 1:
            raise ValueError(f"dataset_size {self.dataset_size} needs at least that many "
                             f"demonstrations, there are {n_available}")
        if self.sessions is not None and self.sessions > n_sets:
            raise ValueError(f"{self.sessions} sessions of disjoint datasets of "
                             f"{self.dataset_size} need {self.sessions * self.dataset_size} "
                             f"demonstrations, there are {n_available}")
        return n_sets if self.sessions is None else self.sessions

    def n_demos_range(self, n_available: int) -> range:
        """Training-set sizes 1 .. the largest."""
        top = n_available if self.dataset_size is None else self.dataset_size
        if self.max_demos is not None:
            top = min(top, self.max_demos)
        return range(1, top + 1)

    def key(self, method: str, n_demos: int, session: int, demo_set: str) -> dict:
        """The key columns of one leaderboard row."""
        params = {"fit": self.method_params.get(method, {}),
                  "policy": self.policy_params.get(method, {})}
        # the version: a release that changes a default computes its own rows
        settings = {"ref_points": self.ref_points, "rollout": self.rollout,
                    "rollout_max_steps": self.rollout_max_steps,
                    "dataset_size": self.dataset_size, "lopal": lopal.__version__}
        return {
            "env": self.env_id,
            "env_kwargs": leaderboard.format_value(dict(self.env_kwargs)),
            "demos": self.demos_label, "demo_set": demo_set, "method": method,
            "params": leaderboard.format_value(params),
            "settings": leaderboard.format_value(settings),
            "n_demos": n_demos, "session": session, "seed": self.seed,
        }


def session_order(n_available: int, seed: int, session: int,
                  dataset_size: int | None = None) -> np.ndarray:
    """The order in which session ``session`` adds the demonstrations (0-based indices)."""
    if dataset_size is None:
        return np.random.default_rng([seed, session]).permutation(n_available)
    shuffled = np.random.default_rng([seed, DATASETS_STREAM]).permutation(n_available)
    return shuffled[session * dataset_size:(session + 1) * dataset_size]


def rollout_seed(seed: int, session: int, n_demos: int) -> int:
    """Env reset seed of a unit's closed-loop episode (the same for every method: paired)."""
    return int(np.random.SeedSequence([seed, session, n_demos]).generate_state(1)[0])


#: :func:`lfd_envs`'s key of the env whose action space ``twist_to_action`` serves.
TWIST = "twist"


def lfd_envs(env_id: str, env_kwargs: dict) -> EnvCache:
    """The envs a worker of the LfD protocol drives, made on first use.

    ``get()`` is the env as registered, ``get(TWIST)`` the one whose action space
    ``twist_to_action`` serves (made with the env's ``twist_action_kwargs``; the
    registered one where those are empty).
    """
    def make(key):
        import lopal_envs  # noqa: F401  (registers the env ids)

        if key is None:
            return make_study_env(env_id, env_kwargs)
        if key != TWIST:
            raise KeyError(f"the LfD protocol's envs are None and {TWIST!r}, not {key!r}")
        extra = dict(check_contract(envs.get()).twist_action_kwargs)
        return envs.get() if not extra else make_study_env(env_id, env_kwargs, **extra)

    envs = EnvCache(make)
    return envs


@dataclass
class WorkerCache:
    """What a worker keeps across a run's units: its envs, and its GMM fits (a unit
    that fits the data of an earlier one on the same worker reuses that fit)."""

    envs: EnvCache
    fits: FitCache = field(default_factory=FitCache)

    def close(self):
        self.envs.close()
        self.fits.clear()


def video_path(method: str, session: int, n_demos: int) -> str:
    """Where a unit's video of ``method`` goes, relative to the run folder."""
    return f"videos/{method}_session{session}_n{n_demos}.mp4"


def _closed_loop(model, policy_params: dict, envs: EnvCache, seed: int,
                 max_steps: int | None, video: dict | None = None) -> dict:
    """Run (and, with ``video``: ``{"path", "title", "fps", "speed", "detail"}``, film)
    the episode."""
    from lopal_envs.rollout import rollout, twist_controller

    # Trajectory models drive the env's twist interface with the DS gains it advertises
    # (eq. 5's Table I gains are a robot arm's); user-given params win.
    defaults = {}
    if hasattr(model, "reference"):
        defaults = dict(check_contract(envs.get(TWIST)).ds_policy_defaults)
    policy = model.policy(**{**defaults, **policy_params})
    env = envs.get(TWIST if getattr(policy, "action_mode", "twist") == "twist" else None)
    last, progress = {}, []

    def start(obs, info):
        progress.append(float(info["progress"]))

    def remember(obs, reward, terminated, truncated, info):
        last["info"] = info
        progress.append(float(info["progress"]))

    if video is None:
        episode = rollout(env, twist_controller(env, policy), seed=seed,
                          max_steps=max_steps, on_reset=start, on_step=remember)
    else:
        from lopal_envs.video import record_policy_video

        episode = record_policy_video(
            env, policy, video["path"], seed=seed, max_steps=max_steps, on_reset=start,
            on_step=remember,
            reference=model.reference() if hasattr(model, "reference") else None,
            fps=video["fps"], speed=video["speed"], title=video["title"],
            detail=video["detail"])
    info = last.get("info", {})
    if "is_success" in info:
        completed = bool(info["is_success"])
    else:
        completed = bool(episode.terminated and progress[-1] >= _FULL_PROGRESS)
    return rollout_metrics(episode.poses, episode.penalties, progress, completed, episode.dt)


def _evaluate_method(config: EvaluationConfig, subset, method: str, envs: EnvCache,
                     seed: int, video: dict | None = None) -> dict:
    from lopal_envs.experiments.metrics import study_metrics

    out = {m.name: math.nan for m in study_metrics("lfd")}
    start = time.perf_counter()
    model = lopal.fit(subset, method, **config.method_params.get(method, {}))
    out["fit_time_s"] = time.perf_counter() - start
    if hasattr(model, "reference"):
        start = time.perf_counter()
        ref = model.reference(config.ref_points)
        contract = check_contract(envs.get())
        penalties = np.asarray(contract.pose_penalties(ref.poses), dtype=float)
        out["reference_time_s"] = time.perf_counter() - start
        m = penalty_metrics(ref.poses, penalties)
        out.update(ref_points=len(ref), ref_penalty_count=m["count"],
                   ref_penalty_fraction=m["fraction"],
                   ref_penalty_path_fraction=m["path_fraction"],
                   ref_path_length=m["path_length"])
        pose_quality = getattr(contract, "pose_quality", None)
        if pose_quality is not None:  # the path-weighted mean of the continuous quality
            out["ref_quality_path_mean"] = path_penalty_fraction(ref.poses,
                                                                 pose_quality(ref.poses))
    if config.rollout and hasattr(model, "policy"):
        start = time.perf_counter()
        r = _closed_loop(model, config.policy_params.get(method, {}), envs, seed,
                         config.rollout_max_steps, video)
        out["rollout_time_s"] = time.perf_counter() - start
        out["rollout_seed"] = seed
        out.update({f"rollout_{k}": v for k, v in r.items()})
    return out


@dataclass(frozen=True)
class LfDStudy:
    """The protocol as a :class:`~lopal_envs.experiments.runner.Study` (picklable)."""

    config: EvaluationConfig
    demos: tuple
    schema: leaderboard.Schema = SCHEMA

    def __post_init__(self):
        if len(self.demos) == 0:
            raise ValueError("no demonstrations to evaluate")
        object.__setattr__(self, "demos", tuple(self.demos))
        object.__setattr__(self, "_demo_set", demo_set_hash(self.demos))
        self.config.n_sessions(len(self.demos))  # dataset sizes that cannot be met raise

    @property
    def demo_set(self) -> str:
        return self._demo_set

    def row_key(self, method: str, n_demos: int, session: int) -> tuple:
        return leaderboard.row_key(self.config.key(method, n_demos, session, self.demo_set),
                                   KEY_COLUMNS)

    def plan(self) -> list[Unit]:
        n = len(self.demos)
        units = [(s, k) for s in range(self.config.n_sessions(n))
                 for k in self.config.n_demos_range(n)]
        return [Unit(f"session {s}, n_demos {k}",
                     tuple(self.row_key(m, k, s) for m in self.config.methods), (s, k),
                     tuple(video_path(m, s, k) for m in self.config.methods)
                     if index < self.config.videos.units else ())
                for index, (s, k) in enumerate(units)]

    def open(self) -> WorkerCache:
        import_plugins(self.config.plugins)
        return WorkerCache(lfd_envs(self.config.env_id, self.config.env_kwargs))

    def run(self, spec, todo: frozenset, context: WorkerCache) -> UnitResult:
        import tempfile
        from pathlib import Path


        session, n_demos = spec
        methods = [m for m in self.config.methods
                   if self.row_key(m, n_demos, session) in todo]
        index = next(i for i, u in enumerate(self.plan()) if u.spec == spec)
        if index >= self.config.videos.units:
            rows, failures = evaluate_unit(self, session, n_demos, methods, context.envs,
                                           fits=context.fits)
            return UnitResult(rows=rows, failures=failures)
        # films are made here and sent back as bytes: the driver writes every file
        with tempfile.TemporaryDirectory() as tmp:
            rows, failures = evaluate_unit(self, session, n_demos, methods, context.envs,
                                           video_dir=Path(tmp), fits=context.fits)
            artifacts = {}
            for method in methods:
                made = Path(tmp) / Path(video_path(method, session, n_demos)).name
                if made.exists():
                    artifacts[video_path(method, session, n_demos)] = FileBytes(
                        made.read_bytes())
        return UnitResult(rows=rows, failures=failures, artifacts=artifacts)

    def close(self, context: WorkerCache) -> None:
        context.close()


def evaluate_unit(study: LfDStudy, session: int, n_demos: int,
                  methods: Sequence[str] | None = None, envs: EnvCache | None = None,
                  video_dir=None, fits: FitCache | None = None
                  ) -> tuple[list[dict], list[UnitFailure]]:
    """Fit and evaluate ``methods`` on the first ``n_demos`` demos of ``session``'s order.

    Parameters
    ----------
    study : LfDStudy
    session, n_demos : int
    methods : sequence of str, optional
        Default: every method of the study's config.
    envs : EnvCache, optional
        :func:`lfd_envs` reused across calls when given (closed by the caller); else made
        and closed here.
    video_dir : path-like, optional
        Film each method's closed-loop episode into this folder
        (``<method>_session<s>_n<n>.mp4``).
    fits : FitCache, optional
        Fits of earlier units to reuse and add to (:class:`WorkerCache`); else the
        unit's methods share their fits only with each other.

    Returns
    -------
    rows : list of dict
        One leaderboard row (``SCHEMA.columns``) per method that succeeded.
    failures : list of UnitFailure
        The methods that raised (fit, reference or rollout).
    """
    config = study.config
    own_envs = envs is None
    envs = envs if envs is not None else lfd_envs(config.env_id, config.env_kwargs)
    order = session_order(len(study.demos), config.seed, session,
                          config.dataset_size)[:n_demos]
    subset = [study.demos[i] for i in order]
    demo_metrics = demo_set_metrics(subset)
    seed = rollout_seed(config.seed, session, n_demos)
    unit = f"session {session}, n_demos {n_demos}"
    rows, failures = [], []
    try:
        with shared_fits(fits):  # LP-GMR and LP-GMR+I encode the same samples: one EM
            for method in (config.methods if methods is None else methods):
                video = None if video_dir is None else {
                    "path": f"{video_dir}/{method}_session{session}_n{n_demos}.mp4",
                    "title": f"{method}, session {session}, {n_demos} demo(s)",
                    "fps": config.videos.fps, "speed": config.videos.speed,
                    "detail": config.videos.detail}
                try:
                    metrics = _evaluate_method(config, subset, method, envs, seed, video)
                except Exception as exc:  # one failing method must not stop the others
                    failures.append(UnitFailure(unit, f"method '{method}'",
                                                f"{type(exc).__name__}: {exc}",
                                                traceback.format_exc()))
                    continue
                metrics["demo_order"] = " ".join(str(int(i)) for i in order)
                metrics["train_demos"] = demo_set_hash(subset)
                metrics.update({f"demo_penalty_{k}": v for k, v in demo_metrics.items()})
                rows.append({**config.key(method, n_demos, session, study.demo_set),
                             **metrics, **row_provenance()})
    finally:
        if own_envs:
            envs.close()
    return rows, failures


def run_protocol(config: EvaluationConfig, demos: Sequence, leaderboard_path, *,
                 jobs: int = 1, backend=None, progress: bool = True,
                 on_unit: Callable | None = None) -> list[UnitFailure]:
    """Run every pending unit of ``config`` on ``demos`` (see :func:`run_study`)."""
    import_plugins(config.plugins)
    return run_study(LfDStudy(config, tuple(demos)), leaderboard_path, jobs=jobs,
                     backend=backend, progress=progress, on_unit=on_unit)
