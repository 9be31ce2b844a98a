"""Demonstration folders as Minari datasets (``lopal-export-minari``).

:func:`export_minari` writes the shipped demonstration sets, or any folder recorded with
this toolkit, as a `Minari <https://minari.farama.org>`_ dataset that
``minari.load_dataset`` reads back and ``recover_environment()`` rebuilds:

- the dataset's env spec is ``gym.make(env_id, **kwargs)`` with the kwargs every
  episode shares; each episode's own kwargs (the pipe demos' simulated ``user``) are in
  its metadata as JSON, ``episode_env_kwargs(dataset, i)`` reads them back (and
  ``make_episode_env`` makes that env);
- observations and actions are stored in the dtype of the env's spaces (float32);
- ``infos["penalty"]`` and ``infos["pose"]`` hold the Demonstration's per-step penalty
  and pose, N + 1 entries as Minari's infos (entry 0, the reset, is not part of a
  Demonstration: NaN);
- episode metadata also holds ``lopal_meta`` (the Demonstration's ``meta`` as JSON),
  ``source`` (the file name) and ``dt``.

What a Minari dataset cannot express is refused with :class:`DatasetExportError`, before
anything is written: kwargs that are not JSON (a custom ``track=`` centerline array),
episodes whose kwargs give them different observation or action spaces (two tracks),
episodes of different envs. Minari is an optional dependency (``pip install
"lopal[datasets]"``).

:func:`export_pose_minari` writes demonstrations that hold poses and penalties only
(the imperfection families': nothing was driven in an env) with the pose as the
observation and its finite difference as the action.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import warnings
from pathlib import Path

import numpy as np

__all__ = ["POSE_ACTIONS", "DatasetExportError", "check_dataset_id", "episode_env_kwargs", "export_minari",
           "export_pose_minari", "make_episode_env"]


class DatasetExportError(ValueError):
    """The demonstrations cannot be written as one Minari dataset (the message says why)."""


def _import_minari():
    try:
        import minari
    except ImportError as exc:
        raise ImportError('Minari export needs minari: pip install "lopal[datasets]"') from exc
    return minari


def check_dataset_id(dataset_id: str) -> None:
    """Refuse (:class:`DatasetExportError`) an id that is not Minari's
    ``(namespace/)(env_name/)name-v<version>`` with its version (Minari's own parser
    fails with a TypeError on a missing one)."""
    from minari.dataset.minari_dataset import DATASET_ID_RE

    match = DATASET_ID_RE.fullmatch(dataset_id)
    if match is None or match.group("version") is None:
        raise DatasetExportError(f"dataset id '{dataset_id}': expected "
                                 "(namespace/)name-v<version>, e.g. lopal/car-default-v0")


@contextlib.contextmanager
def _datasets_root(root):
    """Minari finds its datasets through MINARI_DATASETS_PATH (or ~/.minari/datasets)."""
    if root is None:
        yield
        return
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(Path(root).resolve())
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def _episode_kwargs(demo, name: str, override: dict) -> dict:
    meta = demo.meta
    if "env_kwargs" in meta:
        kwargs = meta["env_kwargs"]
        if kwargs is None:
            raise DatasetExportError(
                f"{name}: was recorded with gym.make kwargs that are not JSON (a custom "
                "track= centerline array?); a Minari env spec holds only JSON kwargs")
    elif isinstance(meta.get("track"), int) and not isinstance(meta.get("track"), bool):
        kwargs = {"track": meta["track"]}  # car demos recorded before env_kwargs was kept
    elif meta.get("track") == "custom":
        raise DatasetExportError(f"{name}: drives a custom track= centerline, which a "
                                 "Minari env spec (JSON kwargs) cannot hold")
    else:
        kwargs = {}
    kwargs = {**kwargs, **override}
    try:
        if json.loads(json.dumps(kwargs)) != kwargs:
            raise TypeError
    except (TypeError, ValueError):
        raise DatasetExportError(f"{name}: env kwargs {kwargs!r} are not JSON; a Minari env "
                                 "spec holds only JSON kwargs") from None
    return kwargs


def _check_fields(demo, name: str):
    from lopal import DemonstrationError

    for field in ("observations", "actions", "rewards"):
        if getattr(demo, field) is None:
            family = demo.meta.get("family")
            hint = ("" if family is None else
                    f" (pose-only demos of the imperfection family '{family}': python -m "
                    f"lopal_envs.cli.families {family} --seed "
                    f"{demo.meta.get('seed', 0)} --minari ID writes them)")
            raise DemonstrationError(f"{name}: field '{field}' is missing; a Minari episode "
                                     f"needs observations, actions and rewards{hint}")
    if demo.env_id is None:
        raise DemonstrationError(f"{name}: field 'env_id' is missing; a Minari dataset needs "
                                 "the env that recorded it")


def _space_values(values: np.ndarray, space, what: str, name: str) -> np.ndarray:
    out = values.astype(space.dtype)
    if out.shape[1:] != space.shape:
        raise DatasetExportError(f"{name}: {what} have shape {values.shape[1:]} per step, the "
                                 f"env's space {space.shape}")
    bad = np.flatnonzero(~np.all((out >= space.low) & (out <= space.high), axis=1))
    if len(bad):
        raise DatasetExportError(f"{name}: {what}[{bad[0]}] lies outside the env's space "
                                 "(recorded with other env kwargs?)")
    return out


def export_minari(source, dataset_id: str, *, env_kwargs: dict | None = None,
                  datasets_root=None, overwrite: bool = False, description: str | None = None,
                  author: str = "LOPAL toolkit", author_email: str = "n/a",
                  code_permalink: str = "lopal_envs.datasets.export_minari"):
    """Write demonstrations as a Minari dataset.

    Parameters
    ----------
    source : path-like or list of path-like
        A folder of ``.npz`` demonstrations (sorted by name, as ``lopal.load_demos``), or
        the files.
    dataset_id : str
        Minari id, ``(namespace/)(env_name/)dataset_name-v<version>``, e.g.
        ``"lopal/car-default-v0"``.
    env_kwargs : dict, optional
        Kwargs set on every episode, over what the demonstrations recorded.
    datasets_root : path-like, optional
        Folder of Minari datasets (default: ``MINARI_DATASETS_PATH`` or
        ``~/.minari/datasets``); load with the same root.
    overwrite : bool
        Replace an existing dataset of that id (else ``DatasetExportError``).

    Returns
    -------
    minari.MinariDataset

    Raises
    ------
    DemonstrationError
        A file is unreadable or lacks observations / actions / rewards / env_id.
    DatasetExportError
        What one Minari dataset cannot express (nothing is written then).
    """
    import lopal_envs  # noqa: F401  (registers the env ids)

    _import_minari()
    paths, demos = _read_demos(source)
    names = [p.name for p in paths]
    env_ids = sorted({d.env_id for d in demos})
    if len(env_ids) > 1:
        raise DatasetExportError(f"the demonstrations come from several envs {env_ids}; "
                                 "a Minari dataset holds one")
    env_id = env_ids[0]
    per_episode = [_episode_kwargs(d, n, dict(env_kwargs or {}))
                   for d, n in zip(demos, names, strict=True)]
    spec, obs_space, act_space = _dataset_env(env_id, per_episode)
    buffers, metadata = zip(*(_episode(i, demo, name, kwargs, obs_space, act_space)
                              for i, (demo, name, kwargs)
                              in enumerate(zip(demos, names, per_episode, strict=True))),
                            strict=True)
    demonstrators = sorted({str(d.meta.get("demonstrator", "unknown")) for d in demos})
    return _write_dataset(
        dataset_id, buffers, metadata, datasets_root=datasets_root, overwrite=overwrite,
        env=spec, eval_env=spec, algorithm_name=", ".join(demonstrators), author=author,
        author_email=author_email, code_permalink=code_permalink,
        description=description or (
            f"{len(demos)} demonstrations of {env_id} exported by lopal-export-minari "
            f"from {', '.join(sorted({str(p.parent) for p in paths}))}"),
        requirements=["lopal"], observation_space=obs_space, action_space=act_space)


def _write_dataset(dataset_id: str, buffers, episode_metadata, *, datasets_root, overwrite,
                   dataset_metadata: dict | None = None, **create_kwargs):
    """``minari.create_dataset_from_buffers(dataset_id, buffers, **create_kwargs)`` with
    each episode's metadata and the dataset's extra metadata.

    An existing dataset of that id raises :class:`DatasetExportError` unless
    ``overwrite``; a failure while writing removes the partial dataset.
    """
    minari = _import_minari()
    with _datasets_root(datasets_root):
        from minari.storage.datasets_root_dir import get_dataset_path

        target = get_dataset_path(dataset_id)
        if target.exists():
            if not overwrite:
                raise DatasetExportError(f"a Minari dataset '{dataset_id}' exists in "
                                         f"{target.parent}; pass overwrite=True (--overwrite)")
            shutil.rmtree(target)
        try:
            dataset = minari.create_dataset_from_buffers(dataset_id, list(buffers),
                                                         **create_kwargs)
            dataset.storage.update_episode_metadata(list(episode_metadata),
                                                    range(len(episode_metadata)))
            if dataset_metadata:
                dataset.storage.update_metadata(dataset_metadata)
        except BaseException:
            shutil.rmtree(target, ignore_errors=True)  # nothing partial is left behind
            raise
    return dataset


def _read_demos(source) -> tuple[list[Path], list]:
    """The files of ``source`` (a folder or files) and their demonstrations, checked."""
    from lopal import Demonstration, DemonstrationError

    if isinstance(source, (str, os.PathLike)) and Path(source).is_dir():
        paths = sorted(Path(source).glob("*.npz"))
        if not paths:
            raise DemonstrationError(f"{source}: directory holds no .npz demonstration")
    else:
        paths = [Path(source)] if isinstance(source, (str, os.PathLike)) else [
            Path(p) for p in source]
    demos = [Demonstration.load(p) for p in paths]
    for demo, path in zip(demos, paths, strict=True):
        _check_fields(demo, path.name)
    return paths, demos


def _dataset_env(env_id: str, per_episode: list[dict]) -> tuple:
    """The dataset's env spec and the observation / action spaces every episode shares.

    The spec is made with the kwargs all episodes share; an episode whose own kwargs
    give other spaces raises :class:`DatasetExportError` (one dataset, one pair).
    """
    import gymnasium as gym

    common = {k: v for k, v in per_episode[0].items()
              if all(k in kw and kw[k] == v for kw in per_episode)}
    env = gym.make(env_id, **common)
    spec, obs_space, act_space = env.spec, env.observation_space, env.action_space
    env.close()
    try:
        spec.to_json()
    except Exception as exc:  # gymnasium raises ValueError or TypeError
        raise DatasetExportError(f"the env spec of {env_id} {common} cannot be serialised for "
                                 f"Minari ({exc})") from exc
    for kwargs in {json.dumps(kw, sort_keys=True) for kw in per_episode}:
        kwargs = json.loads(kwargs)
        if kwargs == common:
            continue
        other = gym.make(env_id, **kwargs)
        same = other.observation_space == obs_space and other.action_space == act_space
        other.close()
        if not same:
            raise DatasetExportError(
                f"episodes recorded with {kwargs} have other observation / action spaces than "
                f"with {common}; one Minari dataset has one pair of spaces: export them "
                "separately")
    return spec, obs_space, act_space


def _episode(index: int, demo, name: str, kwargs: dict, obs_space, act_space
             ) -> tuple[object, dict]:
    """Minari's episode buffer of one demonstration, and the episode's metadata.

    Poses and penalties go to the infos (NaN at the reset); an episode the recorder cut
    short (neither terminated nor truncated) is marked truncated.
    """
    from minari.data_collector import EpisodeBuffer

    n = len(demo)
    terminations = np.zeros(n, dtype=bool)
    truncations = np.zeros(n, dtype=bool)
    terminations[-1], truncations[-1] = demo.terminated, demo.truncated
    if not (demo.terminated or demo.truncated):
        truncations[-1] = True
    nan_row = np.full((1, demo.poses.shape[1]), np.nan)
    seed = demo.meta.get("seed")
    buffer = EpisodeBuffer(
        id=index, seed=int(seed) if isinstance(seed, int) else None,
        observations=_space_values(demo.observations, obs_space, "observations", name),
        actions=_space_values(demo.actions, act_space, "actions", name),
        rewards=demo.rewards.tolist(), terminations=terminations.tolist(),
        truncations=truncations.tolist(),
        infos={"pose": np.concatenate([nan_row, demo.poses]),
               "penalty": np.concatenate([[np.nan], demo.penalties])})
    metadata = {"env_kwargs": json.dumps(kwargs, sort_keys=True),
                "lopal_meta": json.dumps(demo.meta, sort_keys=True),
                "source": name, "dt": float(demo.dt or np.nan)}
    return buffer, metadata


#: What the actions of :func:`export_pose_minari` are (its datasets' ``lopal_actions``).
POSE_ACTIONS = ("(poses[n + 1] - poses[n]) / dt: the demonstrated pose velocity by forward "
                "differences of each pose component (for a rotation vector its rate of "
                "change, not the angular velocity), so that observation[n] + dt * action[n] "
                "= observation[n + 1]")


def export_pose_minari(demos, dataset_id: str, *, description: str,
                       dataset_metadata: dict | None = None, eval_env=None,
                       datasets_root=None, overwrite: bool = False,
                       author: str = "LOPAL toolkit", author_email: str = "n/a",
                       code_permalink: str = "lopal_envs.datasets.export_pose_minari"):
    """Write pose-only demonstrations (nothing driven in an env) as a Minari dataset.

    Episode ``i`` of ``N`` poses has ``N - 1`` steps: observations the poses, actions
    their forward differences over the demo's ``dt`` (:data:`POSE_ACTIONS`), rewards
    ``-penalties[1:]`` (the penalty of the pose each action reaches); ``infos["penalty"]``
    and, where the demo has it, ``infos["quality"]`` (``N`` entries); the last step is
    truncated. The spaces are unbounded float64 Boxes of the pose's shape. The dataset
    has no collection env (``recover_environment()`` raises); ``eval_env``, if given,
    is what ``recover_environment(eval_env=True)`` makes. Episode metadata: ``lopal_meta``
    (the demo's ``meta`` as JSON), ``dt`` and ``tier`` (``meta["tier"]``, "" if none).

    Parameters
    ----------
    demos : list of lopal.Demonstration
        ``poses`` (N, d) of one ``d``, ``penalties`` (N,), ``dt``; N >= 2.
    dataset_id : str
    description : str
        The dataset's description (say what the data is and is not).
    dataset_metadata : dict, optional
        Extra JSON metadata of the dataset (keys other than Minari's own).
    eval_env : str or gymnasium.envs.registration.EnvSpec, optional
    datasets_root, overwrite : see :func:`export_minari`

    Returns
    -------
    minari.MinariDataset

    Raises
    ------
    DatasetExportError
        No demos, a demo without ``dt`` or with fewer than 2 samples, poses of several
        shapes, an existing dataset without ``overwrite`` (nothing is written then).
    """
    import gymnasium as gym

    _import_minari()
    check_dataset_id(dataset_id)
    shape = _pose_shape(demos)
    space = gym.spaces.Box(-np.inf, np.inf, shape, np.float64)
    buffers = [_pose_episode(i, demo) for i, demo in enumerate(demos)]
    metadata = [{"lopal_meta": json.dumps(d.meta, sort_keys=True), "dt": float(d.dt),
                 "tier": str(d.meta.get("tier", ""))} for d in demos]
    with warnings.catch_warnings():  # no collection env, on purpose: nothing was driven
        warnings.filterwarnings("ignore", message="env_spec is None", category=UserWarning)
        return _write_dataset(
            dataset_id, buffers, metadata, datasets_root=datasets_root, overwrite=overwrite,
            dataset_metadata={"lopal_actions": POSE_ACTIONS, **(dataset_metadata or {})},
            env=None, eval_env=eval_env, algorithm_name="pose-only demonstrations",
            author=author, author_email=author_email, code_permalink=code_permalink,
            description=description, requirements=["lopal"], observation_space=space,
            action_space=space)


def _pose_shape(demos) -> tuple[int]:
    """The pose shape ``(d,)`` every demo shares; :class:`DatasetExportError` if not."""
    if not demos:
        raise DatasetExportError("no demonstrations to export")
    for i, demo in enumerate(demos):
        if demo.dt is None or len(demo) < 2:
            raise DatasetExportError(f"demonstration {i}: a pose-only episode needs dt and "
                                     f"at least 2 poses (has dt={demo.dt}, {len(demo)} poses)")
    shapes = sorted({d.poses.shape[1:] for d in demos})
    if len(shapes) > 1:
        raise DatasetExportError(f"the demonstrations have poses of shapes {shapes}; a Minari "
                                 "dataset has one observation space")
    return shapes[0]


def _pose_episode(index: int, demo):
    """Minari's episode buffer of a pose-only demonstration (see
    :func:`export_pose_minari`)."""
    from minari.data_collector import EpisodeBuffer

    steps = len(demo) - 1
    infos = {"penalty": np.asarray(demo.penalties, dtype=np.float64)}
    if demo.quality is not None:
        infos["quality"] = np.asarray(demo.quality, dtype=np.float64)
    return EpisodeBuffer(
        id=index, observations=np.asarray(demo.poses, dtype=np.float64),
        actions=np.diff(demo.poses, axis=0) / demo.dt,
        rewards=(-infos["penalty"][1:]).tolist(), terminations=[False] * steps,
        truncations=[False] * (steps - 1) + [True], infos=infos)


def episode_env_kwargs(dataset, index: int) -> dict:
    """The ``gym.make`` kwargs of episode ``index`` of an exported dataset."""
    (meta,) = dataset.storage.get_episode_metadata([index])
    return json.loads(meta["env_kwargs"])


def make_episode_env(dataset, index: int, **kwargs):
    """``gym.make`` the env that recorded episode ``index`` (its own kwargs, e.g. the
    pipe demos' simulated user), over ``kwargs``."""
    import gymnasium as gym

    import lopal_envs  # noqa: F401

    return gym.make(dataset.env_spec.id, **{**episode_env_kwargs(dataset, index), **kwargs})
