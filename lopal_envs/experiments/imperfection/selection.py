"""Leave-one-family-out choice of the defaults (K, eq. 3's option, the normalisation).

The grid (:func:`grid_variants`) is fitted beside each other on every family's
sessions with the references only (:class:`ImperfectionStudy` with ``rollout=False``);
:func:`leave_one_family_out` then picks, for every family, the configuration with the
lowest LP-GMR+I reference penalty on the *other* families (each family weighs the same;
:func:`lofo_choices`, over any candidates) and scores it on the held-out one against the
best other method of that configuration. A family therefore never scores a default it
chose. ``python -m
lopal_envs.experiments.imperfection.selection --out DIR`` runs the grid and writes
``DIR/lofo.csv`` and ``DIR/grid.csv``.
"""

from __future__ import annotations

import itertools
import json
import math
import sys
from collections import defaultdict

import numpy as np

from lopal_envs.experiments.imperfection.report import family_of
from lopal_envs.experiments.imperfection.study import Variant
from lopal_envs.experiments.statistics import paired_test

__all__ = ["GRID", "LOFO_COLUMNS", "NOTHING_HELD_OUT", "config_of", "grid_scores",
           "grid_variants", "leave_one_family_out", "lofo_choices", "main"]

#: The searched values, together (not one at a time).
GRID = {"n_components": ("auto", 12, 30),
        "eq3": ("paper", "clip", "widen"),
        "normalize": ("all", "all-but-l", "none", "range")}
SEARCH_N_DEMOS = (1, 2, 3)
#: The held-out label of the choice made on every family
NOTHING_HELD_OUT = "(none)"
TARGET = "lp-gmr+i"
COMMAND = "python -m lopal_envs.experiments.imperfection.selection --out DIR"
LOFO_COLUMNS = ["held_out", "n_components", "eq3", "normalize", "others_score",
                "held_out_lp_gmr_i", "best_other", "best_other_value", "r", "p_value",
                "verdict", "default_lp_gmr_i", "toolkit_version", "command"]
GRID_COLUMNS = ["family", "n_components", "eq3", "normalize", "lp_gmr_i", "lp_gmr",
                "toolkit_version", "command"]


def grid_variants() -> tuple:
    """Every configuration for LP-GMR and LP-GMR+I; GMR and P-GMR for every (K,
    normalisation) they see (eq. 3 and l's scaling do not touch them)."""
    out = []
    for k, eq3, norm in itertools.product(*GRID.values()):
        out.append(Variant({"n_components": k, "eq3": eq3, "normalize": norm},
                           ("lp-gmr", "lp-gmr+i")))
    for k, norm in itertools.product(GRID["n_components"], GRID["normalize"]):
        if norm != "all-but-l":
            out.append(Variant({"n_components": k, "normalize": norm}, ("gmr", "p-gmr")))
    return tuple(out)


def config_of(row) -> dict:
    """The fit parameters of a grid row (its ``params`` key column)."""
    return json.loads(row["params"])["fit"]


def _other_key(config: dict) -> tuple:
    """The GMR / P-GMR configuration that goes with an LP configuration."""
    norm = "all" if config["normalize"] == "all-but-l" else config["normalize"]
    return config["n_components"], norm


def grid_scores(rows, metric: str = "ref_penalty_path_fraction") -> dict:
    """``{family: {config key: {method: {(session, n): value}}}}``; config keys are
    ``(K, eq3, normalize)`` for LP-GMR(+I), ``(K, normalize)`` for GMR and P-GMR."""
    out = defaultdict(lambda: defaultdict(lambda: defaultdict(dict)))
    for row in rows:
        c = config_of(row)
        key = ((c["n_components"], c["eq3"], c["normalize"]) if "eq3" in c
               else (c["n_components"], c["normalize"]))
        out[family_of(row)][key][row["method"]][int(row["session"]), int(row["n_demos"])] = \
            float(row[metric])
    return out


def _mean(values: dict) -> float:
    return float(np.mean(list(values.values()))) if values else math.nan


def lofo_choices(scores: dict, candidates) -> dict:
    """Leave one family out: the candidate of lowest mean score on the other families.

    Parameters
    ----------
    scores : dict
        ``{family: {candidate: score}}`` (lower is better; e.g. a method's mean over the
        family's sessions); every family scores every candidate.
    candidates : sequence
        The candidates, hashable; the earlier wins a tie (put the default first).

    Returns
    -------
    dict
        ``{held_out: (candidate, others_score)}`` for every family held out, and for
        :data:`NOTHING_HELD_OUT` (the choice on every family); ``others_score`` is the
        candidate's mean over the families it was chosen on (each weighs the same).
    """
    families = sorted(scores)
    out = {}
    for held in [*families, NOTHING_HELD_OUT]:
        others = [f for f in families if f != held]
        mean = {c: float(np.mean([scores[f][c] for f in others])) for c in candidates}
        chosen = min(candidates, key=mean.get)
        out[held] = chosen, mean[chosen]
    return out


