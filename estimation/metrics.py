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


def periodic_part_removed(y, samples_per_period) -> np.ndarray:
    """``y`` less its ``T``-periodic part, the mean over its whole periods at each phase (SPEC
    14: a hopper that keeps its own time holds a constant phase offset, set by how a test
    started, which shows as that part). ``len(y)`` must be a whole number of periods of a
    whole number of samples."""
    y = np.asarray(y, dtype=float)
    per = float(samples_per_period)
    n = int(round(per))
    if n < 1 or abs(per - n) > 1e-9 * per or len(y) % n or not len(y):
        raise ValueError(f"{len(y)} samples must be a whole number (>= 1) of periods of a whole "
                         f"number of samples, not {samples_per_period:g} samples a period")
    folded = y.reshape(-1, n)
    return (folded - folded.mean(axis=0)).ravel()
