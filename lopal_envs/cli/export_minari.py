"""``lopal-export-minari``: write a demonstration folder as a Minari dataset.

Examples::

    lopal-export-minari --shipped lopal/CarTrack-v0 lopal/car-default-v0
    lopal-export-minari my_laps lopal/car-my-laps-v0 --root datasets --overwrite
    MINARI_DATASETS_PATH=datasets python -c \\
        "import minari; print(minari.load_dataset('lopal/car-my-laps-v0'))"

See :func:`lopal_envs.datasets.export_minari` for what is stored where.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from lopal_envs.cli.arguments import OneLineParser

__all__ = ["main"]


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


def main(argv=None) -> int:
    """Entry point of ``lopal-export-minari``; returns the exit status."""
    parser = _parser()
    args = parser.parse_args(argv)
    if (args.source is None) == (args.shipped is None):
        parser.error("give a demonstration folder or --shipped ENV_ID (one of them)")
    env_kwargs = None
    if args.env_kwargs is not None:
        try:
            env_kwargs = json.loads(args.env_kwargs)
        except json.JSONDecodeError as exc:
            parser.error(f"--env-kwargs is not JSON: {exc}")
        if not isinstance(env_kwargs, dict):
            parser.error(f"--env-kwargs must be a JSON object, got {args.env_kwargs}")

    import lopal_envs
    from lopal import DemonstrationError
    from lopal_envs.datasets import DatasetExportError, export_minari

    if args.shipped is not None:
        try:
            source = lopal_envs.default_demos_dir(args.shipped)
        except KeyError as exc:
            parser.error(f"--shipped: {exc.args[0]}")
    else:
        source = args.source
        if not source.exists():
            parser.error(f"{source}: no such folder or file")
    try:
        dataset = export_minari(source, args.dataset_id, env_kwargs=env_kwargs,
                                datasets_root=args.root, overwrite=args.overwrite,
                                description=args.description, author=args.author,
                                author_email=args.author_email)
    except (DemonstrationError, DatasetExportError, ImportError) as exc:
        print(f"lopal-export-minari: error: {exc}", file=sys.stderr)
        return 1
    except ValueError as exc:  # Minari's own refusals (a malformed dataset id, say)
        print(f"lopal-export-minari: error: {exc}", file=sys.stderr)
        return 1
    path = dataset.storage.data_path.parent
    print(f"wrote Minari dataset '{args.dataset_id}': {dataset.total_episodes} episodes, "
          f"{dataset.total_steps} steps of {dataset.env_spec.id} "
          f"{json.dumps(dataset.env_spec.kwargs)} to {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
