"""The results tables of README.md and docs/*.md, generated from the CSVs of docs/results/.

    python scripts/make_tables.py            # rewrite every table between its markers
    python scripts/make_tables.py --check    # exit 1 naming each doc whose table is stale
    python scripts/make_tables.py --print car_protocol

A table sits in a doc between ``<!-- table:NAME -->`` and ``<!-- /table -->``; NAME is a
key of :data:`TABLES`, whose function reads ``docs/results/<csv>`` and returns Markdown
(the table and a line naming the file it came from, the toolkit version, the demo set and
the command that made the numbers). Every CSV row carries the columns of :data:`META`:
``toolkit_version``, ``demo_set`` (the content hash of the demonstration set,
``lopal_envs.experiments.provenance.demo_set_hash``; ``-`` where no demonstrations were
used), ``command`` and ``source`` (``rerun`` for figures this CSV was written from, or
``transcribed from <doc> (...)`` for figures copied from the docs of an earlier release
until a rerun replaces them). The scripts that compute the figures write their CSV
(``--ship``, or ``run``; the CSV's ``command`` column says which).

The imperfection benchmark's pages keep their own blocks (``<!-- imperfection:NAME -->``,
``scripts/imperfection_tables.py``): its CSVs in ``docs/results/imperfection/`` are the
benchmark's own output files, copied as written (the toolkit version and command in
every row, the demo sets' hashes in ``demo_sets.csv``); this script rewrites and checks
those blocks too, so that one command keeps every table of the docs current.
``tests/test_make_tables.py`` fails when a doc differs from what the CSVs give.
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import inspect
import math
import re
import statistics
import sys
from functools import cache, partial
from pathlib import Path

from lopal_envs.experiments.provenance import RESULT_COLUMNS as META

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
METHODS = (("gmr", "GMR"), ("p-gmr", "P-GMR"), ("lp-gmr", "LP-GMR"), ("lp-gmr+i", "LP-GMR+I"))
BLOCK = re.compile(r"(<!-- table:([\w-]+) -->)\n(.*?)(<!-- /table -->)", re.S)
#: the start of the imperfection benchmark's blocks (scripts/imperfection_tables.py)
IMPERFECTION_MARKER = "<!-- imperfection:"


def read(name: str) -> list[dict]:
    """The rows of ``docs/results/<name>``; every row must carry the :data:`META` columns."""
    with open(RESULTS / name, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        raise ValueError(f"docs/results/{name} has no rows")
    missing = [c for c in META if c not in rows[0]]
    if missing:
        raise ValueError(f"docs/results/{name} lacks the columns {', '.join(missing)}")
    return rows


def provenance(name: str, rows: list[dict]) -> str:
    """One line under a table: the CSV, its toolkit versions, demo sets, commands and
    sources (the source column repeats the version and command in brackets: the doc
    only is named)."""
    def distinct(column, cut=False):
        values = [r[column].split(" (")[0] if cut else r[column] for r in rows]
        return list(dict.fromkeys(values))

    commands = distinct("command")
    command = (", ".join(f"`{c}`" for c in commands) if len(commands) <= 2
               else "one command a row (its `command` column)")
    demo_sets = ", ".join(f"`{d}`" for d in distinct("demo_set"))
    return (f"*From `docs/results/{name}`: toolkit {', '.join(distinct('toolkit_version'))}; "
            f"demo set {demo_sets}; {command}; {'; '.join(distinct('source', cut=True))}.*")


@cache
def script(name: str):
    """The module of ``scripts/<name>.py`` (a table's own generator, whose rendering or
    check a table here reuses)."""
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def markdown(header: list[str], body: list[list[str]], align: list[str] | None = None) -> str:
    align = align or ["---"] * len(header)
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(align) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return "\n".join(lines)


def fraction(value: float) -> str:
    """A penalised fraction: 3 decimals, 4 below 0.001 (0 stays 0.000)."""
    return f"{value:.4f}" if 0 < value < 0.001 else f"{value:.3f}"


def bold_where(cells: list[str], values: list[float], best) -> list[str]:
    """``cells`` with the first cell whose value is ``best(values)`` in bold."""
    target = best(values)
    index = values.index(target)
    return [f"**{c}**" if i == index else c for i, c in enumerate(cells)]


#: the training-set sizes the car protocol's table shows (its CSV holds every size)
CAR_SIZES = (1, 2, 5, 10, 15)


def car_protocol(name: str = "car_protocol.csv") -> str:
    """README: the car protocol (50 sessions), penalised path fraction of the reference
    (``name``: the defaults' file, or a variant's)."""
    rows = read(name)
    cell = {(int(r["n_demos"]), r["column"]): float(r["value"]) for r in rows}
    body = []
    for n in sorted(k for k in {k[0] for k in cell} if k in CAR_SIZES):
        values = [cell[n, m] for m, _ in METHODS]
        cells = bold_where([fraction(v) for v in values], [round(v, 4) for v in values], min)
        body.append([str(n), *cells, fraction(cell[n, "demos_mean"]),
                     fraction(cell[n, "demos_min"])])
    header = ["n demos", *(label for _, label in METHODS), "demos mean", "demos min"]
    return markdown(header, body) + "\n\n" + provenance(name, rows)


def paper_preset() -> str:
    """docs/fidelity.md: the car protocol with ``--preset paper``, reference / closed loop
    and laps completed per method."""
    name = "paper_preset.csv"
    rows = read(name)
    cell = {(int(r["n_demos"]), r["column"]): float(r["value"]) for r in rows}
    body = []
    for n in sorted({k[0] for k in cell}):
        body.append([str(n), *(f"{fraction(cell[n, m])} / {fraction(cell[n, m + ' closed'])} "
                               f"({cell[n, m + ' laps']:.0%})" for m, _ in METHODS),
                     fraction(cell[n, "demos_mean"])])
    header = ["n demos", *(label for _, label in METHODS), "demos mean"]
    sessions = ", ".join(sorted({r["sessions"] for r in rows}))
    return (markdown(header, body) + f"\n\n*Reference / closed-loop penalised path, mean of "
            f"{sessions} sessions (laps completed).* " + provenance(name, rows))


#: the training-set sizes the held-out table shows (its CSV holds every size)
HELDOUT_SIZES = (1, 2, 5)


def signed(value: float) -> str:
    """A difference of fractions with its sign: 3 decimals, 4 below 0.001."""
    return f"{value:+.4f}" if 0 < abs(value) < 0.001 else f"{value:+.3f}"


def p_text(p: float) -> str:
    """A p-value as the docs quote it."""
    return "p < 0.001" if p < 0.001 else f"p = {p:.2g}"


def heldout(name: str = "heldout.csv") -> str:
    """docs/fidelity_effects.md: the defaults on the held-out tracks, reference / closed
    loop (``name``: the defaults' file, or a variant's; a variant's file that pairs the
    methods it changes with the defaults gets a column for LP-GMR+I's difference)."""
    rows = read(name)
    labels = dict(METHODS)
    against_default = any(r.get("closed_minus_default") for r in rows)
    body = []
    for n in sorted({int(r["n_demos"]) for r in rows} & set(HELDOUT_SIZES)):
        group = {r["method"]: r for r in rows if int(r["n_demos"]) == n}
        # a variant that changes one method only ships that one and the ones it meets
        cells = [f"{fraction(float(group[m]['ref']))} / {fraction(float(group[m]['closed']))}"
                 if m in group else "-" for m, _ in METHODS]
        sums = [round(float(group[m]["ref"]), 4) + round(float(group[m]["closed"]), 4)
                if m in group else math.inf for m, _ in METHODS]
        ours = group["lp-gmr+i"]
        versus = (f"{signed(float(ours['closed_minus_best_other']))} vs "
                  f"{labels[ours['best_other']]} ({p_text(float(ours['p_value']))})"
                  if ours["best_other"] else "-")  # a variant of LP-GMR+I alone
        paired = ours.get("closed_minus_default")  # blank where LP-GMR+I is unchanged
        extra = ([f"{float(paired):+.4f} ({p_text(float(ours['p_value_vs_default']))}); "
                  f"laps {float(ours['completed']):.0%} against "
                  f"{float(ours['completed_default']):.0%}" if paired else "-"]
                 if against_default else [])
        body.append([str(n), f"{ours['pairs']} (tracks {ours['tracks']})",
                     *bold_where(cells, sums, min), versus, *extra])
    header = ["n demos", "pairs", *(label for _, label in METHODS),
              "LP-GMR+I minus the best other, closed loop (Wilcoxon)"]
    if against_default:
        header.append("LP-GMR+I minus the defaults' LP-GMR+I, closed loop (Wilcoxon); "
                      "laps completed")
    return markdown(header, body) + "\n\n" + provenance(name, rows)


def pipe_lfd() -> str:
    """docs/fidelity_effects.md: the pipe's LfD protocol, % of the pipe traced without penalty."""
    name = "pipe_lfd.csv"
    rows = read(name)
    cell = {(int(r["n_demos"]), r["method"]): float(r["traced_without_penalty"]) for r in rows}
    body = []
    for n in sorted({k[0] for k in cell}):
        values = [round(cell[n, m], 1) for m, _ in METHODS]
        top = max(values)
        cells = [f"**{v:.1f}**" if v == top else f"{v:.1f}" for v in values]
        body.append([str(n), *cells, f"{cell[n, 'lp-gmr+i'] - cell[n, 'gmr']:+.1f}"])
    header = ["n demos", *(label for _, label in METHODS), "LP-GMR+I - GMR"]
    return markdown(header, body) + "\n\n" + provenance(name, rows)


#: The pipe's LfD protocol under each setting of LP-GMR(+I) that docs/fidelity_candidates.md
#: compares: file, label
PIPE_SETTINGS = (("pipe_lfd_030.csv", "0.3.0 (`l_th` 0.7, bandwidth 0.3)"),
                 ("pipe_lfd_candidate.csv", "the candidate (0.9, 0.1)"),
                 ("pipe_lfd.csv", "0.4.0 (0.9, `auto` = 0.3)"))
#: ... and under 0.4.0's defaults with eq. 6's `s_min` at 0.4 (Table I) and at 0.2
PIPE_S_MIN = (("pipe_lfd.csv", "0.4.0 (`s_min` 0.4)"),
              ("pipe_lfd_s_min.csv", "0.4.0 with `s_min` 0.2"))


def pipe_lfd_settings(settings=PIPE_SETTINGS) -> str:
    """docs/fidelity_candidates.md: the pipe's LfD protocol (% of the pipe traced without
    penalty) under each of ``settings`` ((file, label): by default 0.3.0's defaults, the
    candidate and 0.4.0's), a row per n and setting."""
    cells, lines = {}, []
    for name, label in settings:
        rows = read(name)
        for r in rows:
            cells[int(r["n_demos"]), label, r["method"]] = float(r["traced_without_penalty"])
        lines.append(provenance(name, rows))
    body = []
    for n in sorted({k[0] for k in cells}):
        for _, label in settings:
            values = [round(cells[n, label, m], 1) for m, _ in METHODS]
            body.append([str(n), label, *(f"{v:.1f}" for v in values)])
    header = ["n demos", "LP-GMR(+I) setting", *(label for _, label in METHODS)]
    return markdown(header, body) + "\n\n" + " ".join(lines)


def teaching_claims() -> str:
    """docs/teach_results.md: every Sec. V-C claim, without and with joint friction."""
    name = "teaching_claims.csv"
    rows = read(name)

    def text(r):
        return (f"{float(r['median_low']):.3g} / {float(r['median_high']):.3g}, "
                f"r {float(r['r']):+.2f}, p {float(r['p']):.3f}")

    claims = list(dict.fromkeys((r["group"], r["claim"], r["trial"]) for r in rows))
    by = {(r["group"], r["claim"], r["trial"], r["condition"]): r for r in rows}
    body = []
    for key in claims:
        plain, friction = by[(*key, "no_friction")], by[(*key, "friction")]
        body.append([*key, text(plain), plain["holds"], text(friction),
                     f"**{friction['holds']}**"])
    header = ["group", "claim", "trial", "without friction: median low / high, r, p", "holds",
              "with friction (default): median low / high, r, p", "holds"]
    return markdown(header, body) + "\n\n" + provenance(name, rows)


def teaching_protocol(condition: str, name: str = "teaching_protocol.csv") -> str:
    """docs/teach_results.md: the default teaching protocol's means per mode."""
    rows = [r for r in read(name) if r["condition"] == condition]
    if not rows:
        raise ValueError(f"docs/results/{name} has no rows of condition {condition}")
    body = [[r["mode"], " / ".join(f"{float(r[f'performance_t{t}']):.1f}" for t in range(4)),
             f"{float(r['energy_mean']):.2f} ({float(r['energy_median']):.2f})",
             f"{float(r['impulse']):.1f}", f"{float(r['force_sq']):.0f}",
             f"{float(r['peak_force_t1']):.1f}", f"{float(r['correction_time']):.1f}",
             f"{float(r['corrections']):.1f}"] for r in rows]
    header = ["mode", "autonomous performance % trial 0 / 1 / 2 / 3", "user energy J",
              "impulse N s", "force^2 integral N^2 s", "peak force trial 1 N",
              "correction time s", "corrections"]
    return markdown(header, body) + "\n\n" + provenance(name, rows)


def quality_threshold() -> str:
    """docs/quality.md: P-GMR over its pruning threshold against LP-GMR and LP-GMR+I, means
    over the units and LP-GMR+I's Wilcoxon test against each method, paired by unit."""
    from lopal_envs.experiments.statistics import paired_test

    name = "quality_threshold.csv"
    rows = read(name)
    metrics = ("ref_penalty_path_fraction", "ref_quality_path_mean")
    by_method: dict = {}
    for r in rows:
        unit = (r["track"], r["session"])
        by_method.setdefault(r["method"], {})[unit] = [float(r[m]) for m in metrics]
    ours = by_method["lp-gmr+i"]
    body = []
    for method, units in by_method.items():
        values = [[units[u][i] for u in ours] for i in range(len(metrics))]
        cells = [f"`{method}`", *(f"{statistics.mean(v):.3f}" for v in values)]
        for i, v in enumerate(values):
            if method == "lp-gmr+i":
                cells.append("-")
                continue
            test = paired_test([ours[u][i] for u in ours], v)
            cells.append(f"{test['p_value']:.3g} ({test['r']:+.2f})")
        body.append(cells)
    header = ["method", "penalised path (mean)", "mean quality",
              "LP-GMR+I vs it: penalised path p (r)", "mean quality p (r)"]
    demos = "/".join(sorted({r["n_demos"] for r in rows}))
    note = (f"{len(ours)} units ({demos} demos each); r: rank-biserial of LP-GMR+I minus the "
            "method (negative: LP-GMR+I lower).")
    return markdown(header, body) + "\n\n" + note + "\n\n" + provenance(name, rows)


#: RLPD on the paper's car task (its Sec. IV): episodes and env steps to penalty-free driving
PAPER_RLPD = ("430 +- 140", "129,013 +- 46,852")


def rlpd() -> str:
    """docs/results.md: RLPD's first penalty-free lap per seed, their mean and the paper's."""
    name = "rlpd.csv"
    rows = read(name)
    body = [[r["seed"], r["episode"], f"{int(r['env_steps']):,}",
             f"{int(r['budget_steps']):,} steps ({r['wall_min']} min)"] for r in rows]
    seeds = markdown(["seed", "first penalty-free lap: episode", "env steps", "budget used"],
                     body)
    episodes = [int(r["episode"]) for r in rows]
    steps = [int(r["env_steps"]) for r in rows]
    spread = len(rows) > 1
    mean_e = f"{statistics.mean(episodes):.0f}" + (
        f" +- {statistics.stdev(episodes):.1f}" if spread else "")
    mean_s = f"{statistics.mean(steps):,.0f}" + (
        f" +- {statistics.stdev(steps):,.0f}" if spread else "")
    over = "seeds " + ", ".join(r["seed"] for r in rows)
    summary = markdown(["first penalty-free lap", "episodes", "env steps", "over"],
                       [["the paper (RLPD, Sec. IV)", *PAPER_RLPD, "its runs"],
                        ["measured here, mean +- std (ddof 1)", mean_e, mean_s, over]])
    return seeds + "\n\n" + summary + "\n\n" + provenance(name, rows)


def rlpd_closed_loop() -> str:
    """docs/results.md: RLPD's deterministic closed-loop lap beside LP-GMR+I's."""
    name = "rlpd_closed_loop.csv"
    rows = read(name)

    def span(r, low, high, unit):
        return f"{r[low]}{unit}" if r[low] == r[high] else f"{r[low]}-{r[high]}{unit}"

    body = [[r["policy"], span(r, "lap_time_min_s", "lap_time_max_s", " s"),
             span(r, "penalised_min_pct", "penalised_max_pct", " %")] for r in rows]
    return (markdown(["policy", "lap time", "penalised steps"], body) + "\n\n"
            + provenance(name, rows))


def normalize_check() -> str:
    """docs/normalization.md: ``normalize="range"`` against ``"all"`` for every method on
    the imperfection benchmark's car families, reference, closed loop and laps."""
    name = "normalize_check.csv"
    rows = read(name)
    labels = dict(METHODS)
    metrics = {"ref": "reference", "closed": "closed loop", "laps": "laps completed"}
    body = []
    for r in rows:
        a, b = float(r["all"]), float(r["range"])
        cells = ([f"{a:.0%}", f"{b:.0%}"] if r["metric"] == "laps"
                 else [fraction(a), fraction(b)])
        body.append([labels[r["method"]], metrics[r["metric"]], *cells,
                     f"{r['range_lower']} / {r['range_higher']}",
                     p_text(float(r["p_value"]))])
    header = ["method", "metric", "`all`", "`range`", "range lower / higher", "Wilcoxon"]
    return markdown(header, body) + "\n\n" + provenance(name, rows)


def candidate_check() -> str:
    """docs/fidelity_benchmark.md: the candidate default (two reference winners together)
    against the defaults in the closed-loop checks."""
    name = "candidate_check.csv"
    rows = read(name)
    body = []
    for r in rows:
        a, b = float(r["default"]), float(r["candidate"])
        laps_or_percent = r["metric"] == "laps" or r["metric"].startswith("after")
        cells = ([f"{a:.0%}", f"{b:.0%}"] if r["metric"] == "laps" else
                 [f"{a:.1f}", f"{b:.1f}"] if laps_or_percent else [fraction(a), fraction(b)])
        p = p_text(float(r["p_value"])) if r["p_value"] else "-"
        body.append([r["check"], r["metric"], *cells, r["pairs"], p])
    header = ["check", "metric", "defaults", "candidate", "pairs", "Wilcoxon"]
    return markdown(header, body) + "\n\n" + provenance(name, rows)


def tlfsd_car() -> str:
    """docs/results.md: TLFSD's reproduction on the shipped car demos (failures only);
    the ratio to the demos' mean where it has more penalties than they."""
    name = "tlfsd_car.csv"
    rows = read(name)
    demos = next(r for r in rows if r["model"] == "demos")
    mean = float(demos["penalised_poses"])
    body = [["the demos", f"mean {mean:.3f} (min {float(demos['penalised_poses_min']):.3f})",
             f"{float(demos['path_m']):.0f} m"]]
    for r in rows:
        if r["model"] == "demos":
            continue
        value = float(r["penalised_poses"])
        label = r["model"] + (f", round {r['round']}" if r["round"] else "")
        ratio = f" (x{value / mean:.1f} the demos' mean)" if value > mean else ""
        body.append([label, f"{value:.3f}{ratio}", f"{float(r['path_m']):.0f} m"])
    return (markdown(["source", "penalised poses", "path length"], body) + "\n\n"
            + provenance(name, rows))


def sb3_ppo() -> str:
    """docs/results.md: stock PPO on the strict car variant, one row per seed."""
    name = "sb3_ppo.csv"
    rows = read(name)
    body = []
    for r in rows:
        first = (f"{int(r['first_eval_lap_steps']):,} steps: "
                 f"{float(r['first_eval_lap_off_road_pct']):.1f} % off-road, "
                 f"return {float(r['first_eval_lap_return']):.1f}")
        final = (f"{'lap' if r['final_lap'] == 'yes' else 'no lap'}, "
                 f"{float(r['final_off_road_pct']):.1f} % off-road, "
                 f"return {float(r['final_return']):.1f}")
        body.append([r["seed"], f"{int(r['first_training_lap_steps']):,} steps", first,
                     f"{r['eval_laps']} of {r['evaluations']}", final])
    header = ["seed", "first penalty-free training lap", "first deterministic lap of "
              "`CarTrack-v0` with <= 5 % of the path off-road", "such laps (evaluations)",
              "final evaluation"]
    return markdown(header, body) + "\n\n" + provenance(name, rows)


def sb3_tuning() -> str:
    """docs/sb3.md: the runs that chose ``ppo.yml`` (held-out tracks 3 and 11)."""
    name = "sb3_tuning.csv"
    rows = read(name)
    columns = ("run", "env", "track", "settings", "steps", "outcome")
    return (markdown(list(columns), [[r[c] for c in columns] for r in rows]) + "\n\n"
            + provenance(name, rows))


def car_reward() -> str:
    """docs/car_reward.md: six scripted behaviours' returns under every reward scheme and
    whether each track orders them (``scripts/car_reward_table.py``'s table)."""
    name = "car_reward.csv"
    rows = read(name)
    generator = script("car_reward_table")
    return generator.ordering_table(generator.from_file(rows)) + "\n\n" + provenance(name, rows)


def benchmarks() -> str:
    """README: one line per benchmark script (its headline; the CSV holds the measured
    figures and the baseline of the same run, docs/benchmarks.md every figure)."""
    name = "benchmarks.csv"
    rows = read(name)
    body = [[f"`{r['benchmark']}`", r["headline"]] for r in rows]
    return markdown(["benchmark", "headline (ratio: against a baseline of the same run)"],
                    body) + "\n\n" + provenance(name, rows)


def three_figures(value: float) -> str:
    """A ratio to 3 significant figures (1.00, 21.1, 360; whole numbers from 100 on)."""
    return f"{value:,.0f}" if abs(value) >= 100 else f"{value:#.3g}"


def bench_pixels() -> str:
    """docs/benchmarks.md: steps/s of the pixel variant, CarRacing-v3 and the state variant
    (``benchmarks/bench_pixels.py``), the ratios over the first row's env."""
    name = "bench_pixels.csv"
    rows = read(name)
    body = [[f"`{r['env']}`" + (f" ({r['detail']})" if r["detail"] else ""),
             f"{float(r['steps_per_s']):,.0f}", three_figures(float(r["ratio"]))] for r in rows]
    header = ["env", "steps/s", f"ratio over {rows[0]['env']}"]
    return markdown(header, body, ["---", "---:", "---:"]) + "\n\n" + provenance(name, rows)


def seconds_span(values: list[str]) -> str:
    """The range of the unit times ``values`` (each a number or a transcribed
    ``low-high``; empty ones skipped), as ``low-high`` or one number."""
    bounds = [float(b) for v in values if v for b in v.split("-")]
    low, high = f"{min(bounds):.1f}", f"{max(bounds):.1f}"
    return low if low == high else f"{low}-{high}"


def percent_added(rows: list[dict], bold: bool = False) -> str:
    """One setting's extra wall time per run (``+10 / +12 %``), in bold where ``bold``,
    and the extra CPU time in brackets."""
    def runs(column):
        return " / ".join(f"{float(r[column]):+.0f}" for r in rows if r[column]) + " %"

    wall = f"**{runs('wall_pct')}**" if bold else runs("wall_pct")
    return f"{wall} ({runs('cpu_pct')})"


def video_settings() -> tuple[dict, str]:
    """The (fps, speed) of ``record_policy_video``'s and ``lopal-evaluate``'s videos by
    default, named as the video-cost table names them, and lopal-evaluate's frame detail."""
    from lopal_envs.experiments.lfd import VideoOptions
    from lopal_envs.video import record_policy_video

    recorder = inspect.signature(record_policy_video).parameters
    options = VideoOptions()
    return ({(recorder["fps"].default, recorder["speed"].default): "`record_policy_video`",
             (options.fps, options.speed): "`lopal-evaluate`"}, options.detail)


def unit_label(env: str, detail: str, rows: list[dict]) -> str:
    """The video-cost table's label of the rows of ``env`` at frame ``detail``: the env's
    first detail names the unit (n_demos, its wall time over every row of the env), the
    detail only where the env has several; a later detail names only itself."""
    details = list(dict.fromkeys(r["detail"] for r in rows if r["env"] == env))
    if detail != details[0]:
        return f"{env}, `{detail}` detail"
    mine = [r for r in rows if r["env"] == env]
    unit = seconds_span([r["unit_s"] for r in mine])
    label = f"{env}, n_demos {mine[0]['n_demos']} (unit {unit} s)"
    return label + (f", `{detail}`" if len(details) > 1 else "")


def bench_render() -> str:
    """docs/benchmarks.md: what filming a unit's closed-loop episodes adds to its wall time
    (``benchmarks/bench_render.py``), per env and frame detail, frame rate and speed;
    ``unit_s``: the unit's own wall time (a transcribed row may hold a range)."""
    name = "bench_render.csv"
    rows = read(name)
    callers, default_detail = video_settings()
    settings = list(dict.fromkeys((float(r["fps"]), float(r["speed"])) for r in rows))
    body = []
    for env, detail in dict.fromkeys((r["env"], r["detail"]) for r in rows):
        cells = []
        for setting in settings:
            at = [r for r in rows if (r["env"], r["detail"]) == (env, detail)
                  and (float(r["fps"]), float(r["speed"])) == setting]
            headline = callers.get(setting) == "`lopal-evaluate`" and detail == default_detail
            cells.append(percent_added(at, bold=headline) if at else "")
        body.append([unit_label(env, detail, rows), *cells])
    header = ["env, unit", *(f"{fps:g} fps, {speed:g}x" + (f" ({callers[fps, speed]})"
                                                            if (fps, speed) in callers else "")
                             for fps, speed in settings)]
    return markdown(header, body) + "\n\n" + provenance(name, rows)


#: RLPD's update paths (``bench_rlpd.py --variants``): their names in the throughput
#: table's header and in the breakdown's
RLPD_PATHS = {"eager": ("eager (`False`)", "eager"),
              "loss": ('old `--compile` (`"loss"`)', '`"loss"`'),
              "step": ("`--compile` (`True`)", "`True`")}


def rlpd_path(variant: str, table: int) -> str:
    """The name of an update path in the throughput (``table`` 0) or breakdown table (1)."""
    return RLPD_PATHS[variant][table] if variant in RLPD_PATHS else f"`{variant}`"


def bench_rlpd() -> str:
    """docs/benchmarks_rlpd.md: RLPD's env steps per CPU second per net_arch and update
    path, their ratios to the matmul bound, and the compiled step over the compiled loss."""
    name = "bench_rlpd.csv"
    rows = read(name)
    variants = list(dict.fromkeys(r["variant"] for r in rows))
    body = []
    for arch in dict.fromkeys(r["net_arch"] for r in rows):
        by_variant = {r["variant"]: r for r in rows if r["net_arch"] == arch}
        rate = {v: float(r["steps_per_s"]) for v, r in by_variant.items()}
        first = next(iter(by_variant.values()))
        cells = [f"{rate[v]:.2f} ({float(by_variant[v]['ratio_to_bound']):.2f}x)"
                 if v in rate else "" for v in variants]
        gain = f"{rate['step'] / rate['loss']:.2f}" if {"step", "loss"} <= set(rate) else ""
        label = arch + (f" ({first['note']})" if first["note"] else "")
        body.append([label, *cells, f"{float(first['matmul_bound']):.3g}", gain])
    header = ["net_arch", *(rlpd_path(v, 0) for v in variants), "matmul bound", "new / old"]
    return markdown(header, body) + "\n\n" + provenance(name, rows)


def bench_rlpd_breakdown() -> str:
    """docs/benchmarks_rlpd.md: where an RLPD env step's CPU time goes, per update path."""
    name = "bench_rlpd_breakdown.csv"
    rows = read(name)
    variants = list(dict.fromkeys(r["variant"] for r in rows))
    share = {(r["part"], r["variant"]): float(r["share_pct"]) for r in rows}
    body = [[part, *(f"{share[part, v]:.0f} %" for v in variants)]
            for part in dict.fromkeys(r["part"] for r in rows)]
    header = ["part", *(rlpd_path(v, 1) for v in variants)]
    return markdown(header, body) + "\n\n" + provenance(name, rows)


TABLES = {
    "car_protocol": car_protocol,
    "heldout": heldout,
    "heldout_normalize_range": partial(heldout, "heldout_normalize_range.csv"),
    "heldout_candidate": partial(heldout, "heldout_candidate.csv"),
    "heldout_lofo_pick": partial(heldout, "heldout_lofo_pick.csv"),
    "heldout_s_min": partial(heldout, "heldout_s_min.csv"),
    "candidate_check": candidate_check,
    "car_protocol_normalize_range": partial(car_protocol,
                                            "car_protocol_normalize_range.csv"),
    "paper_preset": paper_preset,
    "normalize_check": normalize_check,
    "pipe_lfd": pipe_lfd,
    "pipe_lfd_settings": pipe_lfd_settings,
    "pipe_lfd_s_min": partial(pipe_lfd_settings, PIPE_S_MIN),
    "teaching_claims": teaching_claims,
    "teaching_protocol": partial(teaching_protocol, "friction"),
    "teaching_protocol_no_friction": partial(teaching_protocol, "no_friction"),
    "teaching_protocol_030": partial(teaching_protocol, "friction", "teaching_protocol_030.csv"),
    "quality_threshold": quality_threshold,
    "rlpd": rlpd,
    "rlpd_closed_loop": rlpd_closed_loop,
    "tlfsd_car": tlfsd_car,
    "sb3_ppo": sb3_ppo,
    "sb3_tuning": sb3_tuning,
    "car_reward": car_reward,
    "benchmarks": benchmarks,
    "bench_pixels": bench_pixels,
    "bench_render": bench_render,
    "bench_rlpd": bench_rlpd,
    "bench_rlpd_breakdown": bench_rlpd_breakdown,
}


def shown(path: Path) -> str:
    """``path`` relative to the repository where it is inside it."""
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def docs() -> list[Path]:
    """README.md and every docs page."""
    return [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]


def sync(text: str, made: dict | None = None) -> str:
    """``text`` with every table block regenerated (an unknown NAME raises ``KeyError``),
    the imperfection benchmark's by ``scripts/imperfection_tables.py``; ``made`` caches
    the tables across docs."""
    made = {} if made is None else made

    def table(match):
        name = match.group(2)
        if name not in TABLES:
            raise KeyError(f"unknown table {name}; tables: {', '.join(TABLES)}")
        if name not in made:
            made[name] = TABLES[name]()
        return f"{match.group(1)}\n{made[name]}\n{match.group(4)}"

    text = BLOCK.sub(table, text)
    if IMPERFECTION_MARKER in text:
        text = script("imperfection_tables").sync(text)
    return text


def stale(paths=None) -> list[str]:
    """The docs (relative paths) whose tables differ from the CSVs'."""
    made: dict = {}
    out = []
    for path in paths or docs():
        text = path.read_text()
        if sync(text, made) != text:
            out.append(shown(path))
    return out


def used_tables(paths=None) -> set[str]:
    """The table names the docs have markers for."""
    return {m.group(2) for p in paths or docs() for m in BLOCK.finditer(p.read_text())}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true",
                        help="rewrite nothing; exit 1 naming each doc whose tables are stale")
    parser.add_argument("--print", dest="show", metavar="TABLE", choices=sorted(TABLES),
                        help="print one table and exit")
    args = parser.parse_args(argv)
    if args.show:
        print(TABLES[args.show]())
        return 0
    if args.check:
        bad = stale()
        for doc in bad:
            print(f"{doc}: stale table(s); run python scripts/make_tables.py", file=sys.stderr)
        return 1 if bad else 0
    made: dict = {}
    for path in docs():
        text = path.read_text()
        new = sync(text, made)
        if new != text:
            path.write_text(new)
            print(f"rewrote {shown(path)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
