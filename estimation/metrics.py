"""The prediction error of the paper (eq. 20)."""
from __future__ import annotations

import numpy as np


def e_rms(y, yhat) -> float:
    """``E_rms = 100 rms(y - yhat) / rms(y)`` (%), over the samples given."""
    y = np.asarray(y, dtype=float)
    yhat = np.asarray(yhat, dtype=float)
    if y.shape != yhat.shape or y.size == 0:
        raise ValueError(f"y {y.shape} and yhat {yhat.shape} must be non-empty and the same shape")
    ref = np.sqrt(np.mean(y ** 2))
    if ref == 0:
        raise ValueError("rms(y) is zero: E_rms is undefined")
    return float(100 * np.sqrt(np.mean((y - yhat) ** 2)) / ref)
