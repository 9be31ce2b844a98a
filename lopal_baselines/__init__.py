"""Baselines compared against LOPAL: TLFSD and RLPD-style SAC.

Importing this package registers ``"tlfsd"`` (and ``"rlpd"`` when the ``[rl]`` extra is
installed) in :mod:`lopal.registry`. torch and stable-baselines3 are imported only by
:mod:`lopal_baselines.rlpd`.
"""
