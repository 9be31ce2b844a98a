"""Exact, atomic checkpoints of an RLPD run: model, both buffers, every RNG, the env.

A physics env's state mid-episode cannot be serialised in general, but it is a
deterministic function of its ``np_random`` state before ``reset`` and of the actions
since (Gymnasium's ``check_env`` checks exactly that). :class:`EpisodeRecorder` keeps
both, so a resumed run rebuilds the env by replaying the current episode, and checks
that it reaches the observation the model saw before the kill.

Layout of one checkpoint folder (written under a temporary name, fsynced, then renamed,
so a kill never leaves a half-written checkpoint; an exception or an interrupt while
writing removes the temporary folder; ``latest`` names the newest)::

    checkpoints/step_000010000/weights.pt   tensors only: policy, optimizers, temperature
    checkpoints/step_000010000/buffer.npz   online + demo transitions (plain arrays)
    checkpoints/step_000010000/policy.pt    the policy alone (for lopal.fit(..., "rlpd"))
    checkpoints/step_000010000/state.json   the model's counters, RNG states, env replay,
                                            trainer counters
    checkpoints/latest                      "step_000010000"

Nothing in it is unpickled: ``weights.pt`` and ``policy.pt`` load with
``torch.load(weights_only=True)``, ``buffer.npz`` with ``allow_pickle=False``, the rest
is JSON. The model itself is rebuilt from the run's options (``config.json``) and its
state loaded into it, so SB3's ``model.zip`` (which pickles classes and schedules) is
not used. A checkpoint from a file of unknown origin therefore runs no code; it can
still hold any weights.
"""

from __future__ import annotations

import base64
import json
import os
import random
import shutil
from collections import deque
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th

from lopal.atomic import atomic_write
from lopal_baselines.rlpd.options import CheckpointError  # torch-free, for the CLI

__all__ = [
    "CheckpointError",
    "EpisodeRecorder",
    "episode_complete",
    "latest_checkpoint",
    "load_checkpoint",
    "read_checkpoint",
    "remove_stale_temporaries",
    "rng_state",
    "save_checkpoint",
    "set_rng_state",
]

STATE_VERSION = 2  # 1: SB3's model.zip (pickled), lopal 0.2.0
# SB3 attributes that learn() advances and a resumed run must continue from.
_MODEL_COUNTERS = ("num_timesteps", "_n_updates", "_episode_num",
                   "_current_progress_remaining", "_last_obs", "_last_original_obs",
                   "_last_episode_starts")


def episode_complete(info: dict, terminated: bool, success_progress: float = 1.0) -> bool:
    """Whether an episode that ended with ``info`` completed the task.

    As ``lopal-evaluate`` decides it: ``info["is_success"]`` where the env reports it,
    else a true termination at ``progress >= success_progress`` (up to 1e-6).
    """
    if "is_success" in info:
        return bool(info["is_success"])
    return bool(terminated) and float(info["progress"]) >= success_progress - 1e-6


