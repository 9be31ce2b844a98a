"""Performance-guided motion modulation (Sec. III-A): eq. 4 and the low-pass filter."""

from __future__ import annotations

import math
import warnings

import numpy as np

# scipy.signal (0.3-0.5 s, it pulls scipy.stats) is imported in lowpass, the only user,
# so that `import lopal` (every CLI and worker process) does not pay for it.

__all__ = ["LOWPASS_MODES", "LowPerformanceWarning", "interpolate_low_performance", "lowpass"]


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


LOWPASS_MODES = ("single-pass", "zero-phase", "none")


def lowpass(signal, sampling_rate: float, cutoff: float, order: int = 2,
            mode: str = "zero-phase") -> np.ndarray:
    """Butterworth low-pass filter along axis 0 (the smoothing after eq. 4).

    The paper (Sec. III-A, Algorithm 2 line 6) applies "a second-order Butterworth
    low-pass filter with a cutoff frequency of 2 Hz" to the interpolated reference; it
    does not say at which sampling rate nor how the ends are treated.

    - ``"single-pass"``: the paper's filter as written, one causal pass (``butter`` +
      ``sosfilt``): -3 dB at ``cutoff``, a phase lag (-90 degrees at ``cutoff`` for
      order 2; a group delay of about ``sqrt(2) / (2 pi cutoff)`` s for slow signals).
      Start: the filter starts in its steady state at the first sample
      (``sosfilt_zi``), so the first pose is kept and there is no start-up transient.
      End: the output lags, so the last sample falls short of the last pose by about
      the group delay times the speed there.
    - ``"zero-phase"``: forward and backward (``filtfilt``), the project's deviation: no
      phase lag, the magnitude response squared (-6 dB at ``cutoff``, effectively of
      order ``2 order``). Ends: an odd extension of three cutoff periods at both ends
      (scipy's default pads only ``3 (order + 1)`` samples), so the start-up transient
      dies out before the data and the first and last samples are kept (with the short
      default padding the pipe reference ended 1.6 mm short and never reached the
      pipe env's goal region).
    - ``"none"``: no filter (returns a copy).

    Parameters
    ----------
    signal : array_like, shape (M, k)
    sampling_rate : float
        Samples per second of ``signal``.
    cutoff : float
        Cutoff frequency, Hz.
    order : int
    mode : {"single-pass", "zero-phase", "none"}

    Returns
    -------
    ndarray, shape (M, k)
        Returned unchanged (a copy) when the cutoff is at or above the Nyquist frequency
        (nothing to remove) and, for ``"zero-phase"``, when the signal is too short for
        ``filtfilt``'s padding (``M <= 3 (order + 1)``).
    """
    signal = np.asarray(signal, dtype=np.float64)
    if mode not in LOWPASS_MODES:
        raise ValueError(f"lowpass: mode must be one of {LOWPASS_MODES}, got {mode!r}")
    if not (sampling_rate > 0 and cutoff > 0):
        raise ValueError("lowpass: sampling_rate and cutoff must be positive")
    normalized = cutoff / (0.5 * sampling_rate)
    if mode == "none" or normalized >= 1.0:
        return signal.copy()
    from scipy.signal import butter, filtfilt, sosfilt, sosfilt_zi

    if mode == "single-pass":
        sos = butter(order, normalized, output="sos")
        # Steady state at the first sample: the output starts where the signal does.
        zi = sosfilt_zi(sos).reshape(sos.shape[0], 2, *[1] * (signal.ndim - 1)) * signal[0]
        return sosfilt(sos, signal, axis=0, zi=zi)[0]
    if signal.shape[0] <= 3 * (order + 1):
        return signal.copy()
    b, a = butter(order, normalized)
    padlen = min(signal.shape[0] - 1, math.ceil(3.0 * sampling_rate / cutoff))
    return filtfilt(b, a, signal, axis=0, padlen=padlen)
