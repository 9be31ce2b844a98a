"""Ablation study of the paper-fidelity options (issue 12): which variant drives best, where.

Runs the paper's incremental car protocol (Sec. IV: sessions, each adding the demos one
by one in a random order) for each variant of the method's options, on the default
track (7) and on held-out tracks no default was tuned on (procedurally generated with
fixed seeds and other road widths, :data:`HELD_OUT`), with demo sets recorded on each
held-out track by the scripted human-like driver (the shipped set's 15 (driver, seed)
pairs, :data:`lopal_envs.car.demonstrator.DEFAULT_DEMOS`; cached under ``--cache``,
deterministic from the seeds).

Per variant and track, the reference is scored by ``run_protocol`` (open loop:
``ref_penalty_path_fraction``); the closed loop is run here, because the path-weighted
closed-loop fraction (penalised distance / driven distance, from the rollout's poses) is
not a column of today's evaluator: the same fit, the same session order and rollout
seed (``session_order``, ``rollout_seed``), the env's DS gains. Every variant is stored
by its fully resolved parameters, so results are resumed (a killed run continues) and a
variant equal to another is computed once.

    nice -n 10 python scripts/ablation_study.py --out runs/ablation --sessions 10 \\
        --max-demos 5 --jobs 2 [--variants start start+eq3-clip ...] [--tracks heldout]
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import sys
import time
import warnings
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

import lopal  # noqa: E402
import lopal_envs  # noqa: E402
from lopal.atomic import atomic_write  # noqa: E402
from lopal.presets import POLICY_PARAMETERS, resolve_preset  # noqa: E402
from lopal_envs.car.demonstrator import DEFAULT_DEMOS, record_demo  # noqa: E402
from lopal_envs.evaluation import leaderboard  # noqa: E402
from lopal_envs.evaluation.metrics import path_penalty_fraction, penalty_metrics  # noqa: E402
from lopal_envs.evaluation.protocol import (  # noqa: E402
    EvaluationConfig,
    rollout_seed,
    run_protocol,
    session_order,
)
from lopal_envs.evaluation.statistics import paired_test  # noqa: E402
from lopal_envs.rollout import rollout, twist_controller  # noqa: E402

ENV_ID = "lopal/CarTrack-v0"
DEFAULT_TRACK = (7, 10.0)
#: (seed, road width in m) of the held-out tracks: none of the defaults was tuned on them.
HELD_OUT = ((101, 8.0), (102, 9.0), (103, 11.0), (104, 12.0), (105, 8.5), (106, 9.5))
ALL = ("gmr", "p-gmr", "lp-gmr", "lp-gmr+i")
LP = ("lp-gmr", "lp-gmr+i")
#: The project defaults before this study: stage 1 varies one factor at a time from them.
STUDY_START = {"n_samples": "auto", "n_components": "auto", "q": 3, "eq3": "widen",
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
    "K95": ({"n_components": 95}, ALL),
    "n-median": ({"n_samples": "median"}, ALL),
    "search-global": ({"search_window": None}, ALL),
    "search-window": ({"search_window": "auto"}, ALL),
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
CLOSED_KEYS = ["track", "track_width", "method", "params", "n_demos", "session", "seed"]
CLOSED_COLUMNS = CLOSED_KEYS + [
    "demo_order", "ref_penalty_path_fraction", "rollout_steps", "rollout_completed",
    "rollout_progress", "rollout_penalty_fraction", "rollout_penalty_path_fraction",
    "rollout_path_length", "fit_time_s", "rollout_time_s",
]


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


# ------------------------------------------------------------------ closed loop
_WORKER: dict = {}


def _init_worker(cache: str) -> None:
    threadpool_limits(1)  # as run_protocol's workers: EM's tiny solves gain nothing
    warnings.simplefilter("ignore")
    _WORKER["cache"] = Path(cache)


def _env_and_demos(seed: int, width: float):
    key = (seed, width)
    if key not in _WORKER:
        env = gym.make(ENV_ID, track=seed, track_width=width, action_mode="velocity")
        _WORKER[key] = (env, track_demos(seed, width, _WORKER["cache"]))
    return _WORKER[key]


def closed_loop_unit(seed: int, width: float, session: int, n_demos: int, params: dict,
                     methods: tuple, base_seed: int) -> list[dict]:
    """Fit each method on the session's first ``n_demos`` demos; reference and one lap."""
    env, demos = _env_and_demos(seed, width)
    order = session_order(len(demos), base_seed, session)[:n_demos]
    subset = [demos[i] for i in order]
    episode_seed = rollout_seed(base_seed, session, n_demos)
    defaults = dict(env.unwrapped.ds_policy_defaults)
    policy_params = {k: v for k, v in params.items() if k in POLICY_PARAMETERS}
    # The env's DS gains win over the preset's (Table I's are an arm's), as in run_protocol.
    explicit_policy = {k: v for k, v in policy_params.items() if k not in defaults}
    rows = []
    for method in methods:
        start = time.perf_counter()
        model = lopal.fit(subset, method, **params)
        fit_time = time.perf_counter() - start
        ref = model.reference(1000)
        ref_pen = env.unwrapped.pose_penalties(ref.poses)
        start = time.perf_counter()
        policy = model.policy(**{**defaults, **explicit_policy})
        infos = []
        episode = rollout(env, twist_controller(env, policy), seed=episode_seed,
                          on_step=lambda *step, infos=infos: infos.append(step[-1]))
        progress = float(infos[-1]["progress"])
        completed = bool(episode.terminated and progress >= 1.0 - 1e-6)
        rows.append({
            "track": seed, "track_width": width, "method": method,
            "params": json.dumps(params, sort_keys=True, separators=(",", ":")),
            "n_demos": n_demos, "session": session, "seed": base_seed,
            "demo_order": " ".join(str(int(i)) for i in order),
            "ref_penalty_path_fraction": penalty_metrics(ref.poses, ref_pen)["path_fraction"],
            "rollout_steps": len(episode), "rollout_completed": completed,
            "rollout_progress": progress,
            "rollout_penalty_fraction": float(episode.penalties.mean()),
            "rollout_penalty_path_fraction": path_penalty_fraction(episode.poses,
                                                                   episode.penalties),
            "rollout_path_length": float(np.linalg.norm(np.diff(episode.poses, axis=0),
                                                        axis=1).sum()),
            "fit_time_s": fit_time, "rollout_time_s": time.perf_counter() - start,
        })
    return rows


