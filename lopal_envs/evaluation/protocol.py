"""The paper's incremental protocol (Sec. IV): sessions x growing demo sets x methods.

In each of S sessions the demonstrations are put in a random order (seeded by
``numpy.random.default_rng([seed, session])``); the first ``n`` of them, for n = 1, 2,
..., form the training set of one *unit* ``(session, n)``. Every method is fitted on it
through the registry (``lopal.fit``) and evaluated:

- open loop, when the model has ``reference``: M points evenly spaced in phase, scored
  by ``env.unwrapped.pose_penalties``;
- closed loop, when the model has ``policy``: one episode with
  :func:`lopal_envs.rollout.rollout`, the env made with ``action_mode="velocity"`` for
  ``"twist"`` policies and with its default action mode for ``"raw"`` ones.

No method is special-cased by name: the evaluator asks for capabilities. Units are
independent (everything is seeded per session), so they run in any order, in parallel
processes, and a killed run resumes from the leaderboard's rows.
"""

from __future__ import annotations

import importlib
import inspect
import math
import multiprocessing
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
from threadpoolctl import threadpool_limits

import lopal
from lopal_envs.evaluation import leaderboard
from lopal_envs.evaluation.metrics import demo_set_metrics, penalty_metrics, rollout_metrics

__all__ = [
    "COLUMNS",
    "DEFAULT_METHODS",
    "KEY_COLUMNS",
    "METRIC_COLUMNS",
    "TIMING_COLUMNS",
    "EnvCache",
    "EvaluationConfig",
    "UnitFailure",
    "evaluate_unit",
    "import_plugins",
    "planned_keys",
    "rollout_seed",
    "run_protocol",
    "session_order",
]

DEFAULT_METHODS = ("gmr", "p-gmr", "lp-gmr", "lp-gmr+i")

KEY_COLUMNS = [
    "env", "track", "env_kwargs", "demos", "method", "params", "settings",
    "n_demos", "session", "seed",
]
METRIC_COLUMNS = [
    "demo_order",
    "ref_points", "ref_penalty_count", "ref_penalty_fraction", "ref_penalty_path_fraction",
    "ref_path_length",
    "rollout_seed", "rollout_steps", "rollout_penalty_count", "rollout_penalty_fraction",
    "rollout_progress", "rollout_completed", "rollout_lap_time",
    "demo_penalty_count_mean", "demo_penalty_count_min",
    "demo_penalty_fraction_mean", "demo_penalty_fraction_min",
    "demo_penalty_path_fraction_mean", "demo_penalty_path_fraction_min",
]
TIMING_COLUMNS = ["fit_time_s", "reference_time_s", "rollout_time_s"]
COLUMNS = KEY_COLUMNS + METRIC_COLUMNS + TIMING_COLUMNS + ["lopal_version", "timestamp"]

# A lap counts as completed when the env says so (``info["is_success"]``, the Gymnasium
# robotics convention) or, for envs without that key, when it terminates at full progress.
_FULL_PROGRESS = 1.0 - 1e-6


