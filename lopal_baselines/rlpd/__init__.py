"""RLPD baseline: SB3 SAC with symmetric demo sampling and a batched LayerNorm critic ensemble.

- :class:`RLPD` (``sac.py``): the algorithm, a ``stable_baselines3.SAC`` subclass.
- :class:`DemoReplayBuffer` (``buffer.py``): half of every batch from demonstrations.
- :class:`RLPDPolicy`, :class:`EnsembleCritic` (``policies.py``).
- ``demos.py``: demonstrations -> transitions, the local-performance reward term.
- ``run.py``: one training run; ``seeds.py``: one run per seed; ``cli.py``: the
  ``lopal-train-rlpd`` command line; ``checkpoint.py``: exact resume.
- ``method.py``: registers ``"rlpd"`` in :mod:`lopal.registry` (loads a trained policy).
- ``options.py``: what the CLI checks before training (options, env, run folder), and
  :class:`~lopal_baselines.rlpd.options.CheckpointError`; without torch.

The classes and functions named above are importable from the package too; each is
imported from its submodule when first used, so that importing the package (its CLI
does) does not import torch.
"""

from __future__ import annotations

import importlib

__all__ = [
    "DemoReplayBuffer",
    "EnsembleCritic",
    "LocalPerformanceReward",
    "RLPD",
    "RLPDPolicy",
    "demos_to_transitions",
]

# name -> submodule, imported on first access (PEP 562), not with the package: the CLI
# imports the package, and torch alone takes ~2 s to import.
_EXPORTS = {
    "DemoReplayBuffer": "buffer",
    "EnsembleCritic": "policies",
    "LocalPerformanceReward": "demos",
    "RLPD": "sac",
    "RLPDPolicy": "policies",
    "demos_to_transitions": "demos",
}


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
