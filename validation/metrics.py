"""The windows sinusoid predictions are judged on (E_rms itself: :func:`estimation.e_rms`)."""
from __future__ import annotations

import numpy as np


def steady_window_periods(f_hz: float, period: float, *, lo: int = 90, hi: int = 130) -> int:
    """A number of hopping periods in ``[lo, hi]`` closest to a whole number of input periods."""
    n = np.arange(lo, hi + 1)
    cycles = n * period * f_hz
    return int(n[np.argmin(np.abs(cycles - np.round(cycles)) / np.maximum(np.round(cycles), 1))])