@dataclass(frozen=True)
class EvaluationConfig:
    """Everything that determines the results of a protocol run.

    Parameters
    ----------
    env_id : str
    env_kwargs : dict
        Passed to ``gym.make`` (e.g. ``{"track": 3}``).
    methods : tuple of str
        Registry names.
    sessions : int
    max_demos : int or None
        Largest training-set size (default: all demos).
    seed : int
        Base seed: the demo order of session s comes from ``default_rng([seed, s])``.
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
    plugins : tuple of str
        Modules imported before fitting, in this process and in every worker: they
        register extra methods or envs (``lopal.register_method``, ``gym.register``).
    """

    env_id: str = "lopal/CarTrack-v0"
    env_kwargs: dict = field(default_factory=dict)
    methods: tuple = DEFAULT_METHODS
    sessions: int = 3
    max_demos: int | None = None
    seed: int = 0
    method_params: dict = field(default_factory=dict)
    policy_params: dict = field(default_factory=dict)
    ref_points: int = 1000
    rollout: bool = True
    rollout_max_steps: int | None = None
    demos_label: str = "default"
    plugins: tuple = ()

    def __post_init__(self):
        if self.sessions < 1:
            raise ValueError(f"sessions must be >= 1, got {self.sessions}")
        if self.max_demos is not None and self.max_demos < 1:
            raise ValueError(f"max_demos must be >= 1, got {self.max_demos}")
        if self.ref_points < 2:
            raise ValueError(f"ref_points must be >= 2, got {self.ref_points}")
        if not self.methods:
            raise ValueError("no method to evaluate")
        if len(set(self.methods)) != len(self.methods):
            raise ValueError(f"methods are repeated: {list(self.methods)}")

    def n_demos_range(self, n_available: int) -> range:
        """Training-set sizes 1 .. min(max_demos, n_available)."""
        top = n_available if self.max_demos is None else min(self.max_demos, n_available)
        return range(1, top + 1)

    def key(self, method: str, n_demos: int, session: int) -> dict:
        """The key columns of one leaderboard row."""
        params = {"fit": self.method_params.get(method, {}),
                  "policy": self.policy_params.get(method, {})}
        settings = {"ref_points": self.ref_points, "rollout": self.rollout,
                    "rollout_max_steps": self.rollout_max_steps}
        return {
            "env": self.env_id,
            "track": leaderboard.format_value(self.env_kwargs.get("track", "default")),
            "env_kwargs": leaderboard.format_value(dict(self.env_kwargs)),
            "demos": self.demos_label,
            "method": method,
            "params": leaderboard.format_value(params),
            "settings": leaderboard.format_value(settings),
            "n_demos": n_demos, "session": session, "seed": self.seed,
        }


def session_order(n_available: int, seed: int, session: int) -> np.ndarray:
    """The order in which session ``session`` adds the demonstrations (0-based indices)."""
    return np.random.default_rng([seed, session]).permutation(n_available)


def rollout_seed(seed: int, session: int, n_demos: int) -> int:
    """Env reset seed of a unit's closed-loop episode (the same for every method: paired)."""
    return int(np.random.SeedSequence([seed, session, n_demos]).generate_state(1)[0])


def _takes_action_mode(env_id: str) -> bool:
    """Whether the env's constructor has an ``action_mode`` parameter."""
    import gymnasium as gym
    from gymnasium.envs.registration import load_env_creator

    creator = gym.spec(env_id).entry_point
    if isinstance(creator, str):
        creator = load_env_creator(creator)
    parameters = inspect.signature(creator).parameters
    return "action_mode" in parameters or any(
        p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters.values())


class EnvCache:
    """One env per action mode, made on first use and reused across units.

    ``get(None)`` is the env with its default action mode, ``get("velocity")`` the one
    for twist policies (the default one for envs whose constructor takes no
    ``action_mode``: they have a single, twist-driven action space). Episodes start with a seeded ``reset``, so reuse does not leak
    state from one unit to the next.
    """

    def __init__(self, env_id: str, env_kwargs: dict):
        self.env_id = env_id
        self.env_kwargs = dict(env_kwargs)
        self._envs: dict = {}

    def get(self, action_mode: str | None = None):
        import gymnasium as gym

        import lopal_envs  # noqa: F401  (registers the env ids)

        if action_mode is not None and not _takes_action_mode(self.env_id):
            action_mode = None  # one action mode only (the pipe): twist_to_action serves it
        if action_mode not in self._envs:
            kwargs = dict(self.env_kwargs)
            if action_mode is not None:
                kwargs["action_mode"] = action_mode
            self._envs[action_mode] = gym.make(self.env_id, **kwargs)
        return self._envs[action_mode]

    def any(self):
        """Some env of this id (for ``pose_penalties``, which no action mode changes)."""
        return next(iter(self._envs.values())) if self._envs else self.get(None)

    def close(self):
        for env in self._envs.values():
            env.close()
        self._envs.clear()


@dataclass
class UnitFailure:
    """A method that raised while being fitted or evaluated; nothing is written for it."""

    session: int
    n_demos: int
    method: str
    error: str
    traceback: str

    def __str__(self) -> str:
        return (f"method '{self.method}' failed at session {self.session}, "
                f"n_demos {self.n_demos}: {self.error}")


def _nan_metrics() -> dict:
    return {c: math.nan for c in METRIC_COLUMNS + TIMING_COLUMNS}