# ------------------------------------------------------------------ summary
def _mean(values) -> float:
    return float(np.mean(values)) if len(values) else math.nan


def summarize(out: Path, variants, tracks, sessions: int, max_demos: int) -> str:
    # A unit is computed once; a run killed between its rows and the next check may
    # have appended one twice (identical values): keep one.
    closed = list({leaderboard.row_key(r, CLOSED_KEYS): r
                   for r in leaderboard.read_rows(out / "closed_loop.csv")}.values())
    board = leaderboard.read_rows(out / "leaderboard.csv")
    # run_protocol's reference score of each unit, to check the closed-loop pass refits
    # the same model: keyed by (track, method, fit params, n_demos, session).
    protocol_ref = {}
    for r in board:
        fit_params = json.dumps(json.loads(r["params"])["fit"], sort_keys=True)
        kwargs = json.loads(r["env_kwargs"])
        protocol_ref[(str(kwargs["track"]), str(float(kwargs["track_width"])), r["method"],
                      fit_params, r["n_demos"], r["session"])] = float(
                          r["ref_penalty_path_fraction"])
    table = defaultdict(list)  # (variant, split, method, n) -> [(session key, ref, closed)]
    mismatch = 0.0
    for variant in VARIANTS:  # all of them: a variant's unchanged methods come from its base
        params = json.dumps(resolved_params(variant), sort_keys=True, separators=(",", ":"))
        for r in closed:
            if r["params"] != params or int(r["session"]) >= sessions \
                    or int(r["n_demos"]) > max_demos:
                continue
            track = (int(r["track"]), float(r["track_width"]))
            if track not in tracks:
                continue
            split = "default" if track == DEFAULT_TRACK else "held-out"
            ref = float(r["ref_penalty_path_fraction"])
            fit_params = json.dumps(json.loads(r["params"]), sort_keys=True)
            key = (r["track"], str(float(r["track_width"])), r["method"], fit_params,
                   r["n_demos"], r["session"])
            if key in protocol_ref:
                mismatch = max(mismatch, abs(protocol_ref[key] - ref))
            table[(variant, split, r["method"], int(r["n_demos"]))].append(
                ((r["track"], r["session"]), ref, float(r["rollout_penalty_path_fraction"]),
                 float(r["rollout_penalty_fraction"]), r["rollout_completed"] == "1"))
    lines = [f"sessions {sessions} per track, n_demos 1..{max_demos}; "
             f"max |run_protocol ref - closed-loop pass ref| = {mismatch:.2e}", ""]
    for split in ("default", "held-out"):
        lines += [f"## {split} track(s)", "",
                  "| variant | n | " + " | ".join(f"{m} ref / closed" for m in ALL)
                  + " | lp-gmr+i closed minus best other (Wilcoxon p) | completed |",
                  "|---|---|" + "---|" * (len(ALL) + 2)]
        for variant in variants:
            for n in range(1, max_demos + 1):
                cells, closed_by_method = [], {}
                base = VARIANTS[variant][0]
                for method in ALL:
                    rows = table.get((variant, split, method, n)) or table.get(
                        (base, split, method, n), [])
                    closed_by_method[method] = {k: c for k, _, c, _, _ in rows}
                    cells.append(f"{_mean([x[1] for x in rows]):.4f} / "
                                 f"{_mean([x[2] for x in rows]):.4f}" if rows else "-")
                ours = closed_by_method["lp-gmr+i"]
                others = {m: closed_by_method[m] for m in ALL[:-1] if closed_by_method[m]}
                comparison = "-"
                if ours and others:
                    best = min(others, key=lambda m: _mean(list(others[m].values())))
                    keys = sorted(set(ours) & set(others[best]))
                    a = np.array([ours[k] for k in keys])
                    b = np.array([others[best][k] for k in keys])
                    test = paired_test(a, b, n_resamples=999)
                    comparison = (f"{a.mean() - b.mean():+.4f} vs {best} "
                                  f"(p {test['p_value']:.3f}, {len(keys)} pairs)")
                rows = table.get((variant, split, "lp-gmr+i", n), [])
                done = f"{_mean([x[4] for x in rows]):.2f}" if rows else "-"
                if any(table.get((variant, split, m, n)) for m in ALL):
                    lines.append(f"| {variant} | {n} | " + " | ".join(cells)
                                 + f" | {comparison} | {done} |")
        lines.append("")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="results folder")
    parser.add_argument("--cache", type=Path, default=None,
                        help="held-out demo sets (default: OUT/demos)")
    parser.add_argument("--sessions", type=int, default=10)
    parser.add_argument("--max-demos", type=int, default=5)
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS),
                        choices=list(VARIANTS))
    parser.add_argument("--tracks", choices=("all", "default", "heldout"), default="all")
    parser.add_argument("--summary-only", action="store_true",
                        help="only rewrite OUT/summary.md from the results so far")
    args = parser.parse_args(argv)
    if args.sessions < 1 or args.max_demos < 1 or args.jobs < 1:
        parser.error("--sessions, --max-demos and --jobs must be >= 1")
    cache = args.cache or args.out / "demos"
    tracks = {"all": (DEFAULT_TRACK, *HELD_OUT), "default": (DEFAULT_TRACK,),
              "heldout": HELD_OUT}[args.tracks]
    args.out.mkdir(parents=True, exist_ok=True)
    if not args.summary_only:
        for seed, width in tracks:
            print(describe_demos(f"track {seed} (width {width:g} m)",
                                 track_demos(seed, width, cache)), flush=True)
        run(args, tracks, cache)
    summary = summarize(args.out, args.variants, tracks, args.sessions, args.max_demos)
    with atomic_write(args.out / "summary.md", "w") as fh:
        fh.write(summary + "\n")
    print(summary)
    return 0


