"""RLPD's episodes to the first penalty-free lap: the shipped table's rows from a seeds run.

Reads the leaderboard of ``lopal-train-rlpd --seeds ... --out RUN`` (one row per seed)
and each seed's ``config.json``, and writes them as rows of ``docs/results/rlpd.csv``
(``--ship``, which also copies the run's ``seeds.png`` to
``docs/images/rlpd_car_seeds.png``) or of PATH (``--ship-to PATH``): the rows of the
run's seeds are replaced, those of other seeds (earlier releases', transcribed) kept,
sorted by seed. Without
either option the rows are printed. ``python scripts/make_tables.py`` then regenerates
the table of docs/results.md.

    python scripts/rlpd_seeds_table.py --run runs/rlpd_seeds [--ship | --ship-to PATH]

Each row's command is the seed's own ``lopal-train-rlpd`` line, rebuilt from its
``config.json`` (the options that differ from the defaults; speed options such as
``--compile`` are not recorded there and do not change the result). Its wall time is
the ``train_time_s`` its last checkpoint records (summed over resumes); for runs begun
before checkpoints recorded it (toolkit 0.4.0), the time from the seed folder's
``config.json`` to its last checkpoint (right for a run never stopped and resumed).
"""

from __future__ import annotations

import json
import math
import shlex
import sys
from pathlib import Path

from lopal_baselines.rlpd.cli import build_parser
from lopal_baselines.rlpd.run import config as run_config
from lopal_baselines.rlpd.seeds import seed_folder
from lopal_envs._parser import OneLineParser, folder_path
from lopal_envs.experiments.leaderboard import parse_float, read_rows, write_csv
from lopal_envs.experiments.provenance import rerun_provenance, ship_result

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "docs" / "results" / "rlpd.csv"
FIGURE = ROOT / "docs" / "images" / "rlpd_car_seeds.png"
COLUMNS = ("seed", "episode", "env_steps", "budget_steps", "wall_min", "toolkit_version",
           "demo_set", "command", "source")
#: config.json entries that say where a run writes, not what it computes
_WHERE = ("out", "leaderboard", "seed")


def seed_command(config: dict) -> str:
    """The ``lopal-train-rlpd`` line of one seed's ``config.json``: the options whose
    values differ from the defaults, then ``--seed``; ``--demos`` relative to the
    repository where it lies inside it."""
    defaults = run_config(build_parser().parse_args(["--out", "-"]))
    words = ["lopal-train-rlpd"]
    for key, value in config.items():
        if key in _WHERE or defaults.get(key, object()) == value:
            continue
        option = "--" + key.replace("_", "-")
        if isinstance(value, bool):
            words.append(option if value else "--no-" + key.replace("_", "-"))
            continue
        if key == "demos" and Path(value).is_absolute() and Path(value).is_relative_to(ROOT):
            value = str(Path(value).relative_to(ROOT))
        if isinstance(value, dict):
            value = json.dumps(value)
        values = value if isinstance(value, list) else [value]
        words += [option, *(shlex.quote(str(v)) for v in values)]
    return " ".join([*words, "--seed", str(config["seed"])])


def wall_minutes(folder: Path) -> float:
    """Minutes of training of one seed (see the module's docstring)."""
    last = folder / "checkpoints" / (folder / "checkpoints" / "latest").read_text().strip()
    state = json.loads((last / "state.json").read_text())["trainer"]
    seconds = state.get("train_time_s")
    if seconds is None:
        seconds = (last / "state.json").stat().st_mtime - (folder / "config.json").stat().st_mtime
    return seconds / 60.0


def seed_rows(run: Path) -> list[dict]:
    """The shipped rows of the seeds in ``run`` (those that reached a penalty-free lap)."""
    out = []
    for row in read_rows(run / "leaderboard.csv"):
        folder = seed_folder(run, int(row["seed"]))
        config = json.loads((folder / "config.json").read_text())
        if math.isnan(parse_float(row["steps_to_penalty_free"])):
            print(f"seed {row['seed']}: no penalty-free complete episode in "
                  f"{row['steps']} steps; left out", file=sys.stderr)
            continue
        out.append({"seed": int(row["seed"]), "episode": int(row["episodes_to_penalty_free"]),
                    "env_steps": int(row["steps_to_penalty_free"]),
                    "budget_steps": int(row["steps"]),
                    "wall_min": round(wall_minutes(folder)),
                    **rerun_provenance(row["demo_set"], seed_command(config)),
                    "toolkit_version": row["lopal_version"]})
    return out


def merged(shipped: list[dict], new: list[dict]) -> list[dict]:
    """``shipped`` with the rows of ``new``'s seeds replaced by ``new``'s, by seed."""
    seeds = {int(r["seed"]) for r in new}
    return sorted([r for r in shipped if int(r["seed"]) not in seeds] + new,
                  key=lambda r: int(r["seed"]))


def main(argv=None) -> int:
    parser = OneLineParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", type=folder_path, required=True,
                        help="the --out folder of lopal-train-rlpd --seeds")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--ship", action="store_true", help=f"merge into {SHIPPED.name}")
    where.add_argument("--ship-to", type=Path, metavar="PATH", help="merge into PATH")
    args = parser.parse_args(argv)
    if not (args.run / "leaderboard.csv").is_file():
        parser.error(f"--run: {args.run} holds no leaderboard.csv (is it a --seeds folder?)")
    new = seed_rows(args.run)
    if not new:
        parser.error(f"--run: no seed in {args.run} reached a penalty-free lap")
    path = args.ship_to or (SHIPPED if args.ship else None)
    if path is None:
        for row in new:
            print({k: row[k] for k in COLUMNS[:5]})
        return 0

    def write(to: Path, _command: str) -> int:  # each row carries its seed's own command
        rows = merged(read_rows(to) if to.exists() else [], new)
        write_csv(to, rows, COLUMNS)
        return len(rows)

    figure = args.run / "seeds.png"
    ship_result("python scripts/rlpd_seeds_table.py",
                argv if argv is not None else sys.argv[1:], path, write,
                figure=(figure, FIGURE) if path == SHIPPED and figure.is_file() else None)
    return 0


if __name__ == "__main__":
    sys.exit(main())