def _closed_loop(model, policy_params: dict, envs: EnvCache, seed: int,
                 max_steps: int | None) -> dict:
    from lopal_envs.rollout import rollout, twist_controller

    # Trajectory models drive the env's twist interface; the env may advertise DS gains
    # suited to its dynamics (eq. 5's Table I gains are a robot arm's), user params win.
    defaults = {}
    if hasattr(model, "reference"):
        defaults = dict(getattr(envs.get("velocity").unwrapped, "ds_policy_defaults", {}))
    policy = model.policy(**{**defaults, **policy_params})
    mode = getattr(policy, "action_mode", "twist")
    env = envs.get("velocity" if mode == "twist" else None)
    last = {}

    def remember(obs, reward, terminated, truncated, info):
        last["info"] = info

    episode = rollout(env, twist_controller(env, policy), seed=seed, max_steps=max_steps,
                      on_step=remember)
    info = last.get("info", {})
    progress = float(info.get("progress", math.nan))
    if "is_success" in info:
        completed = bool(info["is_success"])
    else:
        completed = bool(episode.terminated and progress >= _FULL_PROGRESS)
    return rollout_metrics(episode.penalties, progress, completed, episode.dt)


def _evaluate_method(config: EvaluationConfig, subset, method: str, envs: EnvCache,
                     seed: int) -> dict:
    out = _nan_metrics()
    start = time.perf_counter()
    model = lopal.fit(subset, method, **config.method_params.get(method, {}))
    out["fit_time_s"] = time.perf_counter() - start
    if hasattr(model, "reference"):
        start = time.perf_counter()
        ref = model.reference(config.ref_points)
        penalties = np.asarray(envs.any().unwrapped.pose_penalties(ref.poses), dtype=float)
        out["reference_time_s"] = time.perf_counter() - start
        m = penalty_metrics(ref.poses, penalties)
        out.update(ref_points=len(ref), ref_penalty_count=m["count"],
                   ref_penalty_fraction=m["fraction"],
                   ref_penalty_path_fraction=m["path_fraction"],
                   ref_path_length=m["path_length"])
    if config.rollout and hasattr(model, "policy"):
        start = time.perf_counter()
        r = _closed_loop(model, config.policy_params.get(method, {}), envs, seed,
                         config.rollout_max_steps)
        out["rollout_time_s"] = time.perf_counter() - start
        out["rollout_seed"] = seed
        out.update({f"rollout_{k}": v for k, v in r.items()})
    return out


def evaluate_unit(config: EvaluationConfig, demos: Sequence, session: int, n_demos: int,
                  methods: Sequence[str] | None = None, envs: EnvCache | None = None
                  ) -> tuple[list[dict], list[UnitFailure]]:
    """Fit and evaluate ``methods`` on the first ``n_demos`` demos of ``session``'s order.

    Parameters
    ----------
    config : EvaluationConfig
    demos : sequence of lopal.Demonstration
        The whole set (the session's order picks from it).
    session, n_demos : int
    methods : sequence of str, optional
        Default: ``config.methods``.
    envs : EnvCache, optional
        Reused across calls when given (closed by the caller); else made and closed here.

    Returns
    -------
    rows : list of dict
        One leaderboard row (:data:`COLUMNS`) per method that succeeded.
    failures : list of UnitFailure
        The methods that raised (fit, reference or rollout).
    """
    own_envs = envs is None
    envs = envs if envs is not None else EnvCache(config.env_id, config.env_kwargs)
    order = session_order(len(demos), config.seed, session)[:n_demos]
    subset = [demos[i] for i in order]
    demo_metrics = demo_set_metrics(subset)
    seed = rollout_seed(config.seed, session, n_demos)
    rows, failures = [], []
    try:
        for method in (config.methods if methods is None else methods):
            try:
                metrics = _evaluate_method(config, subset, method, envs, seed)
            except Exception as exc:  # one failing method must not stop the others
                failures.append(UnitFailure(session, n_demos, method,
                                            f"{type(exc).__name__}: {exc}",
                                            traceback.format_exc()))
                continue
            metrics["demo_order"] = " ".join(str(int(i)) for i in order)
            metrics.update({f"demo_penalty_{k}": v for k, v in demo_metrics.items()})
            rows.append({**config.key(method, n_demos, session), **metrics,
                         "lopal_version": lopal.__version__,
                         "timestamp": datetime.now(timezone.utc).isoformat(timespec="seconds")})
    finally:
        if own_envs:
            envs.close()
    return rows, failures


