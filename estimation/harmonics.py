"""How many harmonics a record supports: ``n_harmonics="auto"``.

A harmonic belongs in the model when its ``G_k`` stands above its own
uncertainty (Louarroudi, Pintelon & Lataire 2012; SPEC 11). The model is the
smallest ``N`` above which no harmonic does:

- steady-state odd multisine (the lines say it directly): harmonic ``k``
  alone reaches the output lines ``+-q + k K``; it is significant when
  ``sum |Y|^2 / sum s^2`` over its lines, ``s^2`` the detection lines' level
  (noise and odd distortion) there, exceeds ``1 + z sqrt(1/n + 1/n_d)``
  (``z = SIGNIFICANCE_Z``; under noise alone each of the ``n`` values
  ``|Y|^2`` is exponential with mean and standard deviation ``s^2``, and the
  level itself is read off the ``n_d`` detection lines of the harmonic's
  output span, ``s^2`` averaged over ``LEVEL_SMOOTH_HZ``);
- any other record: an estimate with ``n_max`` harmonics, and harmonic
  ``k`` is significant when ``rms(|G_k|) > 2 rms(G_std,k)`` over its band.

Within a harmonic the same holds per frequency: a harmonic significant over
its band can stand below its uncertainty where it is small (the VHOP's
``|k| = 5-7`` at 0.5 Hz: 0.1-0.9 % of a 0.5 Hz sinusoid's response, each
estimated with 1-1.5 % of error at output SNR 12.5). There a value costs a
prediction more than it brings; :func:`significance_weights` shrinks it
towards 0 by the positive-part James-Stein factor.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from .record import Record
from .smoothing import moving_average
from .spectra import UNREACHED, line_reach, record_windows

SIGNIFICANCE_Z = 4.0  # a harmonic's lines must stand 4 sigma above noise alone
N_HARMONICS_MAX = 81  # the largest model "auto" considers
LEVEL_SMOOTH_HZ = 2.0
SHRINK_HZ = 0.3  # the band over which a value's significance is read


def max_harmonics(record: Record, band_hz: float, n_max: int = N_HARMONICS_MAX) -> int:
    """The largest odd ``n_h <= n_max`` whose output band ``N / T + band_hz`` stays below Nyquist."""
    N = int(np.floor((0.5 * record.fs - band_hz) * record.period - 1e-9))
    return int(min(n_max, 2 * max(N, 0) + 1))


def line_significance(records: Sequence[Record], n_max: int, band_hz: float):
    """``(N, ratios)`` from the steady windows' lines, or None if there are no detection lines.

    ``ratios[k]`` is ``sum |Y|^2 / sum s^2`` over harmonic ``|k|``'s lines
    (k = 0..N_max), ``N`` the largest significant ``k``.
    """
    N_max = (n_max - 1) // 2
    num, den, cnt = np.zeros(N_max + 1), np.zeros(N_max + 1), np.zeros(N_max + 1)
    n_det = np.zeros(N_max + 1)
    for rec in records:
        wins, steady = record_windows(rec, None)
        if not steady:
            return None
        for a, b in wins:
            L = b - a
            df = rec.fs / L
            m = int(np.floor((N_max / rec.period + band_hz) / df)) + 1
            K = int(round(L / (rec.period * rec.fs)))
            reach = line_reach(rec.u[a:b], K, m)
            Y2 = np.abs(np.fft.rfft(rec.y[a:b])[:m]) ** 2
            odd = np.arange(m) % 2 == 1
            detect = (reach == UNREACHED) & odd
            detect[0] = False
            if not detect.any():
                return None
            n_s = max(1, int(round(LEVEL_SMOOTH_HZ / df)))
            s2 = moving_average(Y2, n_s, weights=detect)
            s2 = np.where(s2 > 0, s2, np.mean(Y2[detect]))
            s2 = np.maximum(s2, 1e-300)
            k = np.abs(reach)
            ok = (reach != UNREACHED) & (k <= N_max)
            np.add.at(num, k[ok], Y2[ok])
            np.add.at(den, k[ok], s2[ok])
            np.add.at(cnt, k[ok], 1)
            # detection lines within the output span of each harmonic's lines
            c_det = np.concatenate([[0], np.cumsum(detect)])
            for kk in np.unique(k[ok]):
                idx = np.flatnonzero(ok & (k == kk))
                lo = max(idx.min() - n_s // 2, 0)
                hi = min(idx.max() + n_s // 2 + 1, m)
                n_det[kk] += c_det[hi] - c_det[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        ratios = np.where(cnt > 0, num / np.maximum(den, 1e-300), np.nan)
        spread = np.sqrt(1 / np.maximum(cnt, 1) + 1 / np.maximum(n_det, 1))
        significant = ratios > 1 + SIGNIFICANCE_Z * spread
    N = int(np.max(np.flatnonzero(significant), initial=0))
    return N, ratios


def estimate_significance(htf, n_sigma: float = 2.0):
    """``(N, ratios)`` from an estimate: ``ratios[k] = rms|G_k| / rms G_std,k`` (both signs
    of ``k`` together) over the identified band; ``N`` the largest ``k`` above ``n_sigma``."""
    N_max = htf.n_harmonics // 2
    ratios = np.full(N_max + 1, np.nan)
    for k in range(N_max + 1):
        rows = [k + N_max, -k + N_max]
        ident = htf.identified[rows]
        g = np.abs(htf.G[rows])[ident]
        s = htf.G_std[rows][ident]
        if g.size and np.any(s > 0):
            ratios[k] = float(np.sqrt(np.mean(g ** 2) / np.mean(s ** 2)))
    significant = ratios > n_sigma
    significant[0] = True
    return int(np.max(np.flatnonzero(significant), initial=0)), ratios


def significance_weights(G, G_std, identified, df_hz: float, width_hz: float = SHRINK_HZ):
    """Factors in [0, 1] (n_h, n_bins) that shrink each ``G_k(w)`` by its significance:
    ``max(0, 1 - <G_std^2> / <|G|^2>)``, both averaged over the identified values within
    ``width_hz`` (Hz) of ``w`` (``E|G^|^2 = |G|^2 + G_std^2``: the factor estimates
    ``|G|^2 / E|G^|^2``, and 0 where noise alone explains the estimate).

    On the multisine records of ``vhop excite`` at output SNR 12.5 (with their design)
    it takes the 0.2 / 0.5 / 1 Hz sinusoids' errors from 3.1 / 5.1 / 1.9 % to 2.1 / 4.3 /
    1.9 %. 0 outside ``identified``.
    """
    n = max(1, int(round(width_hz / df_hz)))
    m = identified.astype(float)
    a2 = np.array([moving_average(np.abs(g) ** 2 * w, n) for g, w in zip(G, m)])
    s2 = np.array([moving_average(np.asarray(s) ** 2 * w, n) for s, w in zip(G_std, m)])
    f = np.zeros(G.shape)
    ok = identified & (a2 > 0)
    f[ok] = np.maximum(0.0, 1.0 - s2[ok] / a2[ok])
    return f
