"""Every parameter of :data:`lopal.presets.PARAMETERS` on the imperfection benchmark, one
at a time from the defaults, with its leave-one-family-out verdict.

For every parameter, :data:`CANDIDATES` lists the values tried besides the default (the
paper preset's first where it differs) and the families it can act on. Fit parameters
are scored by the reference (``ref_penalty_path_fraction``, references only), policy
parameters by the closed loop (``rollout_penalty_path_fraction``, with the share of
episodes that reach the end, ``rollout_completed``: a slower policy lowers the penalised
fraction by not arriving, as ``s_min`` 0.2 does), on the sessions' sets
of n = 1-3 demos (:class:`~.study.ImperfectionStudy`; LP-GMR+I only, P-GMR for
``prune_threshold``, the only method it acts on). Per value: the mean over the families
(each weighs the same), its difference against the default with a paired Wilcoxon over
the (family, session, n) pairs, how many pairs it changes beyond rounding, and how often
the leave-one-family-out choice (:func:`~.selection.lofo_choices`) picks it. ``python -m
lopal_envs.experiments.imperfection.effects --out DIR`` runs the studies (resumable by
key) and writes ``DIR/effects.csv``.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
from collections import defaultdict
from dataclasses import dataclass

import numpy as np

from lopal.presets import PARAMETERS
from lopal_envs.experiments.imperfection.families import CAR_ENV, FAMILIES, PIPE_ENV
from lopal_envs.experiments.imperfection.report import family_of
from lopal_envs.experiments.imperfection.selection import SEARCH_N_DEMOS, lofo_choices
from lopal_envs.experiments.imperfection.study import ImperfectionStudy, Variant
from lopal_envs.experiments.statistics import paired_test

__all__ = ["CANDIDATES", "EFFECTS_COLUMNS", "SCOPES", "Candidates", "effects_table",
           "main", "studies"]

#: The families each scope measures.
SCOPES = {"all": tuple(FAMILIES),
          "car": tuple(f for f, v in FAMILIES.items() if v.env_id == CAR_ENV),
          "pipe": tuple(f for f, v in FAMILIES.items() if v.env_id == PIPE_ENV)}
TARGET = "lp-gmr+i"
METRICS = {"fit": "ref_penalty_path_fraction", "policy": "rollout_penalty_path_fraction"}
#: Reported beside the closed loop's score: the share of episodes that reach the end
COMPLETED = "rollout_completed"
COMMAND = "python -m lopal_envs.experiments.imperfection.effects --out DIR"
EFFECTS_COLUMNS = ["parameter", "scope", "method", "metric", "value", "is_default",
                   "is_paper", "families", "pairs", "mean", "default_mean", "difference",
                   "changed_pairs", "max_change", "r", "p_value", "completed",
                   "default_completed", "lofo_picks",
                   "lofo_default_picks", "lofo_families", "lofo_pick_score", "note",
                   "toolkit_version", "demo_sets", "command"]
#: A change of a pair's score beyond rounding (``changed_pairs``; smaller ones are ties
#: to the Wilcoxon test): ``em="sklearn"`` differs from the batched EM by about 1e-12
CHANGE_TOL = 1e-9
_FROM_PARAMETERS = object()


@dataclass(frozen=True)
class Candidates:
    """The values of one parameter measured on one scope, one at a time.

    Parameters
    ----------
    parameter : str
        A key of :data:`lopal.presets.PARAMETERS`.
    values : tuple
        The alternatives to the default; empty: not measured (``note`` says why).
    scope : {"all", "car", "pipe"}
        The families (:data:`SCOPES`) the values are run and scored on.
    note : str
        Where the parameter acts on these data, or why it cannot.
    method : str
        The method scored.
    default : object
        The value the benchmark's defaults run with, where it is not PARAMETERS' (the
        car advertises its own DS gain).
    """

    parameter: str
    values: tuple = ()
    scope: str = "all"
    note: str = ""
    method: str = TARGET
    default: object = _FROM_PARAMETERS

    @property
    def kind(self) -> str:
        """``"fit"`` or ``"policy"`` (PARAMETERS' "applies to")."""
        return PARAMETERS[self.parameter][0]

    @property
    def default_value(self):
        return PARAMETERS[self.parameter][1] if self.default is _FROM_PARAMETERS \
            else self.default

    @property
    def paper_value(self):
        return PARAMETERS[self.parameter][2]

    def variants(self) -> tuple:
        """One :class:`~.study.Variant` per alternative."""
        if self.kind == "fit":
            return tuple(Variant({self.parameter: v}, (self.method,)) for v in self.values)
        return tuple(Variant({}, (self.method,), {self.parameter: v}) for v in self.values)


#: Every parameter's candidates, in PARAMETERS' order (a test holds them to it).
CANDIDATES = (
    Candidates("n_samples", ("median",), note="'median': the demos' median length (over 1,000 here), not 200"),
    Candidates("n_components", (95, 12, 30, "bic"),
               note="95 (paper) is 'auto' on the car, 40 on the pipe"),
    Candidates("q", (1, 10)),
    Candidates("performance_source", (),
               note="N/A: the families' demos are generated geometrically with binary "
                    "penalties and carry no quality (generate() records none)"),
    Candidates("normalize", ("range", "auto", "all-but-l", "none"),
               note="'auto' is 'range' on the car, 'all' on the pipe"),
    Candidates("reg_covar", (1e-3, 1e-6)),
    Candidates("prune_threshold", (0.5, 1.0), method="p-gmr",
               note="P-GMR only; alignment interpolates the binary penalties (values "
                    "in (0, 1) at a stretch's ends: 0.5 keeps those), 1 prunes none (GMR)"),
    Candidates("rotation_length", (0.05, 0.2), scope="pipe",
               note="the car's poses have no orientation: it cannot act there"),
    Candidates("dt", (0.02,), scope="car",
               note="None reads each demo's own dt (car 0.02 s, pipe 0.01 s): the same "
                    "dt checks it; another misstates the data"),
    Candidates("dt", (0.01,), scope="pipe"),
    Candidates("random_state", (1, 2), note="its spread is the seed's noise"),
    Candidates("n_init", (3,)),
    Candidates("em", ("sklearn",), note="the same algorithm: must be equal"),
    Candidates("eq3", ("paper", "clip")),
    Candidates("performance_bandwidth", (0.05, 0.1, 0.3),
               note="acts with eq3='widen' only; 'auto' is 0.1 on the car, 0.3 on the "
                    "pipe (0.3 everywhere before 0.4.0)"),
    Candidates("l_th", (0.7, 0.95), note="0.7: Table I and the default before 0.4.0"),
    Candidates("lowpass", ("single-pass", "none")),
    Candidates("cutoff_hz", (1.0, 4.0)),
    Candidates("lowpass_rate", (50.0, 100.0),
               note="the reference's rate is 27-39 Hz (car), 68-87 Hz (pipe); the demos' "
                    "50 and 100 Hz"),
    Candidates("search_window", (None,)),
    Candidates("k_ds_translation", (5.0, 20.0, 47.0), scope="car", default=10.0,
               note="the car advertises 10 /s (its default here); 47 is Table I's"),
    Candidates("k_ds_translation", (23.5, 94.0), scope="pipe"),
    Candidates("k_ds_rotation", (13.5, 54.0), scope="pipe",
               note="the car's poses have no orientation: it cannot act there"),
    Candidates("delta", (20, 90)),
    Candidates("s_min", (0.2, 0.7)),
)


def studies() -> dict:
    """``{(kind, scope): ImperfectionStudy}``: the defaults and every candidate's variants
    of one kind (fit: references only; policy: closed loop) on one scope's families."""
    grouped = defaultdict(list)
    for c in CANDIDATES:
        grouped[c.kind, c.scope].extend(c.variants())
    methods = {"fit": tuple(sorted({c.method for c in CANDIDATES if c.kind == "fit"})),
               "policy": (TARGET,)}
    out = {}
    for (kind, scope), variants in grouped.items():
        out[kind, scope] = ImperfectionStudy(
            families=SCOPES[scope], n_demos=SEARCH_N_DEMOS,
            variants=(Variant({}, methods[kind]), *variants), rollout=kind == "policy")
    return out


def _config(row) -> tuple:
    """``(parameter, JSON of its value)`` of a row's one changed parameter; ``(None,
    None)`` for the defaults."""
    params = json.loads(row["params"])
    changed = {**params["fit"], **params["policy"]}
    if not changed:
        return None, None
    (name, value), = changed.items()
    return name, json.dumps(value)


def scores_of(rows) -> dict:
    """``{(method, metric): {config: {family: {(session, n): value}}}}`` over both
    metrics and :data:`COMPLETED` (1.0 or 0.0, closed-loop rows only); configs as
    :func:`_config` (finite values only)."""
    out = defaultdict(lambda: defaultdict(lambda: defaultdict(dict)))
    for row in rows:
        for metric in (*METRICS.values(), COMPLETED):
            cell = row.get(metric, "")
            if metric == COMPLETED and row[METRICS["policy"]] in ("", "nan"):
                cell = ""  # no rollout: its completion is not 0
            value = float(cell) if cell not in ("", "nan") else math.nan
            if math.isfinite(value):
                out[row["method"], metric][_config(row)][family_of(row)][
                    int(row["session"]), int(row["n_demos"])] = value
    return out


def _label(value) -> str:
    """A value as the table shows it: strings bare, None as None."""
    return "None" if value is None else value if isinstance(value, str) else repr(value)


def candidate_rows(c: Candidates, scores: dict) -> list[dict]:
    """The default's and every alternative's row of one :class:`Candidates` (one row
    saying why, for one not measured)."""
    base = {"parameter": c.parameter, "scope": c.scope, "method": c.method,
            "metric": METRICS[c.kind], "note": c.note}
    default_row = {**base, "value": _label(c.default_value), "is_default": True,
                   "is_paper": c.default_value == c.paper_value}
    if not c.values:
        return [default_row]
    families = SCOPES[c.scope]
    table = scores[c.method, METRICS[c.kind]]
    configs = [(None, None), *((c.parameter, json.dumps(v)) for v in c.values)]
    means = {f: {k: float(np.mean(list(table[k][f].values()))) for k in configs}
             for f in families}
    choices = {held: pick for held, (pick, _) in lofo_choices(means, configs).items()
               if held in families}
    lofo = {"lofo_families": len(families),
            "lofo_default_picks": sum(pick == configs[0] for pick in choices.values()),
            "lofo_pick_score": float(np.mean([means[f][choices[f]] for f in families]))}
    default_mean = float(np.mean([means[f][configs[0]] for f in families]))
    completed = scores.get((c.method, COMPLETED), {})

    def completion(config):  # mean over the families, each weighing the same
        per_family = [list(completed.get(config, {}).get(f, {}).values()) for f in families]
        return (float(np.mean([np.mean(v) for v in per_family]))
                if c.kind == "policy" and all(per_family) else "")

    out = []
    for value, config in zip((c.default_value, *c.values), configs, strict=True):
        pairs = [(f, p) for f in families for p in sorted(table[config][f])
                 if p in table[configs[0]][f]]
        x = np.array([table[config][f][p] for f, p in pairs])
        y = np.array([table[configs[0]][f][p] for f, p in pairs])
        changed = np.abs(x - y) > CHANGE_TOL
        test = paired_test(np.where(changed, x, y), y, n_resamples=999)  # rounding: ties
        mean = float(np.mean([means[f][config] for f in families]))
        row = default_row if config == configs[0] else {
            **base, "value": _label(value), "is_default": False,
            "is_paper": value == c.paper_value}
        out.append({**row, "families": len(families), "pairs": len(pairs), "mean": mean,
                    "default_mean": default_mean, "difference": mean - default_mean,
                    "changed_pairs": int(np.count_nonzero(changed)),
                    "max_change": float(np.max(np.abs(x - y))), "r": test["r"],
                    "p_value": test["p_value"], "completed": completion(config),
                    "default_completed": completion(configs[0]),
                    "lofo_picks": sum(pick == config for pick in choices.values()), **lofo})
    return out


def effects_table(rows) -> list[dict]:
    """:data:`EFFECTS_COLUMNS` (but the provenance) of every candidate, in
    :data:`CANDIDATES`' order."""
    scores = scores_of(rows)
    return [r for c in CANDIDATES for r in candidate_rows(c, scores)]


def demo_sets_digest(study_list) -> str:
    """16 hex digits of SHA-256 over every (family, session, demo-set hash) the studies
    fit (the same sets whatever the scope)."""
    sets = sorted({(f, s, study.protocol(f, s, Variant()).demo_set)
                   for study in study_list for f, s in study._sets})
    return hashlib.sha256(repr(sets).encode()).hexdigest()[:16]


#: The leaderboard of each kind: the scopes' studies share it, so the defaults' rows
#: are computed once
BOARDS = {"fit": "references_leaderboard.csv", "policy": "closed_leaderboard.csv"}


def main(argv=None) -> int:
    """Run every candidate (resumable by key) and write ``effects.csv``."""
    import os
    import time

    from lopal_envs._parser import (
        OneLineParser,
        check_output_folder,
        folder_path,
        positive_int,
    )
    from lopal_envs.experiments import leaderboard
    from lopal_envs.experiments.runner import run_study, study_rows

    parser = OneLineParser(prog="python -m lopal_envs.experiments.imperfection.effects",
                           description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=folder_path, required=True,
                        help="folder of the leaderboards and effects.csv")
    parser.add_argument("--jobs", type=positive_int, default=len(os.sched_getaffinity(0)),
                        help="worker processes (default: the cores)")
    args = parser.parse_args(argv)
    check_output_folder(parser, args.out, files=["effects.csv", *BOARDS.values()])
    plan = studies()
    args.out.mkdir(parents=True, exist_ok=True)
    start, cpu = time.perf_counter(), os.times()
    failures, rows = [], []
    for (kind, _), study in plan.items():
        board = args.out / BOARDS[kind]
        failures += run_study(study, board, jobs=args.jobs)
        rows += study_rows(study, board)
    meta = {"toolkit_version": ";".join(sorted({r["lopal_version"] for r in rows})),
            "demo_sets": demo_sets_digest(plan.values()), "command": COMMAND}
    path = leaderboard.write_csv(args.out / "effects.csv",
                                 [{**r, **meta} for r in effects_table(rows)],
                                 EFFECTS_COLUMNS)
    now = os.times()
    used = (now.user + now.system + now.children_user + now.children_system
            - cpu.user - cpu.system - cpu.children_user - cpu.children_system)
    print(f"wrote {path}: {sum(len(s.plan()) for s in plan.values())} units, "
          f"{time.perf_counter() - start:.0f} s wall, {used:.0f} s CPU")
    for failure in failures:
        print(f"failed: {failure}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
