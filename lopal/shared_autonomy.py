"""Shared-autonomy policy: a DS tracking the learnt motion, softened by the user's wrench.

One control step of Algorithm 2 (lines 11-17): the dynamical system of eq. 5-6 gives the
desired twist and the speed scale ``s``; the user's wrench gives ``alpha_w`` (eq. 7) and
the filtered human autonomy ``alpha_h`` (eq. 8-9); the impedance controller keeps the
fraction ``compliance = 1 - alpha_h`` of its stiffness, so a user who pushes takes over
and the robot resumes tracking when released. The speed scale doubles as the user
feedback (the paper's slow-down and red LED, Sec. III): ``feedback`` is True where the
robot asks for a correction.
"""

from __future__ import annotations

import numpy as np

from lopal.autonomy import TABLE_I, Arbitration

__all__ = ["SharedAutonomyPolicy"]


class SharedAutonomyPolicy:
    """A twist policy with wrench-based autonomy arbitration.

    Parameters
    ----------
    ds_policy : object
        A ``"twist"`` policy (e.g. :class:`lopal.ds.DSPolicy`, or ``model.policy()``):
        ``reset()``, ``act(pose) -> twist (d,)``, ``speed_scale`` (eq. 6, in
        [s_min, 1]).
    speed_feedback : bool
        Report the DS speed scale to the user (LED) through :attr:`speed_scale` and
        :attr:`feedback`. False reports 1.0 (no feedback), whatever the DS does.
    feedback_threshold : float
        :attr:`feedback` is on while the speed scale is below this value.
    a, b, c, r_plus, r_minus, r_q_minus, rise_on, substeps
        Arbitration parameters (eq. 7-9, Table I defaults; ``substeps``: 1 kHz steps
        per :meth:`act`, e.g. 10 for a 100 Hz env), see
        :class:`lopal.autonomy.Arbitration`.

    Attributes
    ----------
    action_mode : str
        ``"twist"``: :meth:`act` returns a desired twist in physical units.
    arbitration : lopal.autonomy.Arbitration
    """

    action_mode = "twist"

    def __init__(self, ds_policy, *, speed_feedback: bool = True,
                 feedback_threshold: float = 0.999, a: float = TABLE_I["a"],
                 b: float = TABLE_I["b"], c: float = TABLE_I["c"],
                 r_plus: float = TABLE_I["r_plus"], r_minus: float = TABLE_I["r_minus"],
                 r_q_minus: float = TABLE_I["r_q_minus"], rise_on: str = "wrench",
                 substeps: int = 1):
        for name in ("reset", "act"):
            if not callable(getattr(ds_policy, name, None)):
                raise TypeError(f"SharedAutonomyPolicy: ds_policy has no '{name}()' method")
        if getattr(ds_policy, "action_mode", "twist") != "twist":
            raise TypeError("SharedAutonomyPolicy: ds_policy must be a 'twist' policy, got "
                            f"action_mode={ds_policy.action_mode!r}")
        self.ds_policy = ds_policy
        self.speed_feedback = bool(speed_feedback)
        self.feedback_threshold = float(feedback_threshold)
        self.arbitration = Arbitration(a, b, c, r_plus, r_minus, r_q_minus, rise_on,
                                       substeps)

    def reset(self) -> None:
        """Start a trial: the DS restarts and the robot holds full autonomy."""
        self.ds_policy.reset()
        self.arbitration.reset()

    def act(self, pose, wrench=None) -> np.ndarray:
        """One control step.

        Parameters
        ----------
        pose : ndarray, shape (d,)
            Current end-effector pose.
        wrench : ndarray, shape (6,), optional
            User wrench measured at the end effector (N, Nm); None means no contact
            (autonomous execution), the same as zeros.

        Returns
        -------
        twist : ndarray, shape (d,)
            The DS's desired twist (eq. 5); pass :attr:`compliance` with it to the
            impedance controller.
        """
        twist = self.ds_policy.act(pose)
        if wrench is None:
            self.arbitration.step(0.0)
        else:
            self.arbitration.step(wrench)
        return twist

    @property
    def alpha_h(self) -> float:
        """Human autonomy after the last step (eq. 8)."""
        return self.arbitration.alpha_h

    @property
    def alpha_w(self) -> float:
        """Wrench-based autonomy of the last step (eq. 7)."""
        return self.arbitration.alpha_w

    @property
    def compliance(self) -> float:
        """``1 - alpha_h``: the fraction of ``K_imp`` the impedance controller keeps."""
        return self.arbitration.compliance

    @property
    def speed_scale(self) -> float:
        """Eq. 6 speed scale of the DS (1.0 without ``speed_feedback``)."""
        if not self.speed_feedback:
            return 1.0
        return float(getattr(self.ds_policy, "speed_scale", 1.0))

    @property
    def feedback(self) -> bool:
        """True while the robot asks for a correction (slowed down: the LED is on)."""
        return self.speed_scale < self.feedback_threshold