def run(args, tracks, cache: Path) -> None:
    timings = args.out / "timings.csv"
    closed_path = args.out / "closed_loop.csv"
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(args.jobs, mp_context=context, initializer=_init_worker,
                             initargs=(str(cache),)) as pool:
        for variant in args.variants:
            _, _, methods = VARIANTS[variant]
            params = resolved_params(variant)
            for seed, width in tracks:
                demos = track_demos(seed, width, cache)
                start = time.perf_counter()
                config = EvaluationConfig(
                    env_id=ENV_ID, env_kwargs={"track": seed, "track_width": width},
                    methods=methods, sessions=args.sessions, max_demos=args.max_demos,
                    seed=args.seed, method_params={m: params for m in methods},
                    rollout=False, demos_label=f"ablation-track{seed}-w{width:g}")
                failures = run_protocol(config, demos, args.out / "leaderboard.csv",
                                        jobs=args.jobs, progress=False)
                for failure in failures:
                    print(f"warning: {variant} track {seed}: {failure}", file=sys.stderr)
                open_time = time.perf_counter() - start
                start = time.perf_counter()
                text = json.dumps(params, sort_keys=True, separators=(",", ":"))
                done = leaderboard.existing_keys(closed_path, CLOSED_KEYS)
                todo = []
                for session in range(args.sessions):
                    for n in range(1, min(args.max_demos, len(demos)) + 1):
                        pending = tuple(m for m in methods if leaderboard.row_key(
                            {"track": seed, "track_width": width, "method": m,
                             "params": text, "n_demos": n, "session": session,
                             "seed": args.seed}, CLOSED_KEYS) not in done)
                        if pending:
                            todo.append(pool.submit(closed_loop_unit, seed, width, session,
                                                    n, params, pending, args.seed))
                for future in todo:
                    leaderboard.append_rows(closed_path, future.result(), CLOSED_COLUMNS)
                closed_time = time.perf_counter() - start
                leaderboard.append_rows(timings, [{
                    "variant": variant, "track": seed, "track_width": width,
                    "sessions": args.sessions, "max_demos": args.max_demos,
                    "methods": " ".join(methods), "jobs": args.jobs,
                    "open_loop_s": round(open_time, 1), "closed_loop_s": round(closed_time, 1),
                }], ["variant", "track", "track_width", "sessions", "max_demos", "methods",
                     "jobs", "open_loop_s", "closed_loop_s"])
                print(f"{variant:20s} track {seed:3d}: protocol (reference) {open_time:6.1f} s, "
                      f"closed loop {closed_time:6.1f} s ({len(todo)} units)", flush=True)


if __name__ == "__main__":
    sys.exit(main())
