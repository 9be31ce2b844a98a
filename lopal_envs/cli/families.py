"""``python -m lopal_envs.cli.families FAMILY [--seed S] [--n-demos N] --out DIR
[--minari DATASET_ID]``: an imperfection family's demo set as ``.npz`` demonstrations
and / or a Minari dataset (:mod:`lopal_envs.experiments.imperfection.families`).

Every argument is checked before anything is generated or written: a bad one is one line
on stderr (exit status 2); Ctrl-C, SIGTERM, a full disk are one line too
(:mod:`lopal_envs.cli.faults`).
"""

from __future__ import annotations

import importlib.util
import json
import sys

from lopal import save_demos
from lopal_envs.cli.arguments import (
    OneLineParser,
    check_output_folder,
    folder_path,
    nonnegative_int,
    one_line,
    positive_int,
)
from lopal_envs.cli.faults import one_line_faults
from lopal_envs.experiments.imperfection.families import FAMILIES, export_family_minari, generate

__all__ = ["main"]

PROG = "python -m lopal_envs.cli.families"


def _parser():
    parser = OneLineParser(prog=PROG, description="Save an imperfection family's demo set as "
                           ".npz demonstrations (lopal-evaluate --demos DIR) and / or as a "
                           "Minari dataset.")
    parser.add_argument("family", choices=list(FAMILIES))
    parser.add_argument("--seed", type=nonnegative_int, default=0)
    parser.add_argument("--n-demos", type=positive_int, default=5)
    parser.add_argument("--out", type=folder_path, default=None,
                        help="folder for the .npz demonstrations")
    parser.add_argument("--minari", metavar="DATASET_ID", default=None,
                        help="write a Minari dataset of this id, e.g. lopal/car-skill-s0-v0 "
                             "(observations: poses; actions: their finite differences / dt)")
    parser.add_argument("--root", type=folder_path, default=None,
                        help="Minari datasets folder (default: $MINARI_DATASETS_PATH or "
                             "~/.minari/datasets)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace an existing Minari dataset of that id")
    return parser


def _check_arguments(parser, args) -> None:
    """Every argument before anything is generated or written (one line, exit 2)."""
    if args.out is None and args.minari is None:
        parser.error("give --out DIR, --minari DATASET_ID or both")
    if args.out is not None:
        check_output_folder(parser, args.out)
    if args.minari is not None:
        if importlib.util.find_spec("minari") is None:
            parser.error('--minari needs minari: pip install -e ".[datasets]"')
        from lopal_envs.cli.export_minari import check_dataset_id

        check_dataset_id(parser, args.minari)
        if args.root is not None:
            check_output_folder(parser, args.root, option="--root")


def main(argv=None) -> int:
    """``python -m lopal_envs.cli.families FAMILY --out DIR [--minari DATASET_ID]``: save a family's demo set as ``.npz`` demonstrations
    (``lopal-evaluate --demos DIR``) and / or a Minari dataset; returns the exit status."""
    return one_line_faults(PROG, interrupted="no partial dataset is left")(_main)(argv)


def _main(argv) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    _check_arguments(parser, args)
    f = FAMILIES[args.family]
    if args.minari is not None:  # first: a refused dataset leaves --out untouched
        from lopal_envs.datasets import DatasetExportError

        try:
            dataset = export_family_minari(args.family, args.seed, args.minari,
                                           args.n_demos, datasets_root=args.root,
                                           overwrite=args.overwrite)
        except DatasetExportError as exc:
            print(f"{PROG}: error: {one_line(exc)}", file=sys.stderr)
            return 1
        print(f"wrote Minari dataset '{args.minari}': {dataset.total_episodes} episodes, "
              f"{dataset.total_steps} steps (poses of {f.env_id} {json.dumps(f.env_kwargs)}, not "
              f"driven) to {dataset.storage.data_path.parent}")
    if args.out is not None:
        paths = save_demos(generate(args.family, args.seed, args.n_demos), args.out)
        kwargs = " ".join(f"--env-kwarg {k}={v}" for k, v in f.env_kwargs.items())
        print(f"wrote {len(paths)} demos to {args.out}; evaluate with: lopal-evaluate --env "
              f"{f.env_id} {kwargs} --demos {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
