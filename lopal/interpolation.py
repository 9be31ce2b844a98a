"""Performance-guided motion modulation (Sec. III-A): eq. 4 and the low-pass filter."""

from __future__ import annotations

import math
import warnings

import numpy as np
from scipy.signal import butter, filtfilt

__all__ = ["LowPerformanceWarning", "interpolate_low_performance", "lowpass"]


class LowPerformanceWarning(UserWarning):
    """No reference sample reaches ``l_th``: there is nothing to interpolate from."""


def interpolate_low_performance(x_ref, phi_ref, l_ref, l_th: float) -> np.ndarray:
    """Replace positions of low-performance samples by interpolation (eq. 4).

    For every ``m`` with ``clip(l_ref[m], 0, 1) < l_th``:
    ``x'[m] = x[m-] + (phi[m] - phi[m-]) / (phi[m+] - phi[m-]) (x[m+] - x[m-])``, with
    ``m-`` / ``m+`` the closest preceding / succeeding samples with ``l_ref >= l_th``.
    Samples at or above the threshold are kept.

    Parameters
    ----------
    x_ref : array_like, shape (M, k)
        Reference positions.
    phi_ref : array_like, shape (M,)
        Reference phase, strictly increasing.
    l_ref : array_like, shape (M,)
        Reference performance (eq. 2), clipped to [0, 1] here.
    l_th : float
        Threshold in [0, 1].

    Returns
    -------
    ndarray, shape (M, k)
        A low stretch before the first good sample (after the last) holds the first
        (last) good position. If no sample reaches ``l_th`` the positions are returned
        unchanged and a :class:`LowPerformanceWarning` is issued.
    """
    x_ref = np.asarray(x_ref, dtype=np.float64)
    phi_ref = np.asarray(phi_ref, dtype=np.float64)
    l_ref = np.asarray(l_ref, dtype=np.float64)
    if x_ref.ndim != 2 or phi_ref.shape != x_ref.shape[:1] or l_ref.shape != phi_ref.shape:
        raise ValueError(
            "interpolate_low_performance: need x_ref (M, k), phi_ref (M,), l_ref (M,); got "
            f"{x_ref.shape}, {phi_ref.shape}, {l_ref.shape}"
        )
    for name, arr in (("x_ref", x_ref), ("phi_ref", phi_ref), ("l_ref", l_ref)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"interpolate_low_performance: {name} contains NaN or inf")
    if not 0.0 <= l_th <= 1.0:
        raise ValueError(f"interpolate_low_performance: l_th must lie in [0, 1], got {l_th}")
    if np.any(np.diff(phi_ref) <= 0):
        raise ValueError("interpolate_low_performance: phi_ref must be strictly increasing")
    good = np.clip(l_ref, 0.0, 1.0) >= l_th
    if not good.any():
        warnings.warn(
            f"interpolate_low_performance: no reference sample reaches l_th={l_th}; "
            "positions left unchanged", LowPerformanceWarning, stacklevel=2,
        )
        return x_ref.copy()
    # np.interp over the good samples is exactly eq. 4 between the nearest good
    # neighbours, and holds the end values outside them.
    return np.column_stack([np.interp(phi_ref, phi_ref[good], c[good]) for c in x_ref.T])


def lowpass(signal, sampling_rate: float, cutoff: float, order: int = 2) -> np.ndarray:
    """Zero-phase Butterworth low-pass filter along axis 0 (``butter`` + ``filtfilt``).

    Parameters
    ----------
    signal : array_like, shape (M, k)
    sampling_rate : float
        Samples per second of ``signal``.
    cutoff : float
        Cutoff frequency, Hz.
    order : int

    Returns
    -------
    ndarray, shape (M, k)
        Filtered (zero phase; odd extension of three cutoff periods at both ends, so
        the first and last samples are kept); returned unchanged when the cutoff is at or above the Nyquist
        frequency (nothing to remove) or the signal is too short for ``filtfilt``'s
        padding (``M <= 3 (order + 1)``).
    """
    signal = np.asarray(signal, dtype=np.float64)
    if not (sampling_rate > 0 and cutoff > 0):
        raise ValueError("lowpass: sampling_rate and cutoff must be positive")
    normalized = cutoff / (0.5 * sampling_rate)
    if normalized >= 1.0 or signal.shape[0] <= 3 * (order + 1):
        return signal.copy()
    b, a = butter(order, normalized)
    # Odd extension over three cutoff periods (scipy's default pads 6 samples): the
    # start-up transient then dies out before the data, so the end poses are kept
    # (a reference whose end falls short may never reach an env's goal region).
    padlen = min(signal.shape[0] - 1, math.ceil(3.0 * sampling_rate / cutoff))
    return filtfilt(b, a, signal, axis=0, padlen=padlen)