class EpisodeRecorder(gym.Wrapper):
    """Record what is needed to rebuild the current episode, and sum its penalties.

    At the end of every episode the step ``info`` gets ``"lopal_episode"``: a dict with
    ``return``, ``length``, ``penalty`` (sum of ``info["penalty"]``), ``progress``
    (final ``info["progress"]``) and ``complete`` (:func:`episode_complete`).

    Parameters
    ----------
    env : gymnasium.Env
        Its ``info`` carries ``penalty`` and ``progress``; every random part of it
        draws from ``env.unwrapped.np_random``.
    success_progress : float
        Progress at which an episode counts as a completed task.
    """

    def __init__(self, env: gym.Env, success_progress: float = 1.0):
        super().__init__(env)
        self.success_progress = float(success_progress)
        self._reset_args: dict = {}
        self._actions: list[list[float]] = []
        self._return = self._penalty = 0.0
        self._progress = 0.0
        self._last_obs = None

    def reset(self, *, seed=None, options=None):
        self._reset_args = {
            "seed": seed, "options": options,
            "rng": _jsonable(self.env.unwrapped.np_random.bit_generator.state),
        }
        self._actions, self._return, self._penalty = [], 0.0, 0.0
        obs, info = self.env.reset(seed=seed, options=options)
        self._progress = float(info.get("progress", 0.0))
        self._last_obs = obs
        return obs, info

    def step(self, action):
        self._actions.append(np.asarray(action, dtype=np.float64).ravel().tolist())
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._last_obs = obs
        self._return += float(reward)
        self._penalty += float(info["penalty"])
        self._progress = float(info["progress"])
        if terminated or truncated:
            info = dict(info)
            info["lopal_episode"] = {
                "return": self._return, "length": len(self._actions), "penalty": self._penalty,
                "progress": self._progress,
                "complete": episode_complete(info, terminated, self.success_progress),
            }
        return obs, reward, terminated, truncated, info

    def snapshot(self) -> dict:
        """JSON-able record of the current episode (reset arguments, RNG, actions, and the
        current observation to check the replay against)."""
        return {**self._reset_args, "actions": [list(a) for a in self._actions],
                "observation": _jsonable(np.asarray(self._last_obs))}

    def restore(self, snapshot: dict, action_dtype=np.float32):
        """Rebuild the episode of ``snapshot`` by replaying it; returns its observation.

        Raises
        ------
        CheckpointError
            If the replay ends the episode early or reaches another observation: the
            env is not a deterministic function of its seed and the actions.
        """
        self.env.unwrapped.np_random.bit_generator.state = _from_jsonable(snapshot["rng"])
        obs, _ = self.reset(seed=snapshot["seed"], options=snapshot["options"])
        for action in snapshot["actions"]:
            obs, _, terminated, truncated, _ = self.step(np.asarray(action, dtype=action_dtype))
            if terminated or truncated:
                raise CheckpointError("replaying the checkpoint's episode ended it early: "
                                      "the env is not deterministic given its seed")
        if not np.array_equal(np.asarray(obs), _from_jsonable(snapshot["observation"])):
            raise CheckpointError("replaying the checkpoint's episode reached another "
                                  "observation: the env is not deterministic given its seed")
        return obs


def _jsonable(value):
    """numpy containers -> plain JSON values (lossless for ints and floats)."""
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return {"__ndarray__": value.tolist(), "dtype": str(value.dtype)}
    if isinstance(value, np.generic):
        return value.item()
    return value


