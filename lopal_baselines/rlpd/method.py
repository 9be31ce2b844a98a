"""Registry method ``"rlpd"``: a policy trained by ``lopal-train-rlpd``, loaded for evaluation.

``lopal.fit(demos, "rlpd", checkpoint=PATH)`` does not train (RLPD learns online, in
the env, for many episodes; ``lopal-train-rlpd`` does that): it loads the deterministic
actor of a finished or checkpointed run. ``demos`` is not used for learning; it is kept
as ``model.demos`` so that an evaluator can record which set the caller meant. The model
has no ``reference`` (RLPD generates no trajectory); its policy acts on observations
(``action_mode = "raw"``).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from lopal import register_method
from lopal_baselines.rlpd.checkpoint import CheckpointError, latest_checkpoint
from lopal_baselines.rlpd.policies import RLPDPolicy, load_policy

__all__ = ["RLPDModel", "RLPDActor", "fit", "resolve_policy_file"]


def resolve_policy_file(checkpoint: str | os.PathLike) -> Path:
    """Find ``policy.pt`` from a file, a checkpoint folder, a ``checkpoints`` folder or a run.

    Raises
    ------
    CheckpointError
        If none of these holds a policy.
    """
    path = Path(checkpoint)
    if path.is_file():
        return path
    candidates = [path / "policy.pt"]
    for folder in (path / "checkpoints", path):
        if (folder / "latest").exists():
            candidates.append(latest_checkpoint(folder) / "policy.pt")
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise CheckpointError(f"{path}: no RLPD policy there (expected a policy.pt file, a "
                          "checkpoint folder, or a lopal-train-rlpd run folder)")


class RLPDActor:
    """Deterministic RLPD actor with the registry's policy interface.

    Attributes
    ----------
    action_mode : str
        ``"raw"``: :meth:`act` returns an env action.
    speed_scale : float
        1.0 (RLPD encodes no local performance).
    """

    action_mode = "raw"
    speed_scale = 1.0

    def __init__(self, policy: RLPDPolicy):
        self._policy = policy

    def reset(self) -> None:
        """Nothing to reset: the actor is a function of the observation."""

    def act(self, pose, observation) -> np.ndarray:
        """Env action for ``observation``; ``pose`` is ignored (RLPD acts on observations).

        Parameters
        ----------
        pose : ndarray, shape (d,)
        observation : ndarray, shape (o,)

        Returns
        -------
        ndarray, shape (a,)
            Inside the env's action space bounds.
        """
        space = self._policy.observation_space
        obs = np.asarray(observation, dtype=space.dtype)
        if obs.shape != space.shape:
            raise ValueError(f"observation has shape {obs.shape}, the policy expects {space.shape}")
        if not np.all(np.isfinite(obs)):
            raise ValueError("observation contains NaN or inf")
        action, _ = self._policy.predict(obs, deterministic=True)
        return np.asarray(action)


class RLPDModel:
    """What ``lopal.fit(demos, "rlpd", checkpoint=...)`` returns.

    Attributes
    ----------
    method : str
        ``"rlpd"``.
    checkpoint : Path
        The ``policy.pt`` loaded.
    demos : list of Demonstration
        The demonstrations passed to ``fit`` (recorded, not used).
    """

    method = "rlpd"

    def __init__(self, policy: RLPDPolicy, checkpoint: Path, demos):
        self._policy = policy
        self.checkpoint = checkpoint
        self.demos = list(demos)

    def policy(self) -> RLPDActor:
        """The deterministic actor (takes no parameters)."""
        return RLPDActor(self._policy)


def fit(demos, checkpoint: str | os.PathLike | None = None) -> RLPDModel:
    """Load a trained RLPD policy (see the module docstring: no training happens here).

    Parameters
    ----------
    demos : sequence of Demonstration
        Recorded as ``model.demos``, not used.
    checkpoint : path-like
        A ``policy.pt``, a checkpoint folder, or a ``lopal-train-rlpd`` run folder (its
        latest checkpoint).

    Raises
    ------
    ValueError
        If ``checkpoint`` is not given.
    CheckpointError
        If no policy is found there or the file cannot be loaded.
    """
    if checkpoint is None:
        raise ValueError("rlpd: pass checkpoint=PATH (train one with lopal-train-rlpd)")
    path = resolve_policy_file(checkpoint)
    try:
        policy = load_policy(path)  # weights only: a policy from elsewhere runs no code
    except ValueError as exc:
        raise CheckpointError(f"{path}: not a readable RLPD policy ({exc})") from exc
    policy.set_training_mode(False)
    return RLPDModel(policy, path, demos)


register_method("rlpd", fit)
