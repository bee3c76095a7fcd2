"""The estimator's moving average against each window summed on its own."""
import numpy as np

from estimation.smoothing import moving_average


def direct(x, n, w):
    k = min(n, len(x))
    out = np.full(len(x), np.nan)
    for i in range(len(x)):
        a, b = max(i - k // 2, 0), min(i + (k - 1) // 2 + 1, len(x))
        if w[a:b].sum() > 0:
            out[i] = np.sum(w[a:b] * x[a:b]) / np.sum(w[a:b])
    return out


CASES = [(length, n) for length in (1, 2, 7, 300) for n in (1, 2, 5, 40, 1000)]


def test_moving_average_is_each_windows_own_mean():
    # values spanning 40 decades (a running sum's difference would lose the small ones
    # entirely) and weights that mask runs of samples out: a window with none is NaN;
    # even and odd windows, and windows longer than the data
    for length, n in CASES:
        check(length, n)


def check(length, n):
    rng = np.random.default_rng(length * 1000 + n)
    x = 10.0 ** rng.uniform(-20, 20, length)
    w = (rng.random(length) > 0.4).astype(float)
    w[length // 3:length // 3 + 30] = 0.0
    for weights in (None, w):
        got = moving_average(x, n, weights)
        ref = direct(x, n, np.ones(length) if weights is None else w)
        assert np.array_equal(np.isnan(got), np.isnan(ref))
        ok = ~np.isnan(ref)
        # a direct sum's rounding: a few eps of the window's total
        np.testing.assert_allclose(got[ok], ref[ok], rtol=1e-13, atol=0)
