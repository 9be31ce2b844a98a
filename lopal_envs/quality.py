"""Continuous per-step quality in [0, 1] beside the binary penalty (Sec. II-A's ``p``).

The paper lets the local quality measure be a binary penalty ``p in {0, 1}`` or a
continuous score in [0, 1]. Both envs report both: ``info["penalty"]`` (binary, what
every shipped result uses) and ``info["quality"]`` (continuous, 1 = perfect), a smooth
function of the signed distance ``e`` past the constraint's boundary (the car's road
edge, the pipe's contact tolerance; ``e > 0`` exactly where the penalty is 1):

.. math::

    s = \\operatorname{clip}(e / w, -1, 1), \\qquad
    \\mathrm{quality}(e) = \\tfrac12 - \\tfrac34 s + \\tfrac14 s^3

(one minus the cubic smoothstep across ``[-w, w]``): 1 at least ``w`` inside the
boundary, 0.5 on it, 0 at least ``w`` beyond it, continuously differentiable.

Consistency with the penalty: ``quality = 0.5 - s (3/4 - s^2/4)`` and the bracket is
positive for ``|s| <= 1``, so the sign of ``s`` decides the side of 0.5 in floating
point too: a penalised step (``e > 0``) has quality <= :data:`PENALTY_QUALITY` = 0.5,
an unpenalised one quality >= 0.5.
"""

from __future__ import annotations

import numpy as np

__all__ = ["PENALTY_QUALITY", "edge_quality"]

#: The quality level a penalised step never exceeds (and an unpenalised one never
#: falls below).
PENALTY_QUALITY = 0.5


def edge_quality(excess, band: float):
    """Quality of a signed distance past a boundary (the module's formula).

    Parameters
    ----------
    excess : float or ndarray, shape (M,)
        ``e``: distance past the boundary (positive: violated, penalty 1).
    band : float
        ``w`` > 0: half-width of the transition.

    Returns
    -------
    float or ndarray, shape (M,)
        In [0, 1]; a float for a float (or 0-d) ``excess``.
    """
    if isinstance(excess, float):  # the envs' per-step path: the same operations on floats
        s = min(max(excess / band, -1.0), 1.0)
        return min(max(0.5 - s * (0.75 - 0.25 * s * s), 0.0), 1.0)
    s = np.clip(np.asarray(excess, dtype=np.float64) / band, -1.0, 1.0)
    # the clip only absorbs rounding at |s| = 1 (0.5 - 0.5000000000000001)
    quality = np.clip(0.5 - s * (0.75 - 0.25 * s * s), 0.0, 1.0)
    return float(quality) if quality.ndim == 0 else quality
