"""``lopal-replay``: a video (mp4) of recorded demonstrations, penalised stretches in red.

Examples::

    lopal-replay demos/demo_000.npz --video lap.mp4
    lopal-replay demos --video all_laps.mp4 --speed 4          # a folder, one after another
    lopal-replay trial_1.npz --still trial_1.png               # only the last frame

Works for ``lopal/CarTrack-v0`` and ``lopal/PipeTrace-v0`` demonstrations (the env id
stored in the file); the track / pipe seed comes from the file's ``meta`` and can be
overridden with ``--env-kwarg``. Needs ``pip install "lopal[video]"``. Files are written
atomically: Ctrl-C, SIGTERM, a full disk or a read-only folder is one line and leaves no
file half-written (:mod:`lopal_envs.cli.faults`).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from lopal_envs.cli.faults import one_line_faults

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    from lopal_envs.cli.arguments import OneLineParser, key_value
    from lopal_envs.render_details import DETAILS

    parser = OneLineParser(
        prog="lopal-replay",
        description="Render recorded demonstrations (a .npz file or a folder of them) as "
                    "an mp4 video: the scene, the path so far (red where penalised) and a "
                    "caption (file, time, progress, penalised share).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("source", type=Path, metavar="FILE_OR_DIR",
                        help="a demonstration .npz, or a folder of them (sorted by name)")
    parser.add_argument("--video", type=Path, default=None, help="the .mp4 to write")
    parser.add_argument("--still", type=Path, default=None,
                        help="also (or only) write the first demonstration's last frame as "
                             "this .png")
    parser.add_argument("--fps", type=float, default=25.0, help="video frame rate")
    parser.add_argument("--speed", type=float, default=1.0,
                        help="playback speed (1: real time)")
    parser.add_argument("--detail", choices=DETAILS, default="fast",
                        help="the pipe's frames: 'fast' draws the robot's collision meshes "
                             "over a scene drawn once, 'full' its visual meshes every frame "
                             "(~7x a frame's cost; the car has one detail)")
    parser.add_argument("--env-kwarg", type=key_value, action="append", default=[],
                        metavar="KEY=VALUE",
                        help="env kwarg overriding the file's meta (e.g. track=7, pipe=0)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace existing --video / --still files")
    return parser


def _check(parser, args) -> list[Path]:
    if args.video is None and args.still is None:
        parser.error("nothing to write: give --video OUT.mp4 and/or --still OUT.png")
    for option, path, suffix in (("--video", args.video, ".mp4"),
                                 ("--still", args.still, ".png")):
        if path is None:
            continue
        if path.suffix.lower() != suffix:
            parser.error(f"{option} must end in {suffix}, got {path}")
        if path.is_dir():
            parser.error(f"{option} {path} is a folder")
        if path.exists() and not args.overwrite:
            parser.error(f"{option} {path} exists; pass --overwrite")
    if not (math.isfinite(args.fps) and 0 < args.fps <= 120):
        parser.error(f"--fps must lie in (0, 120], got {args.fps}")
    if not (math.isfinite(args.speed) and 0 < args.speed <= 100):
        parser.error(f"--speed must lie in (0, 100], got {args.speed}")
    if not args.source.exists():
        parser.error(f"{args.source} does not exist")
    if args.source.is_dir():
        paths = sorted(args.source.glob("*.npz"))
        if not paths:
            parser.error(f"{args.source} holds no .npz demonstration")
        return paths
    return [args.source]


@one_line_faults("lopal-replay")
def main(argv=None) -> int:
    """Entry point of ``lopal-replay``; returns the exit status."""
    parser = _parser()
    args = parser.parse_args(argv)
    paths = _check(parser, args)

    from gymnasium.error import DependencyNotInstalled

    from lopal import Demonstration, DemonstrationError
    from lopal_envs.video import VideoError, replay_video

    try:
        demos = [Demonstration.load(p) for p in paths]
    except DemonstrationError as exc:
        print(f"lopal-replay: error: {exc}", file=sys.stderr)
        return 1
    try:
        frames = replay_video(demos, args.video, env_kwargs=dict(args.env_kwarg),
                              fps=args.fps, speed=args.speed, titles=[p.name for p in paths],
                              still=args.still, detail=args.detail)
    except (ValueError, TypeError, VideoError, DependencyNotInstalled) as exc:
        print(f"lopal-replay: error: {exc}", file=sys.stderr)
        return 1
    written = [str(p) for p in (args.video, args.still) if p is not None]
    print(f"{' and '.join(written)}: {len(demos)} demonstration(s), {frames} frames")
    return 0


if __name__ == "__main__":
    sys.exit(main())
