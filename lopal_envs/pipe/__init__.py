"""``lopal/PipeTrace-v0``: a Franka Research 3 traces an inclined copper pipe (PyBullet).

Parts, assembled by :class:`lopal_envs.pipe.env.PipeTraceEnv`: the simulation wrapper
(:mod:`~lopal_envs.pipe.sim`), the robot and its impedance controller / energy tank
(:mod:`~lopal_envs.pipe.robot`), the task geometry and penalty (:mod:`~lopal_envs.pipe.task`)
and the simulated user (:mod:`~lopal_envs.pipe.user`).
"""

from lopal_envs._quiet import quiet_native_output

with quiet_native_output():  # PyBullet prints its build time when first imported
    import pybullet  # noqa: F401

from lopal_envs.pipe.user import PARTICIPANTS, SimulatedUser, UserParams  # noqa: E402

__all__ = ["PARTICIPANTS", "SimulatedUser", "UserParams"]
