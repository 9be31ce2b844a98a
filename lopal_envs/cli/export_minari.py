"""``lopal-export-minari``: write a demonstration folder as a Minari dataset.

Examples::

    lopal-export-minari --shipped lopal/CarTrack-v0 lopal/car-default-v0
    lopal-export-minari my_laps lopal/car-my-laps-v0 --root datasets --overwrite
    MINARI_DATASETS_PATH=datasets python -c \\
        "import minari; print(minari.load_dataset('lopal/car-my-laps-v0'))"

See :func:`lopal_envs.datasets.export_minari` for what is stored where. The dataset
id, ``--root``, the files, their env and ``--env-kwargs`` are checked before anything
is written: a bad one is one line (exit status 2).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
from pathlib import Path

from lopal_envs.cli.arguments import OneLineParser, check_env, check_output_folder, one_line
from lopal_envs.cli.faults import one_line_faults

__all__ = ["check_dataset_id", "main"]


def _parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="lopal-export-minari",
        description="Write lopal demonstrations (.npz files of a folder) as a Minari dataset "
                    "that minari.load_dataset reads and recover_environment() rebuilds.")
    parser.add_argument("source", nargs="?", type=Path,
                        help="folder of .npz demonstrations (or use --shipped)")
    parser.add_argument("dataset_id",
                        help="Minari id, (namespace/)(env_name/)name-v<version>, "
                             "e.g. lopal/car-default-v0")
    parser.add_argument("--shipped", metavar="ENV_ID", default=None,
                        help="export the shipped demonstrations of this env id instead")
    parser.add_argument("--root", type=Path, default=None,
                        help="Minari datasets folder (default: $MINARI_DATASETS_PATH or "
                             "~/.minari/datasets)")
    parser.add_argument("--env-kwargs", default=None,
                        help="JSON object of gym.make kwargs set on every episode")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace an existing dataset of that id")
    parser.add_argument("--description", default=None)
    parser.add_argument("--author", default="LOPAL toolkit")
    parser.add_argument("--author-email", default="n/a")
    return parser


def _env_kwargs(parser, text: str | None) -> dict | None:
    if text is None:
        return None
    try:
        env_kwargs = json.loads(text)
    except json.JSONDecodeError as exc:
        parser.error(f"--env-kwargs is not JSON: {exc}")
    if not isinstance(env_kwargs, dict):
        parser.error(f"--env-kwargs must be a JSON object, got {text}")
    return env_kwargs


def check_dataset_id(parser, dataset_id: str) -> None:
    """Minari's own pattern, with the version it requires (one line, exit status 2)."""
    from lopal_envs import datasets

    try:
        datasets.check_dataset_id(dataset_id)
    except datasets.DatasetExportError as exc:
        parser.error(str(exc))


def _source(parser, args) -> Path:
    import lopal_envs

    if args.shipped is not None:
        try:
            return lopal_envs.default_demos_dir(args.shipped)
        except KeyError as exc:
            parser.error(f"--shipped: {exc.args[0]}")
    if not args.source.exists():
        parser.error(f"{args.source}: no such folder or file")
    return args.source


def _check_demos(parser, source: Path, env_kwargs: dict | None) -> None:
    """The files, their env and the kwargs, as the export will use them (one line)."""
    import lopal
    from lopal_envs.demo_checks import check_demos_for_env

    try:
        demos = lopal.load_demos(source)
    except lopal.DemonstrationError as exc:
        parser.error(one_line(exc))
    env_ids = sorted({d.env_id for d in demos if d.env_id is not None})
    if len(env_ids) == 1:  # none or several: export_minari names the problem
        check_env(parser, env_ids[0], env_kwargs or {}, option="--env-kwargs")
        try:
            check_demos_for_env(demos, env_ids[0], env_kwargs)
        except lopal.DemonstrationError as exc:
            parser.error(one_line(exc))


@one_line_faults("lopal-export-minari", interrupted="no partial dataset is left")
def main(argv=None) -> int:
    """Entry point of ``lopal-export-minari``; returns the exit status."""
    parser = _parser()
    args = parser.parse_args(argv)
    if (args.source is None) == (args.shipped is None):
        parser.error("give a demonstration folder or --shipped ENV_ID (one of them)")
    env_kwargs = _env_kwargs(parser, args.env_kwargs)
    if importlib.util.find_spec("minari") is None:
        parser.error('Minari export needs minari: pip install -e ".[datasets]"')
    check_dataset_id(parser, args.dataset_id)
    if args.root is not None:
        check_output_folder(parser, args.root, option="--root")
    source = _source(parser, args)
    _check_demos(parser, source, env_kwargs)

    from lopal import DemonstrationError
    from lopal_envs.datasets import DatasetExportError, export_minari

    try:
        dataset = export_minari(source, args.dataset_id, env_kwargs=env_kwargs,
                                datasets_root=args.root, overwrite=args.overwrite,
                                description=args.description, author=args.author,
                                author_email=args.author_email)
    except (DemonstrationError, DatasetExportError, ValueError) as exc:
        # ValueError: Minari's own refusals
        print(f"lopal-export-minari: error: {one_line(exc)}", file=sys.stderr)
        return 1
    path = dataset.storage.data_path.parent
    print(f"wrote Minari dataset '{args.dataset_id}': {dataset.total_episodes} episodes, "
          f"{dataset.total_steps} steps of {dataset.env_spec.id} "
          f"{json.dumps(dataset.env_spec.kwargs)} to {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
