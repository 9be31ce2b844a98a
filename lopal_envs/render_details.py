"""The frame details of the pipe's painter (:class:`lopal_envs.pipe.render.PipePainter`).

A module of its own, without PyBullet or scipy, so that the command lines can offer them
as choices without loading the simulator at start-up.
"""

__all__ = ["DETAILS"]

#: the frame details of :class:`~lopal_envs.pipe.render.PipePainter` (the car has one)
DETAILS = ("fast", "full")
