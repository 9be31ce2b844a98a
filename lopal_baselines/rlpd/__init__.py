"""RLPD baseline: SB3 SAC with symmetric demo sampling and a batched LayerNorm critic ensemble.

- :class:`RLPD` (``sac.py``): the algorithm, a ``stable_baselines3.SAC`` subclass.
- :class:`DemoReplayBuffer` (``buffer.py``): half of every batch from demonstrations.
- :class:`RLPDPolicy`, :class:`EnsembleCritic` (``policies.py``).
- ``demos.py``: demonstrations -> transitions, the local-performance reward term.
- ``run.py``: one training run; ``seeds.py``: one run per seed; ``cli.py``: the
  ``lopal-train-rlpd`` command line; ``checkpoint.py``: exact resume.
- ``method.py``: registers ``"rlpd"`` in :mod:`lopal.registry` (loads a trained policy).
"""

from lopal_baselines.rlpd.buffer import DemoReplayBuffer
from lopal_baselines.rlpd.demos import LocalPerformanceReward, demos_to_transitions
from lopal_baselines.rlpd.policies import EnsembleCritic, RLPDPolicy
from lopal_baselines.rlpd.sac import RLPD

__all__ = [
    "DemoReplayBuffer",
    "EnsembleCritic",
    "LocalPerformanceReward",
    "RLPD",
    "RLPDPolicy",
    "demos_to_transitions",
]
