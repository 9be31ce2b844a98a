"""The imperfection benchmark: the LfD protocol on every family of imperfect demos.

For every family of :data:`~lopal_envs.experiments.imperfection.families.FAMILIES`,
each *session* draws its own set of five demonstrations from the family's generator
(seed = session) on the family's held-out track or pipe; a unit ``(family, session,
n)`` fits every method on the first ``n`` of them (in the session's seeded order,
:func:`~lopal_envs.experiments.lfd.session_order`) and scores the reference and the
closed-loop episode exactly as the LfD study does
(:func:`~lopal_envs.experiments.lfd.evaluate_unit`; its rows, its schema). ``variants``
are parameter sets fitted beside each other (the leave-one-family-out search of the
defaults, :mod:`~lopal_envs.experiments.imperfection.selection`); their rows are keyed
by their parameters, so the runner resumes every one by key.

``lopal-evaluate --benchmark imperfection --out DIR`` runs the defaults (:func:`main`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lopal_envs.experiments import leaderboard
from lopal_envs.experiments.imperfection.families import CAR_ENV, FAMILIES, family_env, generate
from lopal_envs.experiments.lfd import (
    DEFAULT_METHODS,
    SCHEMA,
    EvaluationConfig,
    LfDStudy,
    WorkerCache,
    evaluate_unit,
    lfd_envs,
)
from lopal_envs.experiments.units import Unit, UnitResult

__all__ = ["N_DEMOS", "SESSIONS", "ImperfectionStudy", "Variant", "main"]

#: Training-set sizes of every session.
N_DEMOS = (1, 2, 3, 5)
#: Sessions (demo sets drawn) per family: the pipe's closed loop costs 10x the car's.
SESSIONS = {CAR_ENV: 6, "lopal/PipeTrace-v0": 4}


@dataclass(frozen=True)
class Variant:
    """Fit parameters (``params``) and policy parameters (``policy``, for
    ``model.policy``: they win over the env's advertised DS gains) given to ``methods``
    (every other method is not fitted)."""

    params: dict = field(default_factory=dict)
    methods: tuple = DEFAULT_METHODS
    policy: dict = field(default_factory=dict)


@dataclass(frozen=True)
class ImperfectionStudy:
    """The benchmark as a :class:`~lopal_envs.experiments.units.Study` (picklable).

    Parameters
    ----------
    families : tuple of str
    sessions : dict or None
        ``{env_id: sessions}``; default :data:`SESSIONS`.
    n_demos : tuple of int
    variants : tuple of Variant
        Default: the defaults, every method.
    rollout : bool
        Run the closed-loop episodes (False: the references only).
    seed : int
        Seed of the sessions' orders and rollouts (the demo sets' is the session).
    ref_points : int
    """

    families: tuple = tuple(FAMILIES)
    sessions: dict | None = None
    n_demos: tuple = N_DEMOS
    variants: tuple = (Variant(),)
    rollout: bool = True
    seed: int = 0
    ref_points: int = 1000
    schema: leaderboard.Schema = SCHEMA

    def __post_init__(self):
        unknown = [f for f in self.families if f not in FAMILIES]
        if unknown:
            raise ValueError(f"unknown families {unknown}; families: {', '.join(FAMILIES)}")
        sets = {}
        for family in self.families:
            env = family_env(family)
            try:
                for session in range(self.n_sessions(family)):
                    sets[family, session] = tuple(generate(family, session,
                                                           max(self.n_demos), env))
            finally:
                env.close()
        object.__setattr__(self, "_sets", sets)

    def n_sessions(self, family: str) -> int:
        return (self.sessions or SESSIONS)[FAMILIES[family].env_id]

    def demos(self, family: str, session: int) -> tuple:
        """The demo set of one session of a family."""
        return self._sets[family, session]

    def protocol(self, family: str, session: int, variant: Variant) -> LfDStudy:
        """The LfD study whose unit ``(session, n)`` is this study's ``(family, session, n)``."""
        f = FAMILIES[family]
        config = EvaluationConfig(
            env_id=f.env_id, env_kwargs=f.env_kwargs, methods=variant.methods,
            max_demos=max(self.n_demos), seed=self.seed, ref_points=self.ref_points,
            method_params={m: dict(variant.params) for m in variant.methods if variant.params},
            policy_params={m: dict(variant.policy) for m in variant.methods if variant.policy},
            rollout=self.rollout, demos_label=f"imperfection/{family}")
        return LfDStudy(config, self.demos(family, session))

    def plan(self) -> list[Unit]:
        units = []
        for family in self.families:
            for session in range(self.n_sessions(family)):
                studies = [self.protocol(family, session, v) for v in self.variants]
                for n in self.n_demos:
                    keys = tuple(s.row_key(m, n, session) for s in studies
                                 for m in s.config.methods)
                    units.append(Unit(f"{family}, session {session}, n_demos {n}", keys,
                                      (family, session, n)))
        return units

    def open(self) -> dict:
        return {}  # a WorkerCache per family, made on first use

    def run(self, spec, todo: frozenset, context: dict) -> UnitResult:
        family, session, n = spec
        f = FAMILIES[family]
        cache = context.get(family)
        if cache is None:
            cache = context[family] = WorkerCache(lfd_envs(f.env_id, f.env_kwargs))
        result = UnitResult()
        for variant in self.variants:
            study = self.protocol(family, session, variant)
            methods = [m for m in variant.methods if study.row_key(m, n, session) in todo]
            if methods:
                rows, failures = evaluate_unit(study, session, n, methods, cache.envs,
                                               fits=cache.fits)
                result.rows += rows
                result.failures += failures
        return result

    def close(self, context: dict) -> None:
        for cache in context.values():
            cache.close()


def main(out, *, jobs: int | None = None, progress: bool = True, backend=None) -> int:
    """``lopal-evaluate --benchmark imperfection``: run the benchmark into ``out``,
    then write ``summary.csv`` (per family, method, n) and ``comparison.csv``
    (LP-GMR+I against the best other method; :mod:`.report`)."""
    import os
    import time
    from pathlib import Path

    from lopal_envs.experiments.imperfection.report import write_reports
    from lopal_envs.experiments.runner import run_study, study_rows

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    study = ImperfectionStudy()
    jobs = jobs or len(os.sched_getaffinity(0))
    start = time.perf_counter()
    failures = run_study(study, out / "leaderboard.csv", jobs=jobs, backend=backend,
                         progress=progress)
    rows = study_rows(study, out / "leaderboard.csv")
    print(f"imperfection benchmark: {len(study.plan())} units, {len(rows)} rows in "
          f"{time.perf_counter() - start:.0f} s; leaderboard {out / 'leaderboard.csv'}")
    demo_sets = [(f, s, study.protocol(f, s, Variant()).demo_set)
                 for f, s in study._sets]
    for path in write_reports(rows, out, demo_sets):
        print(f"wrote {path}")
    for failure in failures:
        print(f"failed: {failure}")
    return 1 if failures else 0
