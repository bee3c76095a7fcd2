"""The one moving average of the estimator (residual power, line levels, spectra)."""
from __future__ import annotations

import numpy as np


def moving_average(x, n: int, weights=None) -> np.ndarray:
    """Centred moving average of ``x`` over ``n`` samples, weighted by ``weights``.

    ``sum(w x) / sum(w)`` over each window, so the ends average the samples
    they have (no zero padding pulls them down); ``weights`` (default ones)
    masks samples out with 0. Where a window holds no weight the result is NaN.
    Sample ``i``'s window is ``i - n // 2 .. i + (n - 1) // 2`` (``np.convolve``'s
    "same" centring), ``n`` at most ``len(x)``.
    """
    x = np.asarray(x, float)
    w = np.ones(len(x)) if weights is None else np.asarray(weights, float)
    k = min(max(1, int(n)), max(len(x), 1))
    num, den = window_sums(w * x, k), window_sums(w, k)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)


def window_sums(a, k: int) -> np.ndarray:
    """``sum(a[i - k // 2 : i + (k - 1) // 2 + 1])`` for every ``i`` (the window clipped to
    ``a``), in O(len(a)) whatever ``k``.

    Padded by ``k // 2`` zeros in front, sample ``i``'s window is the ``k`` samples from
    ``i``: the end of one block of ``k`` (its suffix sum) and the start of the next (a
    prefix sum). Both are sums of the window's own terms, never a difference of running
    sums, so the rounding is a direct sum's (``k`` eps of the window's ``sum |a|``)
    however many decades the values span. A direct convolution took 8 ms per harmonic
    for a 423 s record's 1 Hz smoothing, 4 s of a chirp identification at n_h 81.
    """
    a = np.asarray(a, float)
    L = len(a)
    n_blocks = -(-(L + k) // k)
    padded = np.zeros(n_blocks * k)
    padded[k // 2:k // 2 + L] = a
    blocks = padded.reshape(n_blocks, k)
    prefix = np.cumsum(blocks, axis=1)
    out = np.cumsum(blocks[:, ::-1], axis=1)[:, ::-1]  # the suffix sums, then the window's
    out[:-1, 1:] += prefix[1:, :-1]
    return out.ravel()[:L]
