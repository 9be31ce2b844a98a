"""Command-line entry points (console scripts in setup.cfg): ``lopal-collect``,
``lopal-evaluate``, ``lopal-replay``, ``lopal-teach``."""
