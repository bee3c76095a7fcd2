"""The prediction error of the paper (eq. 20) and the windows it is judged on."""
from __future__ import annotations

import numpy as np


def e_rms(y, yhat) -> float:
    """``100 rms(y - yhat) / rms(y)`` (%), over the samples given."""
    y = np.asarray(y, dtype=float)
    yhat = np.asarray(yhat, dtype=float)
    if y.shape != yhat.shape or y.size == 0:
        raise ValueError(f"y {y.shape} and yhat {yhat.shape} must be non-empty and the same shape")
    ref = np.sqrt(np.mean(y ** 2))
    if ref == 0:
        raise ValueError("rms(y) is zero: E_rms is undefined")
    return float(100 * np.sqrt(np.mean((y - yhat) ** 2)) / ref)


def steady_window_periods(f_hz: float, period: float, *, lo: int = 90, hi: int = 130) -> int:
    """A number of hopping periods in ``[lo, hi]`` closest to a whole number of input periods."""
    n = np.arange(lo, hi + 1)
    cycles = n * period * f_hz
    return int(n[np.argmin(np.abs(cycles - np.round(cycles)) / np.maximum(np.round(cycles), 1))])
