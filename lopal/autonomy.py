"""Autonomy arbitration between the robot and the user (Sec. III-C, eq. 7-9).

The user's wrench ``w`` at the end effector becomes a wrench-based autonomy ``alpha_w``
(eq. 7), which a recursive filter with asymmetric gains turns into the human autonomy
``alpha_h`` (eq. 8-9); the Cartesian impedance controller then softens to
``K = (1 - alpha_h) K_imp``, ``D = 2 sqrt(K)``. These few lines are the paper's own
arbitration law, so they are written here by hand; no library provides them.

Table I of the paper (real-world experiment) is available as :data:`TABLE_I`.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "TABLE_I",
    "Arbitration",
    "AutonomyFilter",
    "c_from_tolerance",
    "impedance_gains",
    "tolerance_from_c",
    "wrench_autonomy",
]

#: Autonomy parameters of Table I: eq. 7 (``a`` [N], ``b`` [N], ``c``), eq. 9
#: (``r_plus``, ``r_minus``, ``r_q_minus``) and the impedance stiffness
#: ``k_imp = [k_t]*3 + [k_r]*3`` (N/m, Nm/rad).
TABLE_I = {
    "a": 10.0,
    "b": 3.0,
    "c": 0.434,
    "r_plus": 0.03,
    "r_minus": 0.002,
    "r_q_minus": 0.02,
    "k_t": 2500.0,
    "k_r": 15.0,
}


def wrench_autonomy(wrench_norm, a: float, b: float, c: float) -> np.ndarray:
    """Wrench-based autonomy ``alpha_w`` (eq. 7).

    ``alpha_w = 0.5 (1 + tanh(3 / (c a) (||w|| - a/2 - b)))``: close to 0 below the dead
    zone ``b``, close to 1 above ``a + b``, with the tolerance set by ``c`` (see
    :func:`c_from_tolerance`).

    Parameters
    ----------
    wrench_norm : float or ndarray, shape (...)
        Norm of the user wrench ``||w||`` (the paper mixes N and Nm in one norm).
    a : float
        Width of the transition (N), > 0.
    b : float
        Dead zone (N), >= 0.
    c : float
        Tolerance shape factor, > 0.

    Returns
    -------
    alpha_w : ndarray, shape (...)
        In (0, 1); a 0-d array for a scalar input.

    Raises
    ------
    ValueError
        If ``a`` or ``c`` is not positive, ``b`` is negative, or a norm is negative
        or not finite.
    """
    if not (np.isfinite(a) and a > 0):
        raise ValueError(f"wrench_autonomy: 'a' must be a positive number, got {a}")
    if not (np.isfinite(b) and b >= 0):
        raise ValueError(f"wrench_autonomy: 'b' must be a non-negative number, got {b}")
    if not (np.isfinite(c) and c > 0):
        raise ValueError(f"wrench_autonomy: 'c' must be a positive number, got {c}")
    norm = np.asarray(wrench_norm, dtype=np.float64)
    if not np.all(np.isfinite(norm)):
        raise ValueError("wrench_autonomy: 'wrench_norm' contains NaN or inf")
    if np.any(norm < 0):
        raise ValueError("wrench_autonomy: 'wrench_norm' must be >= 0 (it is a norm)")
    return 0.5 * (1.0 + np.tanh(3.0 / (c * a) * (norm - 0.5 * a - b)))


def c_from_tolerance(epsilon: float) -> float:
    """Shape factor ``c`` of eq. 7 for a tolerance ``epsilon``.

    ``c = 3 / (2 atanh(1 - 2 epsilon))`` makes ``alpha_w(b) = 1 - alpha_w(a + b) =
    epsilon`` (Sec. III-C). Table I's ``c = 0.434`` corresponds to ``epsilon = 0.001``
    (``c_from_tolerance(0.001) = 0.43436``).

    Parameters
    ----------
    epsilon : float
        In (0, 0.5).

    Returns
    -------
    float
    """
    if not (0.0 < epsilon < 0.5):
        raise ValueError(f"c_from_tolerance: 'epsilon' must lie in (0, 0.5), got {epsilon}")
    return float(3.0 / (2.0 * np.arctanh(1.0 - 2.0 * epsilon)))


def tolerance_from_c(c: float) -> float:
    """Inverse of :func:`c_from_tolerance`: ``epsilon = (1 - tanh(3 / (2 c))) / 2``."""
    if not (np.isfinite(c) and c > 0):
        raise ValueError(f"tolerance_from_c: 'c' must be a positive number, got {c}")
    return float(0.5 * (1.0 - np.tanh(1.5 / c)))


class AutonomyFilter:
    """Recursive filter of the human autonomy ``alpha_h`` (eq. 8-9).

    ``alpha_h[i] = alpha_h[i-1] + r_alpha[i] (alpha_w[i] - alpha_h[i-1])`` (eq. 8) with
    ``r_alpha[i] = r_plus`` if the wrench autonomy rose (``alpha_w[i] > alpha_w[i-1]``),
    else ``r_minus + r_q_minus (1 - alpha_w[i])**2`` (eq. 9). With ``r_plus > r_minus``
    the user takes over quickly and hands back slowly; the quadratic term hands back
    quickly after a brief, light touch (small ``alpha_w``).

    The filter starts at ``alpha_h[0] = 0`` (Algorithm 2, line 8) and takes
    ``alpha_w[0] = 0`` as the "previous" wrench autonomy, so the first update is
    defined: any first ``alpha_w > 0`` counts as a rise.

    Eq. 9 compares ``alpha_w`` with its own previous value, so under a wrench held
    exactly constant the gain is ``r_minus`` and ``alpha_h`` creeps up slowly; a human
    wrench (and a real sensor) is never constant, and the rise is fast while the
    push builds up. ``rise_on="state"`` compares with ``alpha_h[i-1]`` instead (rise
    whenever ``alpha_w`` is above the filtered value), a variant for noise-free
    simulated wrenches; the default ``"wrench"`` is the paper's eq. 9.

    Table I's gains are per step of a 1 kHz loop. A slower loop (``substeps`` = k ms
    per update, e.g. an env stepping at 100 Hz over 1 kHz physics) applies eq. 8 as k
    steps with ``alpha_w`` held and the branch of eq. 9 chosen once:
    ``r_eff = 1 - (1 - r_alpha)**k``, so ``alpha_h`` moves as fast per second as at
    1 kHz. This rate adaptation is ours, not the paper's.

    Parameters
    ----------
    r_plus, r_minus, r_q_minus : float
        Gains of eq. 9 (Table I: 0.03, 0.002, 0.02); ``r_plus`` and
        ``r_minus + r_q_minus`` must lie in (0, 1] so that ``alpha_h`` stays in [0, 1].
    rise_on : {"wrench", "state"}
        What ``alpha_w[i]`` is compared with to select ``r_plus``.
    substeps : int
        Gain steps (at the rate the gains are given for) per :meth:`update`.

    Attributes
    ----------
    alpha_h : float
        Current human autonomy.
    alpha_w_prev : float
        Previous wrench autonomy.
    """

    def __init__(self, r_plus: float, r_minus: float, r_q_minus: float,
                 rise_on: str = "wrench", substeps: int = 1):
        for name, value in (("r_plus", r_plus), ("r_minus", r_minus),
                            ("r_q_minus", r_q_minus)):
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"AutonomyFilter: '{name}' must be >= 0, got {value}")
        if not 0 < r_plus <= 1:
            raise ValueError(f"AutonomyFilter: 'r_plus' must lie in (0, 1], got {r_plus}")
        if not 0 < r_minus + r_q_minus <= 1:
            raise ValueError("AutonomyFilter: 'r_minus + r_q_minus' must lie in (0, 1], "
                             f"got {r_minus + r_q_minus}")
        if rise_on not in ("wrench", "state"):
            raise ValueError(f"AutonomyFilter: 'rise_on' must be 'wrench' or 'state', "
                             f"got {rise_on!r}")
        if isinstance(substeps, bool) or int(substeps) != substeps or substeps < 1:
            raise ValueError(f"AutonomyFilter: 'substeps' must be a positive integer, "
                             f"got {substeps!r}")
        self.substeps = int(substeps)
        self.r_plus = float(r_plus)
        self.r_minus = float(r_minus)
        self.r_q_minus = float(r_q_minus)
        self.rise_on = rise_on
        self.reset()

    def reset(self) -> None:
        """Back to ``alpha_h = 0`` and ``alpha_w_prev = 0`` (start of a trial)."""
        self.alpha_h = 0.0
        self.alpha_w_prev = 0.0

    def gain(self, alpha_w: float) -> float:
        """Gain of one update for the next ``alpha_w``: ``r_alpha`` of eq. 9 (for
        ``substeps=1``) or its ``substeps``-step equivalent; does not change the state."""
        previous = self.alpha_w_prev if self.rise_on == "wrench" else self.alpha_h
        if alpha_w > previous:
            r_alpha = self.r_plus
        else:
            r_alpha = self.r_minus + self.r_q_minus * (1.0 - alpha_w) ** 2
        if self.substeps == 1:
            return r_alpha
        return 1.0 - (1.0 - r_alpha) ** self.substeps

    def update(self, alpha_w: float) -> float:
        """One control step of eq. 8; returns the new ``alpha_h``.

        Raises
        ------
        ValueError
            If ``alpha_w`` is not a finite number in [0, 1].
        """
        alpha_w = float(alpha_w)
        if not 0.0 <= alpha_w <= 1.0:  # also rejects NaN
            raise ValueError(f"AutonomyFilter.update: 'alpha_w' must lie in [0, 1], "
                             f"got {alpha_w}")
        r_alpha = self.gain(alpha_w)
        self.alpha_h += r_alpha * (alpha_w - self.alpha_h)
        self.alpha_w_prev = alpha_w
        return self.alpha_h

    def run(self, alpha_w) -> np.ndarray:
        """Apply :meth:`update` to a sequence ``alpha_w (T,)``; returns ``alpha_h (T,)``."""
        alpha_w = np.asarray(alpha_w, dtype=np.float64)
        if alpha_w.ndim != 1:
            raise ValueError(f"AutonomyFilter.run: 'alpha_w' must be 1-D, got shape "
                             f"{alpha_w.shape}")
        return np.array([self.update(value) for value in alpha_w])


class Arbitration:
    """Wrench -> ``alpha_w`` (eq. 7) -> ``alpha_h`` (eq. 8-9), one control step at a time.

    The per-step form of :func:`wrench_autonomy` followed by :class:`AutonomyFilter`,
    with the parameters validated once so that a step costs about a microsecond (a
    1 kHz loop has 1 ms for everything).

    Parameters
    ----------
    a, b, c : float
        Eq. 7 (Table I: 10, 3, 0.434).
    r_plus, r_minus, r_q_minus : float
        Eq. 9 (Table I: 0.03, 0.002, 0.02).
    rise_on : {"wrench", "state"}
        See :class:`AutonomyFilter`.
    substeps : int
        1 kHz steps per :meth:`step` (see :class:`AutonomyFilter`).

    Attributes
    ----------
    alpha_w, alpha_h : float
        Latest wrench-based and human autonomy.
    """

    def __init__(self, a: float = TABLE_I["a"], b: float = TABLE_I["b"],
                 c: float = TABLE_I["c"], r_plus: float = TABLE_I["r_plus"],
                 r_minus: float = TABLE_I["r_minus"],
                 r_q_minus: float = TABLE_I["r_q_minus"], rise_on: str = "wrench",
                 substeps: int = 1):
        wrench_autonomy(0.0, a, b, c)  # validates a, b, c
        self.a, self.b, self.c = float(a), float(b), float(c)
        self._slope = 3.0 / (self.c * self.a)
        self._offset = 0.5 * self.a + self.b
        self.filter = AutonomyFilter(r_plus, r_minus, r_q_minus, rise_on=rise_on,
                                     substeps=substeps)
        self.alpha_w = 0.0

    @property
    def alpha_h(self) -> float:
        return self.filter.alpha_h

    @property
    def compliance(self) -> float:
        """``1 - alpha_h``: the fraction of ``K_imp`` the impedance controller keeps."""
        return 1.0 - self.filter.alpha_h

    def reset(self) -> None:
        """Start of a trial: ``alpha_h = 0`` (see :class:`AutonomyFilter`)."""
        self.filter.reset()
        self.alpha_w = 0.0

    def step(self, wrench) -> float:
        """Update with the user wrench ``(6,)`` (or any vector); returns ``alpha_h``.

        Raises
        ------
        ValueError
            If the wrench contains NaN or inf.
        """
        wrench = np.asarray(wrench, dtype=np.float64)
        norm = math.sqrt(float(np.dot(wrench.ravel(), wrench.ravel())))
        if not math.isfinite(norm):
            raise ValueError(f"Arbitration.step: 'wrench' contains NaN or inf: {wrench}")
        self.alpha_w = 0.5 * (1.0 + math.tanh(self._slope * (norm - self._offset)))
        return self.filter.update(self.alpha_w)


def impedance_gains(alpha_h, k_imp) -> tuple[np.ndarray, np.ndarray]:
    """Stiffness and damping of the variable impedance controller (Algorithm 2, l. 17).

    ``K = (1 - alpha_h) diag(k_imp)``, ``D = 2 sqrt(K)`` (critical damping for a unit
    inertia, as in the paper).

    Parameters
    ----------
    alpha_h : float or ndarray, shape (T,)
        Human autonomy in [0, 1].
    k_imp : ndarray, shape (d,)
        Diagonal of ``K_imp`` (Table I: ``[2500] * 3 + [15] * 3``).

    Returns
    -------
    K, D : ndarray, shape (d, d), or (T, d, d) for an array ``alpha_h``
    """
    k_imp = np.asarray(k_imp, dtype=np.float64)
    if k_imp.ndim != 1 or not np.all(np.isfinite(k_imp)) or np.any(k_imp < 0):
        raise ValueError("impedance_gains: 'k_imp' must be a 1-D array of finite, "
                         f"non-negative stiffnesses, got {k_imp!r}")
    alpha_h = np.asarray(alpha_h, dtype=np.float64)
    if alpha_h.ndim > 1 or np.any(~(alpha_h >= 0) | ~(alpha_h <= 1)):
        raise ValueError("impedance_gains: 'alpha_h' must be a scalar or 1-D array in [0, 1]")
    stiffness = (1.0 - alpha_h)[..., None] * k_imp  # (..., d)
    eye = np.eye(k_imp.shape[0])
    K = stiffness[..., None] * eye
    D = (2.0 * np.sqrt(stiffness))[..., None] * eye
    return K, D
