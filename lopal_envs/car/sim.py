"""The simulation wrapper of the car env: one pymunk space, stepped in fixed substeps.

Like panda-gym's ``PyBullet`` class, this owns the physics engine; the robot (the car)
and the task (the track) are built on it and the env assembles them. The space is
top-down: no gravity (the tyre model supplies the ground contact forces) and no global
damping (rolling resistance and drag are explicit forces).
"""

from __future__ import annotations

import pymunk

__all__ = ["Simulation"]


class Simulation:
    """A pymunk space advanced ``substeps`` times per control step of ``dt`` seconds.

    Parameters
    ----------
    dt : float
        Control period (one env step), seconds.
    substeps : int
        Physics steps per control step; forces are re-applied before each one.
    """

    def __init__(self, dt: float = 0.02, substeps: int = 2):
        if substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {substeps}")
        if not dt > 0:
            raise ValueError(f"dt must be positive, got {dt}")
        self.dt = float(dt)
        self.substeps = int(substeps)
        self.timestep = self.dt / self.substeps
        self.space = pymunk.Space()
        self.space.gravity = (0.0, 0.0)
        self.space.damping = 1.0

    def add_body(self, mass: float, size: tuple[float, float]) -> pymunk.Body:
        """A dynamic box-shaped body of ``mass`` kg and ``size`` (length, width) m.

        Only its mass and moment of inertia matter: nothing collides with it.
        """
        body = pymunk.Body(mass, pymunk.moment_for_box(mass, size))
        self.space.add(body)
        return body

    def step(self) -> None:
        """One physics substep (forces set on bodies are consumed and reset by pymunk)."""
        self.space.step(self.timestep)