def _from_jsonable(value):
    if isinstance(value, dict):
        if "__ndarray__" in value:
            return np.array(value["__ndarray__"], dtype=value["dtype"])
        return {k: _from_jsonable(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_from_jsonable(v) for v in value]
    return value


def rng_state(action_space: gym.spaces.Space) -> dict:
    """States of python's, numpy's and torch's global RNGs and of ``action_space``."""
    return {
        "python": _jsonable(random.getstate()),
        "numpy": _jsonable(np.random.get_state()),  # noqa: NPY002 (SB3 samples from it)
        "torch": base64.b64encode(th.get_rng_state().numpy().tobytes()).decode("ascii"),
        "action_space": _jsonable(action_space.np_random.bit_generator.state),
    }


def set_rng_state(state: dict, action_space: gym.spaces.Space) -> None:
    """Inverse of :func:`rng_state`."""
    py = _from_jsonable(state["python"])
    random.setstate((py[0], tuple(py[1]), py[2]))
    np_state = _from_jsonable(state["numpy"])
    np.random.set_state(tuple(np_state))  # noqa: NPY002
    torch_bytes = np.frombuffer(base64.b64decode(state["torch"]), dtype=np.uint8).copy()
    th.set_rng_state(th.from_numpy(torch_bytes))
    action_space.np_random.bit_generator.state = _from_jsonable(state["action_space"])


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _model_state(model) -> dict:
    """The tensors of ``model``'s training state (``torch.load(weights_only=True)``)."""
    return {
        "policy": model.policy.state_dict(),
        "actor_optimizer": model.actor.optimizer.state_dict(),
        "critic_optimizer": model.critic.optimizer.state_dict(),
        "ent_coef_optimizer": None if model.ent_coef_optimizer is None
        else model.ent_coef_optimizer.state_dict(),
        "log_ent_coef": None if model.log_ent_coef is None else model.log_ent_coef.detach(),
    }


def _model_counters(model) -> dict:
    counters = {name: _jsonable(getattr(model, name)) for name in _MODEL_COUNTERS}
    counters["ep_info_buffer"] = None if model.ep_info_buffer is None \
        else _jsonable(list(model.ep_info_buffer))
    counters["ep_success_buffer"] = None if model.ep_success_buffer is None \
        else _jsonable(list(model.ep_success_buffer))
    return counters


def _write_checkpoint(tmp: Path, model, recorder: EpisodeRecorder,
                      trainer_state: dict) -> None:
    from lopal_baselines.rlpd.policies import save_policy

    th.save(_model_state(model), tmp / "weights.pt")
    save_policy(model.policy, tmp / "policy.pt")
    with open(tmp / "buffer.npz", "wb") as fh:
        np.savez(fh, **model.replay_buffer.state_arrays())
    state = {
        "version": STATE_VERSION, "num_timesteps": int(model.num_timesteps),
        "model": _model_counters(model), "rng": rng_state(model.action_space),
        "episode": recorder.snapshot(), "trainer": trainer_state,
    }
    (tmp / "state.json").write_text(json.dumps(state))
    for child in tmp.iterdir():
        with open(child, "rb") as fh:
            os.fsync(fh.fileno())
    _fsync_dir(tmp)


def save_checkpoint(directory: str | os.PathLike, model, recorder: EpisodeRecorder,
                    trainer_state: dict, keep: int = 2) -> Path:
    """Write a checkpoint of ``model`` at ``model.num_timesteps`` atomically.

    Parameters
    ----------
    directory : path-like
        The run's ``checkpoints`` folder.
    model : RLPD
        Its replay buffer must be a ``DemoReplayBuffer``.
    recorder : EpisodeRecorder
        The training env's recorder.
    trainer_state : dict
        JSON-able counters of the caller (next evaluation, episode counts...).
    keep : int
        How many checkpoints to keep (older ones are deleted after the new one is in
        place).

    Returns
    -------
    Path
        The checkpoint folder.

    Raises
    ------
    OSError
        A full disk, a read-only folder: the temporary folder is removed, the previous
        checkpoints and ``latest`` are left as they were.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    name = f"step_{model.num_timesteps:09d}"
    tmp = directory / f".tmp_{name}_{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    try:
        _write_checkpoint(tmp, model, recorder, trainer_state)
        final = directory / name
        if final.exists():  # re-written after a resume from an earlier checkpoint
            shutil.rmtree(final)
        os.replace(tmp, final)
    except BaseException:  # an interrupt too: no half-written folder stays behind
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    with atomic_write(directory / "latest") as fh:
        fh.write(name.encode("ascii"))
    _fsync_dir(directory)
    steps = sorted(p for p in directory.glob("step_*") if p.is_dir())
    for old in steps[:-keep] if keep > 0 else []:
        if old.name != name:
            shutil.rmtree(old, ignore_errors=True)
    return final


def remove_stale_temporaries(directory: str | os.PathLike) -> list[Path]:
    """Delete the ``.tmp_*`` folders that killed runs left in ``directory``.

    Only call it while holding the run folder's lock (no other process is writing a
    checkpoint there). Returns the folders removed.
    """
    directory = Path(directory)
    stale = sorted(p for p in directory.glob(".tmp_*") if p.is_dir())
    for path in stale:
        shutil.rmtree(path, ignore_errors=True)
    return stale


def latest_checkpoint(directory: str | os.PathLike) -> Path | None:
    """The folder named by ``directory/latest``, or None if there is no checkpoint yet."""
    directory = Path(directory)
    pointer = directory / "latest"
    if not pointer.exists():
        return None
    path = directory / pointer.read_text().strip()
    if not path.is_dir():
        raise CheckpointError(f"{pointer} names {path.name}, which does not exist")
    return path


def _restore_model(model, weights: dict, counters: dict) -> None:
    model.policy.load_state_dict(weights["policy"])  # in place: the optimizers keep it
    model.actor.optimizer.load_state_dict(weights["actor_optimizer"])
    model.critic.optimizer.load_state_dict(weights["critic_optimizer"])
    if (model.ent_coef_optimizer is None) != (weights["ent_coef_optimizer"] is None):
        raise ValueError("the temperature is learnt in one of the run and the checkpoint")
    if model.ent_coef_optimizer is not None:
        model.ent_coef_optimizer.load_state_dict(weights["ent_coef_optimizer"])
        with th.no_grad():
            model.log_ent_coef.copy_(weights["log_ent_coef"])
    for name in _MODEL_COUNTERS:
        setattr(model, name, _from_jsonable(counters[name]))
    window = model._stats_window_size
    model.ep_info_buffer = None if counters["ep_info_buffer"] is None \
        else deque(_from_jsonable(counters["ep_info_buffer"]), maxlen=window)
    model.ep_success_buffer = None if counters["ep_success_buffer"] is None \
        else deque(_from_jsonable(counters["ep_success_buffer"]), maxlen=window)


def _unreadable(path: Path, exc: Exception) -> CheckpointError:
    # a truncated, corrupt or foreign file: name it, no traceback
    return CheckpointError(f"{path}: cannot read checkpoint ({type(exc).__name__}: "
                           f"{' '.join(str(exc).split())[:300]})")


def read_checkpoint(path: str | os.PathLike) -> dict:
    """Read the files of a checkpoint written by :func:`save_checkpoint`, without a model.

    :func:`~lopal_baselines.rlpd.run.train_run` reads them before it builds the model,
    so that a missing, truncated or foreign checkpoint is refused at once.

    Parameters
    ----------
    path : path-like
        A checkpoint folder.

    Returns
    -------
    dict
        ``path``, ``state`` (``state.json``), ``weights`` (``weights.pt``) and
        ``buffer``: the path of ``buffer.npz``, whose index was read (a truncated file
        is refused here) and which is closed again: its arrays, as large as the replay
        buffer, are read one at a time where :func:`load_checkpoint` restores them.

    Raises
    ------
    CheckpointError
        If a file is missing, corrupt or of another format.
    """
    path = Path(path)
    name = "state.json"  # the file being read, named in the error
    try:
        state = json.loads((path / name).read_text())
        if not isinstance(state, dict) or state.get("version") != STATE_VERSION:
            version = state.get("version") if isinstance(state, dict) else None
            raise CheckpointError(f"{path}: state.json has version {version}, expected "
                                  f"{STATE_VERSION} (checkpoints of lopal 0.2.0 hold "
                                  "pickled SB3 files, which are not loaded)")
        name = "weights.pt"
        weights = th.load(path / name, map_location="cpu", weights_only=True)
        name = "buffer.npz"
        with np.load(path / name, allow_pickle=False):
            pass
    except CheckpointError:
        raise
    except Exception as exc:  # noqa: BLE001  (torch/zip/json raise many types for a bad file)
        raise _unreadable(path / name, exc) from exc
    return {"path": path, "state": state, "weights": weights, "buffer": path / "buffer.npz"}


def load_checkpoint(path: str | os.PathLike | dict, model, recorder: EpisodeRecorder) -> dict:
    """Restore a run written by :func:`save_checkpoint` into a freshly built ``model``.

    Parameters
    ----------
    path : path-like or dict
        A checkpoint folder, or what :func:`read_checkpoint` returned for it.
    model : RLPD
        Built as the run was (same options), with a fresh training env whose (only)
        env is wrapped in ``recorder``; its weights, optimizers, counters, buffers and
        RNGs become the checkpoint's, and the env is brought to the checkpoint's state.
    recorder : EpisodeRecorder

    Returns
    -------
    dict
        The trainer state saved with the checkpoint.

    Raises
    ------
    CheckpointError
        If a file is missing, corrupt or of another format, or does not fit ``model``,
        or replaying the episode does not reproduce the saved observation.
    """
    files = path if isinstance(path, dict) else read_checkpoint(path)
    path, state = files["path"], files["state"]
    try:
        _restore_model(model, files["weights"], state["model"])
        with np.load(files["buffer"], allow_pickle=False) as arrays:
            model.replay_buffer.load_state_arrays(arrays)
    except Exception as exc:  # noqa: BLE001  (a corrupt array, one that does not fit)
        raise _unreadable(path, exc) from exc
    set_rng_state(state["rng"], model.action_space)
    try:
        recorder.restore(state["episode"], action_dtype=model.action_space.dtype)
    except CheckpointError as exc:
        raise CheckpointError(f"{path}: {exc}") from exc
    return state["trainer"]
