"""Baselines compared against LOPAL: TLFSD and RLPD-style SAC.

Importing this package registers ``"tlfsd"`` in :mod:`lopal.registry`. ``"rlpd"`` is
registered by :mod:`lopal_baselines.rlpd.method`, which the registry imports through the
``lopal.methods`` entry point the first time ``lopal.fit(demos, "rlpd", ...)`` is called (it
needs the ``[rl]`` extra); importing this package therefore never loads torch.
"""

from lopal_baselines import tlfsd  # noqa: F401  (importing it registers "tlfsd")
