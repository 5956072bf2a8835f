"""The one zero-phase low-pass of the stages: a Butterworth filter run forwards and backwards
(``scipy.signal.filtfilt``: no phase shift, the order doubles) along axis 0 of finite data.

Used by the marker cleaning and the base frames (:func:`cobot_calib.stages.clean.lowpass`, per
finite run) and by the clock sync's speed signals (:func:`cobot_calib.stages.sync.tool_speed`).
The callers differ only in how the ends are padded before filtering (``ends``):

- ``"line"`` — odd reflection about a straight line fitted to the first / last ``rate / cutoff``
  samples, ``3 rate / cutoff`` samples long: a slope at the end passes undistorted (as with plain
  odd padding) while the end samples are averaged like the others (odd padding about the end
  sample itself would pin it to its noisy value). Fewer than 8 samples are returned as is.
- ``"sample"`` — scipy's default: odd reflection about the end sample itself, ``3 (order + 1)``
  samples long (what ``filtfilt(b, a, x)`` does). Signals not longer than that are returned
  as is.
"""
from __future__ import annotations

import numpy as np

from cobot_calib.geometry import lstsq

__all__ = ["ENDS", "zero_phase_lowpass"]

ENDS = ("line", "sample")
MIN_SAMPLES = 8            # shorter signals are returned unfiltered


def zero_phase_lowpass(x: np.ndarray, rate: float, cutoff_hz: float, order: int = 2,
                       ends: str = "line") -> np.ndarray:
    """Zero-phase Butterworth low-pass (order ``order``, cut-off ``cutoff_hz``) of finite data
    ``x`` ``(N, ...)`` sampled at ``rate`` Hz, along axis 0; ``ends`` as in the module
    docstring. Returns a new array of the same shape."""
    if not 0 < cutoff_hz < 0.5 * rate:
        raise ValueError(f"lowpass: cutoff {cutoff_hz} Hz must be in (0, {0.5 * rate}) Hz")
    if ends not in ENDS:
        raise ValueError(f"lowpass: ends must be one of {ENDS}, got {ends!r}")
    from scipy.signal import butter, filtfilt   # here: scipy.signal costs 0.3 s to import

    x = np.asarray(x, float)
    n = len(x)
    b, a = butter(order, cutoff_hz / (0.5 * rate))
    if ends == "sample":
        P = 3 * max(len(a), len(b))
        if n <= P or n < MIN_SAMPLES:
            return x.copy()
        first, last = x[0], x[-1]
    else:
        if n < MIN_SAMPLES:
            return x.copy()
        P = min(n - 1, int(np.ceil(3 * rate / cutoff_hz)))
        L = min(n, max(MIN_SAMPLES, int(np.ceil(rate / cutoff_hz))))
        A = np.column_stack([np.ones(L), np.arange(L, dtype=float)])

        def anchor(seg):                            # the line's value at the end sample
            coef = lstsq(A, seg.reshape(L, -1))
            return coef[0].reshape(seg.shape[1:])

        first, last = anchor(x[:L]), anchor(x[::-1][:L])
    padded = np.concatenate([2 * first - x[P:0:-1], x, 2 * last - x[-2:-P - 2:-1]], axis=0)
    return filtfilt(b, a, padded, axis=0, padlen=0)[P:P + n]