def planned_keys(config: EvaluationConfig, n_available: int) -> list[tuple[str, ...]]:
    """Leaderboard keys of every row a run of ``config`` produces."""
    return [
        leaderboard.row_key(config.key(m, n, s), KEY_COLUMNS)
        for s in range(config.sessions) for n in config.n_demos_range(n_available)
        for m in config.methods
    ]


# Worker processes keep the demos and their envs between units (set by the initializer).
_WORKER: dict = {}


def import_plugins(modules: Sequence[str]) -> None:
    """Import ``modules`` (which register methods or envs); a missing one is named."""
    for name in modules:
        try:
            importlib.import_module(name)
        except ImportError as exc:
            raise ImportError(f"cannot import plugin module '{name}': {exc}") from exc


def _init_worker(config: EvaluationConfig, demos) -> None:
    # One BLAS thread per process: EM's many tiny (D x D) solves gain nothing from
    # threads and, with cores shared, run 10-50x slower with them (measured).
    threadpool_limits(1)
    import_plugins(config.plugins)
    _WORKER.update(config=config, demos=demos,
                   envs=EnvCache(config.env_id, config.env_kwargs))


def _run_in_worker(session: int, n_demos: int, methods: list[str]):
    return session, n_demos, *evaluate_unit(_WORKER["config"], _WORKER["demos"], session,
                                            n_demos, methods, _WORKER["envs"])


def run_protocol(config: EvaluationConfig, demos: Sequence, leaderboard_path,
                 *, jobs: int = 1, progress: bool = True,
                 on_unit: Callable[[int, int, list, list], None] | None = None
                 ) -> list[UnitFailure]:
    """Run every pending unit of ``config`` and append its rows to the leaderboard.

    Rows already in ``leaderboard_path`` (same key) are skipped, so a killed run resumes
    where it stopped; each unit's rows are appended as soon as it finishes.

    Parameters
    ----------
    config : EvaluationConfig
    demos : sequence of lopal.Demonstration
    leaderboard_path : path-like
    jobs : int
        Worker processes (spawned); 1 runs in this process. Results do not depend on it.
        BLAS runs single-threaded in either case.
    progress : bool
        Show a tqdm bar over the units.
    on_unit : callable, optional
        ``on_unit(session, n_demos, rows, failures)`` after each unit is written.

    Returns
    -------
    list of UnitFailure
        Methods that raised; their rows are not written, so a re-run retries them.
    """
    from tqdm.auto import tqdm

    if len(demos) == 0:
        raise ValueError("no demonstrations to evaluate")
    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    import_plugins(config.plugins)
    path = Path(leaderboard_path)
    done = leaderboard.existing_keys(path, KEY_COLUMNS)
    units = []
    for session in range(config.sessions):
        for n in config.n_demos_range(len(demos)):
            todo = [m for m in config.methods
                    if leaderboard.row_key(config.key(m, n, session), KEY_COLUMNS) not in done]
            if todo:
                units.append((session, n, todo))
    failures: list[UnitFailure] = []
    total = config.sessions * len(config.n_demos_range(len(demos)))
    bar = tqdm(total=total, initial=total - len(units), desc="units (session, n_demos)",
               unit="unit", disable=not progress, dynamic_ncols=True)

    def finish(session, n_demos, rows, unit_failures):
        leaderboard.append_rows(path, rows, COLUMNS)
        failures.extend(unit_failures)
        for f in unit_failures:
            bar.write(f"warning: {f}")
        bar.update(1)
        if on_unit is not None:
            on_unit(session, n_demos, rows, unit_failures)

    try:
        if jobs == 1 or len(units) <= 1:
            envs = EnvCache(config.env_id, config.env_kwargs)
            try:
                with threadpool_limits(1):  # as in the workers (see _init_worker)
                    for session, n, todo in units:
                        finish(session, n, *evaluate_unit(config, demos, session, n, todo,
                                                          envs))
            finally:
                envs.close()
        else:
            context = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=min(jobs, len(units)), mp_context=context,
                                     initializer=_init_worker,
                                     initargs=(config, list(demos))) as pool:
                pending = {pool.submit(_run_in_worker, *u) for u in units}
                try:
                    while pending:
                        finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                        for future in finished:
                            finish(*future.result())
                except BaseException:
                    for future in pending:
                        future.cancel()
                    raise
    finally:
        bar.close()
    return failures
