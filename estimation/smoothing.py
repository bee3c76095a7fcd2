"""The one moving average of the estimator (residual power, line levels, spectra)."""
from __future__ import annotations

import numpy as np


def moving_average(x, n: int, weights=None) -> np.ndarray:
    """Centred moving average of ``x`` over ``n`` samples, weighted by ``weights``.

    ``sum(w x) / sum(w)`` over each window, so the ends average the samples
    they have (no zero padding pulls them down); ``weights`` (default ones)
    masks samples out with 0. Where a window holds no weight the result is NaN.
    """
    x = np.asarray(x, float)
    w = np.ones(len(x)) if weights is None else np.asarray(weights, float)
    kern = np.ones(min(max(1, int(n)), max(len(x), 1)))
    num = np.convolve(w * x, kern, mode="same")
    den = np.convolve(w, kern, mode="same")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)
