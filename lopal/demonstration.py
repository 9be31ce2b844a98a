"""Demonstrations and generated references: the data that flows through LOPAL.

A :class:`Demonstration` is one recorded episode. Only ``poses`` and ``penalties`` are
required, so that a user's own robot recording with nothing else can be learnt from;
the other fields follow Gymnasium / Minari conventions (``observations`` is one longer
than ``actions``). Files are ``.npz`` archives read with ``allow_pickle=False``; the
free-form ``meta`` dict is stored as a JSON string.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from lopal.atomic import atomic_write

__all__ = [
    "SAMPLE_FIELDS",
    "Demonstration",
    "DemonstrationError",
    "Reference",
    "load_demos",
    "save_demos",
]

FORMAT_VERSION = 1
#: A demonstration's per-sample arrays (one row per pose), the required two first.
SAMPLE_FIELDS = ("poses", "penalties", "quality", "actions", "observations", "rewards")


class DemonstrationError(ValueError):
    """A demonstration (in memory or on disk) is malformed; the message names the field."""


def _as_float_array(value, name: str, where: str, ndim: int) -> np.ndarray:
    try:
        arr = np.asarray(value)
    except Exception as exc:  # ragged lists and the like
        raise DemonstrationError(f"{where}: field '{name}' is not an array ({exc})") from exc
    if arr.dtype == object or not (
        np.issubdtype(arr.dtype, np.floating)
        or np.issubdtype(arr.dtype, np.integer)
        or np.issubdtype(arr.dtype, np.bool_)
    ):
        raise DemonstrationError(
            f"{where}: field '{name}' must be numeric, got dtype {arr.dtype}"
        )
    arr = arr.astype(np.float64, copy=False)
    if arr.ndim != ndim:
        raise DemonstrationError(
            f"{where}: field '{name}' must have {ndim} dimension(s), got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        bad = int(np.argwhere(~np.isfinite(arr))[0][0])
        raise DemonstrationError(
            f"{where}: field '{name}' contains NaN or inf (first at index {bad})"
        )
    return arr


@dataclass
class Demonstration:
    """One demonstrated episode.

    Parameters
    ----------
    poses : ndarray, shape (N, d)
        The pose the LfD methods learn (car ``[x, y]``; arm ``[x, y, z, rx, ry, rz]``
        with a rotation vector).
    penalties : ndarray, shape (N,)
        Per-sample penalty ``p`` in [0, 1] (binary or continuous, Sec. II-A).
    actions : ndarray, shape (N, a), optional
    observations : ndarray, shape (N + 1, o), optional
        Observation before each action plus the final one.
    rewards : ndarray, shape (N,), optional
    terminated, truncated : bool
    dt : float, optional
        Control period in seconds.
    env_id : str, optional
    meta : dict
        JSON-serialisable information (demonstrator, seed, track, ...).
    quality : ndarray, shape (N,), optional
        Per-sample continuous quality in [0, 1] (1 = perfect; the envs'
        ``info["quality"]``), beside the penalty; ``fit(...,
        performance_source="quality")`` learns from ``p = 1 - quality``. Files written
        without it load with None.
    source : str, optional
        Where the demo was read from (set by :meth:`load`; not stored in the file), so
        that errors found later (a degenerate demo in a set) can name the file.
    """

    poses: np.ndarray
    penalties: np.ndarray
    actions: np.ndarray | None = None
    observations: np.ndarray | None = None
    rewards: np.ndarray | None = None
    terminated: bool = False
    truncated: bool = False
    dt: float | None = None
    env_id: str | None = None
    meta: dict = field(default_factory=dict)
    # last but ``source``: positional construction keeps its order from before
    quality: np.ndarray | None = None
    source: str | None = field(default=None, compare=False)

    def __post_init__(self):
        self.validate()

    def __len__(self) -> int:
        return int(self.poses.shape[0])

    def validate(self, where: str = "Demonstration") -> "Demonstration":
        """Check shapes, dtypes and finiteness; convert arrays to float64.

        Raises
        ------
        DemonstrationError
            Naming ``where`` (e.g. the file) and the offending field.
        """
        self.poses = _as_float_array(self.poses, "poses", where, 2)
        n = self.poses.shape[0]
        if n == 0:
            raise DemonstrationError(f"{where}: field 'poses' is empty")
        if self.poses.shape[1] == 0:
            raise DemonstrationError(f"{where}: field 'poses' has zero pose dimensions")
        self.penalties = _as_float_array(self.penalties, "penalties", where, 1)
        if self.penalties.shape[0] != n:
            raise DemonstrationError(
                f"{where}: field 'penalties' has length {self.penalties.shape[0]}, "
                f"expected {n} (one per pose)"
            )
        if np.any(self.penalties < 0) or np.any(self.penalties > 1):
            raise DemonstrationError(f"{where}: field 'penalties' must lie in [0, 1]")
        if self.quality is not None:
            self.quality = _as_float_array(self.quality, "quality", where, 1)
            if self.quality.shape[0] != n:
                raise DemonstrationError(
                    f"{where}: field 'quality' has length {self.quality.shape[0]}, "
                    f"expected {n} (one per pose)")
            if np.any(self.quality < 0) or np.any(self.quality > 1):
                raise DemonstrationError(f"{where}: field 'quality' must lie in [0, 1]")
        if self.actions is not None:
            self.actions = _as_float_array(self.actions, "actions", where, 2)
            if self.actions.shape[0] != n:
                raise DemonstrationError(
                    f"{where}: field 'actions' has length {self.actions.shape[0]}, expected {n}"
                )
        if self.observations is not None:
            self.observations = _as_float_array(self.observations, "observations", where, 2)
            if self.observations.shape[0] != n + 1:
                raise DemonstrationError(
                    f"{where}: field 'observations' has length {self.observations.shape[0]}, "
                    f"expected {n + 1} (N + 1, the final observation included)"
                )
        if self.rewards is not None:
            self.rewards = _as_float_array(self.rewards, "rewards", where, 1)
            if self.rewards.shape[0] != n:
                raise DemonstrationError(
                    f"{where}: field 'rewards' has length {self.rewards.shape[0]}, expected {n}"
                )
        if self.dt is not None:
            self.dt = float(self.dt)
            if not np.isfinite(self.dt) or self.dt <= 0:
                raise DemonstrationError(f"{where}: field 'dt' must be a positive number")
        self.terminated = bool(self.terminated)
        self.truncated = bool(self.truncated)
        if self.env_id is not None and not isinstance(self.env_id, str):
            raise DemonstrationError(f"{where}: field 'env_id' must be a string")
        if not isinstance(self.meta, dict):
            raise DemonstrationError(f"{where}: field 'meta' must be a dict")
        return self

    # ------------------------------------------------------------------ I/O
    def save(self, path: str | os.PathLike) -> Path:
        """Write to ``path`` (``.npz``) atomically: a killed write never leaves a torn file."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_suffix(".npz")
        arrays: dict[str, Any] = {
            "format_version": np.int64(FORMAT_VERSION),
            "poses": self.poses,
            "penalties": self.penalties,
            "terminated": np.bool_(self.terminated),
            "truncated": np.bool_(self.truncated),
            "meta": np.str_(json.dumps(self.meta, sort_keys=True)),
        }
        for name in SAMPLE_FIELDS[2:]:
            value = getattr(self, name)
            if value is not None:
                arrays[name] = value
        if self.dt is not None:
            arrays["dt"] = np.float64(self.dt)
        if self.env_id is not None:
            arrays["env_id"] = np.str_(self.env_id)
        with atomic_write(path) as fh:
            np.savez_compressed(fh, **arrays)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Demonstration":
        """Read a ``.npz`` written by :meth:`save` (``allow_pickle=False``).

        Raises
        ------
        DemonstrationError
            If the file is unreadable (a dangling link, a ``.npy`` renamed), written by
            another ``format_version``, or a field is missing, of the wrong dtype or
            shape (``dt``, ``terminated``... must be single values), or not finite; the
            message names the file and the field.
        FileNotFoundError
            If ``path`` does not exist.
        """
        where = str(path)
        if Path(path).is_symlink() and not Path(path).exists():
            raise DemonstrationError(f"{where}: a symbolic link to a missing file "
                                     f"({os.readlink(path)})")
        try:
            with open(path, "rb") as fh:
                magic = fh.read(6)
        except FileNotFoundError:
            raise
        except OSError as exc:
            raise DemonstrationError(f"{where}: not a readable .npz archive ({exc})") from exc
        if not magic:
            raise DemonstrationError(f"{where}: an empty file, not a .npz archive")
        if not magic.startswith((b"PK", b"\x93NUMPY")):
            # np.load would take it for a pickle and suggest allow_pickle=True: never here
            raise DemonstrationError(f"{where}: not a .npz archive (it starts with "
                                     f"{magic!r}, not a zip's or a .npy's header)")
        try:
            archive = np.load(path, allow_pickle=False)
        except Exception as exc:
            raise DemonstrationError(f"{where}: not a readable .npz archive ({exc})") from exc
        if not isinstance(archive, np.lib.npyio.NpzFile):  # a .npy under another name
            raise DemonstrationError(f"{where}: a single array (.npy), not a .npz archive "
                                     "of named fields")
        with archive:
            try:
                files = set(archive.files)
            except Exception as exc:
                raise DemonstrationError(f"{where}: corrupt archive ({exc})") from exc

            def get(name, required=False):
                if name not in files:
                    if required:
                        raise DemonstrationError(f"{where}: missing required field '{name}'")
                    return None
                try:
                    return archive[name]
                except ValueError as exc:  # object arrays need pickle: refuse them
                    raise DemonstrationError(
                        f"{where}: field '{name}' is not a plain array ({exc})"
                    ) from exc
                except Exception as exc:
                    raise DemonstrationError(
                        f"{where}: field '{name}' is corrupt ({exc})"
                    ) from exc

            def scalar(name, kind):
                value = get(name)
                if value is None:
                    return None
                if value.ndim != 0 or value.dtype.kind not in kind:
                    raise DemonstrationError(
                        f"{where}: field '{name}' must be a single value, got an array of "
                        f"shape {value.shape} and dtype {value.dtype}")
                return value[()]

            version = scalar("format_version", "iu")
            if version is not None and int(version) != FORMAT_VERSION:
                raise DemonstrationError(
                    f"{where}: format_version {int(version)}, this lopal reads version "
                    f"{FORMAT_VERSION}")
            meta_raw = scalar("meta", "U")
            meta = {}
            if meta_raw is not None:
                try:
                    meta = json.loads(str(meta_raw))
                except json.JSONDecodeError as exc:
                    raise DemonstrationError(f"{where}: field 'meta' is not JSON ({exc})") from exc
            dt = scalar("dt", "fiu")
            env_id = scalar("env_id", "U")
            demo = cls.__new__(cls)
            demo.poses = get("poses", required=True)
            demo.penalties = get("penalties", required=True)
            demo.quality = get("quality")
            demo.actions = get("actions")
            demo.observations = get("observations")
            demo.rewards = get("rewards")
            terminated, truncated = scalar("terminated", "biu"), scalar("truncated", "biu")
            demo.terminated = bool(terminated) if terminated is not None else False
            demo.truncated = bool(truncated) if truncated is not None else False
            demo.dt = float(dt) if dt is not None else None
            demo.env_id = str(env_id) if env_id is not None else None
            demo.meta = meta
            demo.source = where
        return demo.validate(where)