def leave_one_family_out(rows, default=("auto", "widen", "all")) -> list[dict]:
    """For every family: the configuration the others choose, and its score there.

    Returns
    -------
    list of dict
        :data:`LOFO_COLUMNS`; ``verdict`` as in :func:`.report.comparison` (over the
        held-out family's (session, n) pairs); ``default_lp_gmr_i``: the held-out
        family's LP-GMR+I at ``default`` (for comparison). The row ``held_out = "(none)"``
        is the choice on every family.
    """
    scores = grid_scores(rows)
    families = sorted(scores)
    configs = sorted({c for f in families for c in scores[f] if len(c) == 3},
                     key=lambda c: (c != default, str(c)))  # the default wins ties
    target = {f: {c: _mean(scores[f][c][TARGET]) for c in configs if c in scores[f]}
              for f in families}
    out = []
    for held, (chosen, others_score) in lofo_choices(target, configs).items():
        row = {"held_out": held, "n_components": chosen[0], "eq3": chosen[1],
               "normalize": chosen[2], "others_score": others_score}
        if held != NOTHING_HELD_OUT:
            mine = scores[held][chosen][TARGET]
            rivals = {"lp-gmr": scores[held][chosen]["lp-gmr"],
                      **scores[held][_other_key(dict(zip(GRID, chosen, strict=True)))]}
            best = min(rivals, key=lambda m: _mean(rivals[m]))
            pairs = sorted(set(mine) & set(rivals[best]))
            x = np.array([mine[p] for p in pairs])
            y = np.array([rivals[best][p] for p in pairs])
            test = paired_test(x, y, n_resamples=999)
            verdict = ("best" if x.mean() <= y.mean() + 1e-12 else
                       "tie" if not test["p_value"] < 0.05 else "worse")
            row.update(held_out_lp_gmr_i=float(x.mean()), best_other=best,
                       best_other_value=float(y.mean()), r=test["r"],
                       p_value=test["p_value"], verdict=verdict,
                       default_lp_gmr_i=target[held].get(default, math.nan))
        out.append(row)
    return out


def grid_table(rows) -> list[dict]:
    """LP-GMR+I's mean reference penalty per configuration and family."""
    scores = grid_scores(rows)
    out = []
    for family in sorted(scores):
        for config, methods in sorted(scores[family].items(), key=str):
            if len(config) == 3:
                out.append({"family": family, "n_components": config[0], "eq3": config[1],
                            "normalize": config[2], "lp_gmr_i": _mean(methods[TARGET]),
                            "lp_gmr": _mean(methods["lp-gmr"])})
    return out


def main(argv=None) -> int:
    """Run the grid (references only) and write ``lofo.csv`` and ``grid.csv``."""
    import argparse
    import os
    from pathlib import Path

    from lopal_envs.experiments import leaderboard
    from lopal_envs.experiments.imperfection.study import ImperfectionStudy
    from lopal_envs.experiments.runner import run_study, study_rows

    parser = argparse.ArgumentParser(prog="python -m lopal_envs.experiments.imperfection."
                                     "selection", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--jobs", type=int, default=len(os.sched_getaffinity(0)))
    args = parser.parse_args(argv)
    study = ImperfectionStudy(n_demos=SEARCH_N_DEMOS, variants=grid_variants(),
                              rollout=False)
    args.out.mkdir(parents=True, exist_ok=True)
    board = args.out / "grid_leaderboard.csv"
    failures = run_study(study, board, jobs=args.jobs)
    rows = study_rows(study, board)
    meta = {"toolkit_version": ";".join(sorted({r["lopal_version"] for r in rows})),
            "command": COMMAND}
    leaderboard.write_csv(args.out / "lofo.csv",
                          [{**r, **meta} for r in leave_one_family_out(rows)], LOFO_COLUMNS)
    leaderboard.write_csv(args.out / "grid.csv", [{**r, **meta} for r in grid_table(rows)],
                          GRID_COLUMNS)
    print(f"wrote {args.out / 'lofo.csv'}, {args.out / 'grid.csv'}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
