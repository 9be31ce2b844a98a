"""Ablation study of the paper-fidelity options (issue 12): which variant drives best, where.

Runs the paper's incremental car protocol (Sec. IV: sessions, each adding the demos one
by one in a random order) for each variant of the method's options, on the default
track (7) and on held-out tracks no default was tuned on (procedurally generated with
fixed seeds and other road widths, :data:`HELD_OUT`), with demo sets recorded on each
held-out track by the scripted human-like driver (the shipped set's 15 (driver, seed)
pairs, :data:`lopal_envs.car.demonstrator.DEFAULT_DEMOS`; cached under ``--cache``,
deterministic from the seeds).

Each (variant, track) is one run of the toolkit's protocol (``run_protocol``, the runner
``lopal-evaluate`` uses): every unit fits, scores the reference open loop
(``ref_penalty_path_fraction``) and drives one closed-loop lap
(``rollout_penalty_path_fraction``: penalised distance / driven distance) with the env's
DS gains, into one leaderboard ``OUT/leaderboard.csv``. A method's row is keyed by the
parameters it uses (:data:`IGNORED`), so a killed run resumes and a variant equal to
another for a method is computed once. ``OUT/summary.md`` compares the variants;
``--ship`` writes the ``default`` variant's held-out figures into
``docs/results/heldout.csv``, the file docs/fidelity_effects.md's table is generated from
(``python scripts/make_tables.py``).

    nice -n 10 python scripts/ablation_study.py --out runs/ablation --sessions 10 \\
        --max-demos 5 --jobs 2 [--variants start start+eq3-clip ...] [--tracks heldout]
    python scripts/ablation_study.py --out runs/heldout --variants default --ship
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections import defaultdict
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import lopal  # noqa: E402
import lopal_envs  # noqa: E402
from lopal.atomic import atomic_write  # noqa: E402
from lopal.presets import POLICY_PARAMETERS, resolve_preset  # noqa: E402
from lopal_envs._parser import positive_int
from lopal_envs.car.demonstrator import DEFAULT_DEMOS, record_demo  # noqa: E402
from lopal_envs.car.env import CarTrackEnv  # noqa: E402
from lopal_envs.experiments.leaderboard import read_rows, write_csv  # noqa: E402
from lopal_envs.experiments.lfd import EvaluationConfig, run_protocol  # noqa: E402
from lopal_envs.experiments.provenance import (  # noqa: E402
    RESULT_COLUMNS,
    rerun_provenance,
    shipped_command,
)
from lopal_envs.experiments.statistics import paired_test  # noqa: E402

ENV_ID = "lopal/CarTrack-v0"
DEFAULT_TRACK = (7, 10.0)
#: (seed, road width in m) of the held-out tracks: none of the defaults was tuned on them.
HELD_OUT = ((101, 8.0), (102, 9.0), (103, 11.0), (104, 12.0), (105, 8.5), (106, 9.5))
ALL = ("gmr", "p-gmr", "lp-gmr", "lp-gmr+i")
LP = ("lp-gmr", "lp-gmr+i")
#: The project defaults before this study: stage 1 varies one factor at a time from them.
#: (K 40 is what n_components="auto" gave the car then: clip(200 // 5, 4, 40).)
STUDY_START = {"n_samples": "auto", "n_components": 40, "q": 3, "eq3": "widen",
               "performance_bandwidth": 0.3, "lowpass": "zero-phase", "cutoff_hz": 2.0,
               "search_window": "auto"}
#: name: (parameters, the methods they change)
FACTORS = {
    "eq3-paper": ({"eq3": "paper"}, LP),
    "eq3-clip": ({"eq3": "clip"}, LP),
    "eq3-widen": ({"eq3": "widen"}, LP),
    "widen-0.15": ({"eq3": "widen", "performance_bandwidth": 0.15}, LP),
    "widen-0.3": ({"eq3": "widen", "performance_bandwidth": 0.3}, LP),
    "widen-0.5": ({"eq3": "widen", "performance_bandwidth": 0.5}, LP),
    "q-10": ({"q": 10}, LP),
    "q-25": ({"q": 25}, LP),
    "lowpass-single-pass": ({"lowpass": "single-pass"}, ("lp-gmr+i",)),
    "lowpass-zero-phase": ({"lowpass": "zero-phase"}, ("lp-gmr+i",)),
    "lowpass-none": ({"lowpass": "none"}, ("lp-gmr+i",)),
    "cutoff-0.5": ({"cutoff_hz": 0.5}, ("lp-gmr+i",)),
    "cutoff-1": ({"cutoff_hz": 1.0}, ("lp-gmr+i",)),
    "cutoff-2": ({"cutoff_hz": 2.0}, ("lp-gmr+i",)),
    "single-pass-1hz": ({"lowpass": "single-pass", "cutoff_hz": 1.0}, ("lp-gmr+i",)),
    "zero-phase-1hz": ({"lowpass": "zero-phase", "cutoff_hz": 1.0}, ("lp-gmr+i",)),
    "K95": ({"n_components": 95}, ALL),
    "n-median": ({"n_samples": "median"}, ALL),
    "search-global": ({"search_window": None}, ALL),
    "search-window": ({"search_window": "auto"}, ALL),
    "normalize-range": ({"normalize": "range"}, ALL),
    # the two reference winners of the parameter study together (scripts/candidate_check.py)
    "candidate": ({"performance_bandwidth": 0.1, "l_th": 0.9}, ("lp-gmr+i",)),
    # 0.4.0's leave-one-family-out pick on the imperfection benchmark (docs/imperfection.md)
    "K30-range": ({"n_components": 30, "normalize": "range"}, ("lp-gmr+i",)),
    # the parameter study's one closed-loop winner (docs/fidelity_benchmark.md); eq. 6
    # scales the speed by l_ref, which only the LP methods' references carry
    "s-min-0.2": ({"s_min": 0.2}, LP),
}
#: name: (base, explicit parameters, methods it changes). Bases: "start" (STUDY_START),
#: "default" (the project defaults, preset=None) and "paper" (the paper preset).
VARIANTS = {
    "start": ("start", {}, ALL),
    **{f"start+{name}": ("start", params, methods)
       for name, (params, methods) in FACTORS.items()},
    "default": ("default", {}, ALL),
    **{f"default+{name}": ("default", params, methods)
       for name, (params, methods) in FACTORS.items()},
    "paper": ("paper", {}, ALL),
}



#: Parameters a method does not use: variants that differ only there share its results.
IGNORED = {
    "gmr": {"q", "eq3", "performance_bandwidth", "l_th", "lowpass", "cutoff_hz",
            "lowpass_rate", "prune_threshold"},
    "p-gmr": {"q", "eq3", "performance_bandwidth", "l_th", "lowpass", "cutoff_hz",
              "lowpass_rate"},
    "lp-gmr": {"l_th", "lowpass", "cutoff_hz", "lowpass_rate", "prune_threshold"},
    "lp-gmr+i": {"prune_threshold"},
}


def method_params(variant: str, method: str) -> dict:
    """The parameters of ``variant`` that ``method`` uses."""
    return {k: v for k, v in resolved_params(variant).items() if k not in IGNORED[method]}


def resolved_params(variant: str) -> dict:
    """Every fit and policy parameter of a variant (JSON-friendly)."""
    base, explicit, _ = VARIANTS[variant]
    if base == "start":
        fit_params, policy_params = resolve_preset(None, {**STUDY_START, **explicit})
    else:
        fit_params, policy_params = resolve_preset(base, explicit)
    return {**fit_params, **policy_params}


def track_demos(seed: int, width: float, cache: Path) -> list:
    """The demo set of a track: the shipped one for the default track, else recorded."""
    if (seed, width) == DEFAULT_TRACK:
        return lopal_envs.default_demos(ENV_ID)
    folder = cache / f"track{seed}_w{width:g}"
    if len(list(folder.glob("demo_*.npz"))) == len(DEFAULT_DEMOS):
        return lopal.load_demos(folder)
    env = gym.make(ENV_ID, track=seed, track_width=width)
    demos = [record_demo(env, name, driver_seed) for name, driver_seed in DEFAULT_DEMOS]
    env.close()
    folder.mkdir(parents=True, exist_ok=True)
    lopal.save_demos(demos, folder)
    return lopal.load_demos(folder)


def describe_demos(label: str, demos) -> str:
    fractions = [d.penalties.mean() for d in demos]
    return (f"{label}: {len(demos)} demos, penalised fraction mean {np.mean(fractions):.3f} "
            f"min {np.min(fractions):.3f} max {np.max(fractions):.3f}, "
            f"{sum(d.penalties.sum() > 0 for d in demos)} imperfect, "
            f"{sum(d.terminated for d in demos)} complete laps")


# ------------------------------------------------------------------ the runs
#: the env's own DS gains win over a preset's (Table I's are an arm's), as in lopal-evaluate
ENV_DS_DEFAULTS = frozenset(CarTrackEnv.ds_policy_defaults)


def variant_config(variant: str, track: tuple, sessions: int, max_demos: int,
                   seed: int, methods: tuple | None = None) -> EvaluationConfig:
    """The protocol run of one variant on one track (``track``: (seed, road width)):
    of the methods it changes, or of ``methods`` (those it leaves alone share the
    rows of the variant's base: their parameters are the same)."""
    methods = VARIANTS[variant][2] if methods is None else methods
    fit_params, policy_params = {}, {}
    for method in methods:
        params = method_params(variant, method)
        fit_params[method] = {k: v for k, v in params.items() if k not in POLICY_PARAMETERS}
        policy_params[method] = {k: v for k, v in params.items()
                                 if k in POLICY_PARAMETERS and k not in ENV_DS_DEFAULTS}
    return EvaluationConfig(
        env_id=ENV_ID, env_kwargs={"track": track[0], "track_width": track[1]},
        methods=methods, sessions=sessions, max_demos=max_demos, seed=seed,
        method_params=fit_params, policy_params=policy_params,
        demos_label=f"ablation-track{track[0]}-w{track[1]:g}")


# ------------------------------------------------------------------ summary
def _mean(values) -> float:
    return float(np.mean(values)) if len(values) else math.nan


def split_of(track: tuple) -> str:
    """``"default"`` for the default track, ``"held-out"`` for the others."""
    return "default" if track == DEFAULT_TRACK else "held-out"


def collect(out: Path, variants, tracks, sessions: int, max_demos: int, seed: int):
    """The leaderboard's units by ``(variant, split, method, n)``: lists of ``((track,
    session), ref, closed, lap completed)``; and each track's demo-set hash."""
    board = read_rows(out / "leaderboard.csv")
    by_key = {(r["env_kwargs"], r["params"], r["method"], r["n_demos"], r["session"],
               r["seed"]): r for r in board}
    table, demo_sets = defaultdict(list), {}
    for variant in variants:
        for track in tracks:
            config = variant_config(variant, track, sessions, max_demos, seed, methods=ALL)
            for method in ALL:
                for n in range(1, max_demos + 1):
                    for session in range(sessions):
                        key = config.key(method, n, session, demo_set="")
                        row = by_key.get((key["env_kwargs"], key["params"], method, str(n),
                                          str(session), str(seed)))
                        if row is None:
                            continue
                        demo_sets[track[0]] = row["demo_set"]
                        table[(variant, split_of(track), method, n)].append((
                            (track, session), float(row["ref_penalty_path_fraction"]),
                            float(row["rollout_penalty_path_fraction"]),
                            row["rollout_completed"] in ("1", "True", "true")))
    return table, demo_sets


def paired_closed(a_units, b_units) -> dict | None:
    """The closed loop of two lists of units (:func:`collect`'s), paired by (track,
    session): ``diff`` (mean of a minus mean of b), ``p_value`` (Wilcoxon) and ``pairs``;
    None without a pair."""
    a, b = ({k: c for k, _, c, _ in units} for units in (a_units, b_units))
    keys = sorted(set(a) & set(b))
    if not keys:
        return None
    x, y = np.array([a[k] for k in keys]), np.array([b[k] for k in keys])
    return {"diff": float(x.mean() - y.mean()),
            "p_value": paired_test(x, y, n_resamples=999)["p_value"], "pairs": len(keys)}


def against_best_other(table, variant: str, split: str, n: int) -> dict | None:
    """LP-GMR+I's closed loop against the other method with the lowest mean
    (:func:`paired_closed`, with ``best``); None without both."""
    others = {m: table[(variant, split, m, n)] for m in ALL[:-1]
              if table.get((variant, split, m, n))}
    ours = table.get((variant, split, "lp-gmr+i", n))
    if not ours or not others:
        return None
    best = min(others, key=lambda m: _mean([c for _, _, c, _ in others[m]]))
    return {"best": best, **paired_closed(ours, others[best])}


def summarize(out: Path, variants, tracks, sessions: int, max_demos: int,
              seed: int) -> str:
    table, _ = collect(out, variants, tracks, sessions, max_demos, seed)
    lines = [f"sessions {sessions} per track, n_demos 1..{max_demos}, seed {seed}; held-out "
             f"tracks {', '.join(f'{t} ({w:g} m)' for t, w in tracks if (t, w) != DEFAULT_TRACK)}",
             ""]
    for split in ("default", "held-out"):
        lines += [f"## {split} track(s)", "",
                  "| variant | n | " + " | ".join(f"{m} ref / closed" for m in ALL)
                  + " | lp-gmr+i closed minus best other (Wilcoxon p) | completed |",
                  "|---|---|" + "---|" * (len(ALL) + 2)]
        for variant in variants:
            for n in range(1, max_demos + 1):
                cells = []
                for method in ALL:
                    rows = table.get((variant, split, method, n), [])
                    cells.append(f"{_mean([x[1] for x in rows]):.4f} / "
                                 f"{_mean([x[2] for x in rows]):.4f}" if rows else "-")
                versus = against_best_other(table, variant, split, n)
                comparison = "-" if versus is None else (
                    f"{versus['diff']:+.4f} vs {versus['best']} "
                    f"(p {versus['p_value']:.3f}, {versus['pairs']} pairs)")
                rows = table.get((variant, split, "lp-gmr+i", n), [])
                done = f"{_mean([x[3] for x in rows]):.2f}" if rows else "-"
                if any(table.get((variant, split, m, n)) for m in ALL):
                    lines.append(f"| {variant} | {n} | " + " | ".join(cells)
                                 + f" | {comparison} | {done} |")
        lines.append("")
    return "\n".join(lines)


# ------------------------------------------------------------------ the shipped file
SHIPPED = Path(__file__).resolve().parents[1] / "docs" / "results" / "heldout.csv"
SHIPPED_COLUMNS = ("n_demos", "method", "pairs", "tracks", "ref", "closed", "completed",
                   "best_other", "closed_minus_best_other", "p_value",
                   "closed_minus_default", "p_value_vs_default", "completed_default",
                   "sessions", "date",
                   *RESULT_COLUMNS)


def track_range(numbers) -> str:
    """``101-106`` for consecutive track numbers, else ``101, 103``."""
    numbers = sorted(numbers)
    if len(numbers) > 2 and numbers == list(range(numbers[0], numbers[-1] + 1)):
        return f"{numbers[0]}-{numbers[-1]}"
    return ", ".join(map(str, numbers))


def ship(out: Path, tracks, sessions: int, max_demos: int, seed: int, command: str,
         path: Path = SHIPPED, variant: str = "default") -> int:
    """A variant's (default: the defaults') held-out means per method and training-set
    size, and LP-GMR+I's closed loop against the best other method, as the shipped result
    file a docs' held-out table is made from; returns its rows. For another variant, each
    method it changes is also paired with that method at the defaults (when the run holds
    the ``default`` variant): ``closed_minus_default``, ``p_value_vs_default``, and the
    share of laps it completes at the defaults, ``completed_default`` (a slower policy
    can lower the penalised fraction by not finishing its laps)."""
    held_out = [t for t in tracks if split_of(t) == "held-out"]
    variants = list(dict.fromkeys([variant, "default"]))
    table, demo_sets = collect(out, variants, held_out, sessions, max_demos, seed)
    meta = rerun_provenance(" ".join(f"{t[0]}:{demo_sets[t[0]]}" for t in held_out
                                     if t[0] in demo_sets), command)
    changed = VARIANTS[variant][2] if variant != "default" else ()
    rows = []
    for n in range(1, max_demos + 1):
        versus = against_best_other(table, variant, "held-out", n)
        for method in ALL:
            units = table.get((variant, "held-out", method, n), [])
            if not units:
                continue
            ours = method == "lp-gmr+i" and versus is not None
            at_default = table.get(("default", "held-out", method, n), [])
            default = paired_closed(units, at_default) if method in changed else None
            rows.append({
                "n_demos": n, "method": method, "pairs": len(units),
                "tracks": track_range({k[0][0] for k, *_ in units}),
                "ref": _mean([u[1] for u in units]), "closed": _mean([u[2] for u in units]),
                "completed": _mean([u[3] for u in units]),
                "best_other": versus["best"] if ours else "",
                "closed_minus_best_other": versus["diff"] if ours else "",
                "p_value": versus["p_value"] if ours else "",
                "closed_minus_default": default["diff"] if default else "",
                "p_value_vs_default": default["p_value"] if default else "",
                "completed_default": _mean([u[3] for u in at_default]) if default else "",
                "sessions": sessions, **meta})
    write_csv(path, rows, SHIPPED_COLUMNS)
    return len(rows)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="results folder")
    parser.add_argument("--cache", type=Path, default=None,
                        help="held-out demo sets (default: OUT/demos)")
    parser.add_argument("--sessions", type=positive_int, default=10)
    parser.add_argument("--max-demos", type=positive_int, default=5)
    parser.add_argument("--jobs", type=positive_int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS),
                        choices=list(VARIANTS))
    parser.add_argument("--tracks", choices=("all", "default", "heldout"), default="all")
    parser.add_argument("--summary-only", action="store_true",
                        help="only rewrite OUT/summary.md from the results so far")
    parser.add_argument("--ship", action="store_true",
                        help="also write the default variant's held-out means into "
                             "docs/results/heldout.csv (python scripts/make_tables.py "
                             "then regenerates the docs' table)")
    parser.add_argument("--ship-variant", choices=list(VARIANTS), metavar="VARIANT",
                        help="with --ship-to: write this variant's held-out means instead")
    parser.add_argument("--ship-to", type=Path, metavar="PATH",
                        help="write the shipped means into PATH instead (implies --ship)")
    args = parser.parse_args(argv)
    args.ship = args.ship or args.ship_to is not None
    ship_variant = args.ship_variant or "default"
    if args.sessions < 1 or args.max_demos < 1 or args.jobs < 1:
        parser.error("--sessions, --max-demos and --jobs must be >= 1")
    if args.ship and (ship_variant not in args.variants or args.tracks == "default"):
        parser.error(f"--ship needs the {ship_variant!r} variant and the held-out tracks")
    if args.ship_variant and args.ship_to is None:
        parser.error("--ship-variant needs --ship-to (docs/results/heldout.csv holds the "
                     "defaults)")
    cache = args.cache or args.out / "demos"
    tracks = {"all": (DEFAULT_TRACK, *HELD_OUT), "default": (DEFAULT_TRACK,),
              "heldout": HELD_OUT}[args.tracks]
    args.out.mkdir(parents=True, exist_ok=True)
    if not args.summary_only:
        for seed, width in tracks:
            print(describe_demos(f"track {seed} (width {width:g} m)",
                                 track_demos(seed, width, cache)), flush=True)
        run(args, tracks, cache)
    summary = summarize(args.out, args.variants, tracks, args.sessions, args.max_demos,
                        args.seed)
    with atomic_write(args.out / "summary.md", "w") as fh:
        fh.write(summary + "\n")
    print(summary)
    if args.ship:
        command = shipped_command("python scripts/ablation_study.py",
                                  sys.argv[1:] if argv is None else argv,
                                  leave_out=("--ship", "--summary-only"),
                                  leave_out_with_value=("--ship-to", "--ship-variant"))
        path = args.ship_to or SHIPPED
        n = ship(args.out, tracks, args.sessions, args.max_demos, args.seed, command, path,
                 ship_variant)
        print(f"wrote {n} rows to {path}")
    return 0


def run(args, tracks, cache: Path) -> None:
    timings = []
    for variant in args.variants:
        for track in tracks:
            demos = track_demos(*track, cache)
            config = variant_config(variant, track, args.sessions, args.max_demos, args.seed)
            start = time.perf_counter()
            failures = run_protocol(config, demos, args.out / "leaderboard.csv",
                                    jobs=args.jobs, progress=False)
            for failure in failures:
                print(f"warning: {variant} track {track[0]}: {failure}", file=sys.stderr)
            seconds = time.perf_counter() - start
            timings.append({"variant": variant, "track": track[0], "track_width": track[1],
                            "sessions": args.sessions, "max_demos": args.max_demos,
                            "methods": " ".join(config.methods), "jobs": args.jobs,
                            "seconds": round(seconds, 1)})
            print(f"{variant:24s} track {track[0]:3d}: {seconds:6.1f} s", flush=True)
    write_csv(args.out / "timings.csv", timings, list(timings[0]) if timings else [])


if __name__ == "__main__":
    sys.exit(main())