@dataclass
class Reference:
    """A generated reference motion of length M.

    Parameters
    ----------
    phase : ndarray, shape (M,)
        Reference phase, linearly increasing from 0 to 1.
    poses : ndarray, shape (M, d)
    performance : ndarray, shape (M,)
        ``l_ref`` of eq. 2 (mean + 2 std; may exceed 1, clip where a value in [0, 1]
        is needed). Methods that encode no performance set it to ones.
    twist : ndarray, shape (M, d)
        Reference velocity per unit *time* (linear velocity, angular velocity for
        rotation-vector components).
    """

    phase: np.ndarray
    poses: np.ndarray
    performance: np.ndarray
    twist: np.ndarray

    def __post_init__(self):
        self.phase = _as_float_array(self.phase, "phase", "Reference", 1)
        self.poses = _as_float_array(self.poses, "poses", "Reference", 2)
        self.performance = _as_float_array(self.performance, "performance", "Reference", 1)
        self.twist = _as_float_array(self.twist, "twist", "Reference", 2)
        m = self.phase.shape[0]
        if m < 2:
            raise DemonstrationError("Reference: needs at least 2 points")
        for name in ("poses", "performance", "twist"):
            if getattr(self, name).shape[0] != m:
                raise DemonstrationError(f"Reference: field '{name}' must have length {m}")
        if self.twist.shape != self.poses.shape:
            raise DemonstrationError("Reference: 'twist' must have the shape of 'poses'")

    def __len__(self) -> int:
        return int(self.phase.shape[0])


def save_demos(demos: Iterable[Demonstration], directory: str | os.PathLike,
               prefix: str = "demo") -> list[Path]:
    """Save demonstrations as ``directory/{prefix}_{i:03d}.npz``; returns the paths."""
    directory = Path(directory)
    return [d.save(directory / f"{prefix}_{i:03d}.npz") for i, d in enumerate(demos)]


def load_demos(source: str | os.PathLike | Iterable[str | os.PathLike]) -> list[Demonstration]:
    """Load demonstrations from a directory of ``.npz`` files (sorted) or a list of paths.

    Raises
    ------
    DemonstrationError
        If a directory holds no ``.npz`` file, or a file is malformed.
    """
    if isinstance(source, (str, os.PathLike)):
        source = Path(source)
        if source.is_dir():
            paths = sorted(source.glob("*.npz"))
            if not paths:
                raise DemonstrationError(f"{source}: directory holds no .npz demonstration")
        else:
            paths = [source]
    else:
        paths = [Path(p) for p in source]
    return [Demonstration.load(p) for p in paths]
