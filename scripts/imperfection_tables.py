"""The tables of docs/imperfection.md, generated from the benchmark's shipped CSVs.

Every ``<!-- imperfection:NAME -->`` ... ``<!-- /imperfection -->`` block of the pages is
replaced by table NAME, made from ``docs/results/imperfection/*.csv`` (written by
``lopal-evaluate --benchmark imperfection``, the selection module and
``scripts/paper_preset_cause.py``, the effects module); ``--check`` fails if a page
differs (a test runs it). The pages: docs/imperfection.md, docs/imperfection_results.md,
docs/fidelity_benchmark.md, docs/normalization.md, docs/fidelity.md.

    python scripts/imperfection_tables.py [--check]
"""

from __future__ import annotations

import argparse
import csv
import re
import sys
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "docs" / "results" / "imperfection"
DOCS = (ROOT / "docs" / "imperfection.md", ROOT / "docs" / "imperfection_results.md",
        ROOT / "docs" / "fidelity_benchmark.md", ROOT / "docs" / "normalization.md",
        ROOT / "docs" / "fidelity.md")
SHORT = {"gmr": "G", "p-gmr": "P", "lp-gmr": "L", "lp-gmr+i": "I"}


def _read(name: str) -> list[dict]:
    with open(RESULTS / name, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _f(cell: str, digits: int = 3) -> str:
    try:
        return f"{float(cell):.{digits}f}"
    except ValueError:
        return cell or "-"


def families_table() -> str:
    from lopal_envs.experiments.imperfection.families import FAMILIES

    lines = ["| family | env (held out) | what is imperfect |", "|---|---|---|"]
    for f in FAMILIES.values():
        where = ", ".join(f"{k}={v}" for k, v in f.env_kwargs.items())
        lines.append(f"| `{f.name}` | {f.env_id.split('/')[1]} {where} | {f.description} |")
    return "\n".join(lines)


def results_table() -> str:
    """Per family and metric, one cell per n: LP-GMR+I / the best other (its letter),
    and the verdict."""
    cells = defaultdict(dict)
    ns = sorted({int(r["n_demos"]) for r in _read("comparison.csv")})
    for r in _read("comparison.csv"):
        mark = {"best": "", "tie": " =", "worse": f" **worse** p={_f(r['p_value'], 2)}"}
        cells[r["family"], r["metric"]][int(r["n_demos"])] = (
            f"{_f(r['lp_gmr_i'])} / {_f(r['best_other_value'])} "
            f"{SHORT[r['best_other']]}{mark[r['verdict']]}")
    laps = defaultdict(dict)
    for r in _read("summary.csv"):
        laps[r["family"], int(r["n_demos"])][r["method"]] = r["laps_completed"]
    for (family, n), by_method in laps.items():
        others = max(float(v) for m, v in by_method.items() if m != "lp-gmr+i")
        cells[family, "laps"][n] = f"{_f(by_method['lp-gmr+i'], 2)} / {others:.2f}"
    lines = ["| family | metric | " + " | ".join(f"n = {n}" for n in ns) + " |",
             "|---|---|" + "---|" * len(ns)]
    for (family, metric), row in sorted(cells.items(),
                                        key=lambda kv: (kv[0][0], ("ref", "closed",
                                                                   "laps").index(kv[0][1]))):
        lines.append(f"| `{family}` | {metric} | "
                     + " | ".join(row.get(n, "-") for n in ns) + " |")
    return "\n".join(lines)


def lofo_table() -> str:
    lines = ["| held out | K | eq3 | normalize | others | held-out LP-GMR+I | best other | "
             "r (p) | verdict | at the defaults |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in _read("lofo.csv"):
        if r["held_out"] == "(none)":  # the choice on every family: nothing held out
            lines.append(f"| (all: the default) | {r['n_components']} | {r['eq3']} | "
                         f"{r['normalize']} | {_f(r['others_score'])} |" + " - |" * 5)
            continue
        held = f"`{r['held_out']}`"
        other = (f"{_f(r['best_other_value'])} {SHORT.get(r['best_other'], '')}"
                 if r["best_other"] else "-")
        rp = f"{_f(r['r'], 2)} ({_f(r['p_value'], 2)})" if r["r"] else "-"
        lines.append(f"| {held} | {r['n_components']} | {r['eq3']} | {r['normalize']} | "
                     f"{_f(r['others_score'])} | {_f(r['held_out_lp_gmr_i'])} | {other} | "
                     f"{rp} | {r['verdict'] or '-'} | {_f(r['default_lp_gmr_i'])} |")
    return "\n".join(lines)


def paper_cause_table() -> str:
    """preset="paper" with normalize x eq3 overridden: LP-GMR (LP-GMR+I) per pair."""
    rows = _read("paper_cause.csv")
    eq3s = list(dict.fromkeys(r["eq3"] for r in rows))
    cell = defaultdict(list)
    for r in rows:
        cell[r["normalize"], r["eq3"]].append(f"{_f(r['lp_gmr'], 2)}")
    lines = ["| normalize | " + " | ".join(f"eq3 = {e}" for e in eq3s) + " |",
             "|---|" + "---|" * len(eq3s)]
    for norm in dict.fromkeys(r["normalize"] for r in rows):
        lines.append(f"| {norm} | " + " | ".join(" / ".join(cell[norm, e]) for e in eq3s)
                     + " |")
    return "\n".join(lines)


def _p(cell: str) -> str:
    return "<0.001" if float(cell) < 0.001 else _f(cell, 3)


def _laps(cell: str) -> str:
    """The share of closed-loop episodes that reach the end; nothing for references."""
    return f", laps {float(cell):.0%}" if cell else ""


def _effect(row: dict) -> str:
    """One alternative: its value, its mean's change against the default (rank-biserial
    r, Wilcoxon p; pairs changed beyond rounding; laps completed in closed loop)."""
    paper = " (paper)" if row["is_paper"] == "1" else ""
    if row["changed_pairs"] == "0":
        return f"`{row['value']}`{paper} identical"
    return (f"`{row['value']}`{paper} {float(row['difference']):+.4f} "
            f"(r {float(row['r']):+.2f}, p {_p(row['p_value'])}; "
            f"{row['changed_pairs']}/{row['pairs']}{_laps(row.get('completed', ''))})")


def _lofo(rows: list) -> str:
    """The values the leave-one-family-out choice picks (how often), and the held-out
    score of the picks against the default's."""
    picks = ", ".join(f"`{r['value']}` {r['lofo_picks']}" for r in rows
                      if r["lofo_picks"] not in ("", "0"))
    return (f"{picks} of {rows[0]['lofo_families']}: {_f(rows[0]['lofo_pick_score'], 4)} "
            f"/ {_f(rows[0]['mean'], 4)}")


def effects_table() -> str:
    """One row per parameter: the default's mean, every alternative's change, what the
    leave-one-family-out choice picks and how that scores held out."""
    by_parameter = defaultdict(lambda: defaultdict(list))
    for r in _read("effects.csv"):
        by_parameter[r["parameter"]][r["scope"]].append(r)
    lines = ["| parameter | scored | default: mean | alternatives: change of the mean (r, p; "
             "pairs changed) | LOFO picks: held-out pick / default |",
             "|---|---|---|---|---|"]
    for name, scopes in by_parameter.items():
        first = next(iter(scopes.values()))[0]
        scored = ("ref" if first["metric"].startswith("ref") else "closed") + (
            "" if first["method"] == "lp-gmr+i" else ", P-GMR") + (
            "" if list(scopes) == ["all"] else f" ({', '.join(scopes)})")
        cells = [[], [], []]
        for scope, (default, *others) in scopes.items():
            where = "" if scope == "all" else f"{scope}: "
            mark = " (paper)" if default["is_paper"] == "1" else ""
            if not others:
                cells[0].append(f"{where}`{default['value']}`{mark}")
                cells[1].append(default["note"])
                cells[2].append("-")
                continue
            cells[0].append(f"{where}`{default['value']}`{mark} {_f(default['mean'], 4)}"
                            f"{_laps(default.get('completed', ''))}")
            cells[1].append(where + "; ".join(_effect(r) for r in others))
            cells[2].append(where + _lofo([default, *others]))
        lines.append(f"| `{name}` | {scored} | " + " | ".join("; ".join(c) for c in cells)
                     + " |")
    return "\n".join(lines)


def walltime_table() -> str:
    lines = ["| run | units | wall | CPU (user + sys) | machine | command |",
             "|---|---|---|---|---|---|"]
    for r in _read("walltime.csv"):
        lines.append(f"| {r['run']} | {r['units']} | {float(r['wall_s']) / 60:.1f} min | "
                     f"{float(r['cpu_s']) / 60:.1f} min | {r['machine']} | `{r['command']}` |")
    return "\n".join(lines)


def teaching_check_table() -> str:
    """LOPAL's autonomous performance in the pipe's teaching study per (normalize, eq3, K),
    with and without joint friction (``scripts/teaching_check.py``)."""
    lines = ["| joint friction | normalize | eq3 | K | after trial 0 / 1 / 2, % (std over "
             "P1-P4) |", "|---|---|---|---|---|"]
    for name, friction in (("teaching_check.csv", "yes"), ("teaching_frictionless.csv", "no")):
        by_setting: dict = {}
        for r in _read(name):
            by_setting.setdefault((r["normalize"], r["eq3"], r["n_components"]), []).append(r)
        for (normalize, eq3, k), rows in by_setting.items():
            rows.sort(key=lambda r: int(r["trial"]))
            cells = " / ".join(f"{float(r['performance_mean']):.1f}" for r in rows)
            spread = " / ".join(f"{float(r['performance_std']):.1f}" for r in rows)
            lines.append(f"| {friction} | `{normalize}` | `{eq3}` | {k} | {cells} ({spread}) |")
    return "\n".join(lines)


TABLES = {"families": families_table, "results": results_table, "lofo": lofo_table,
          "paper-cause": paper_cause_table, "walltime": walltime_table,
          "effects": effects_table, "teaching-check": teaching_check_table}


def sync(text: str) -> str:
    """``text`` with every table block regenerated."""
    def table(match):
        return f"{match.group(1)}\n{TABLES[match.group(2)]()}\n{match.group(3)}"

    # the block's old content is matched lazily up to its own end marker (may be empty)
    return re.sub(r"(<!-- imperfection:([\w-]+) -->)\n.*?(<!-- /imperfection -->)",
                  table, text, flags=re.S)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true",
                        help="exit 1 if a page differs from the CSVs")
    args = parser.parse_args(argv)
    stale = []
    for doc in DOCS:
        text = doc.read_text(encoding="utf-8")
        new = sync(text)
        if new != text:
            stale.append(doc)
            if not args.check:
                doc.write_text(new, encoding="utf-8")
                print(f"wrote {doc}")
    if args.check and stale:
        print(f"{', '.join(str(d) for d in stale)} differ from {RESULTS}: run "
              "scripts/imperfection_tables.py", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
