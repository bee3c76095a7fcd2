"""Window spectra: whole-period windows, the modulated input spectra, a window's bins."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .record import Record, RecordError


def whole_periods(n_samples: int, period: float, fs: float) -> int:
    """Largest length <= n_samples that is (to the nearest sample) a whole number of periods."""
    per = period * fs
    m = int(np.floor((n_samples + 0.5) / per))
    if m < 1:
        raise RecordError(f"a window of {n_samples} samples is shorter than one period "
                          f"({per:.1f} samples of T = {period:g} s at {fs:g} Hz)")
    return int(round(m * per))


def modulated_spectra(u, t, harmonics, wp: float, m: int) -> np.ndarray:
    """Rows ``FFT(u exp(j k wp t))[:m]`` for each harmonic ``k``, shape (n_h, m).

    When the window is a whole number of periods (``P = L wp dt / 2 pi`` bins per
    harmonic, an integer) the modulation is a shift of one FFT by ``k P`` bins
    times ``exp(j k wp t[0])`` (the DFT's shift theorem); otherwise one FFT per
    harmonic.
    """
    L = len(u)
    harmonics = np.asarray(harmonics)
    P = L * wp * (t[1] - t[0]) / (2 * np.pi) if L > 1 else 0.0
    if L > 1 and abs(P - round(P)) < 1e-9 * max(1.0, P):
        shift = (np.arange(m)[None, :] - harmonics[:, None] * int(round(P))) % L
        return np.exp(1j * harmonics * wp * t[0])[:, None] * np.fft.fft(u)[shift]
    return np.array([np.fft.fft(u * np.exp(1j * k * wp * t))[:m] for k in harmonics])


def record_windows(record: Record, windows):
    """``[(start, stop)]`` sample ranges and whether they are steady-state windows."""
    n = len(record.t)
    if windows is None and record.steady is not None:
        windows = record.steady.windows_s
        steady = True
    else:
        steady = False
    if windows is None:
        return [(0, whole_periods(n, record.period, record.fs))], steady
    if isinstance(windows, (int, np.integer)):
        if windows < 1:
            raise ValueError(f"windows={windows} must be >= 1")
        L = n // int(windows)
        return [(i * L, (i + 1) * L) for i in range(int(windows))], steady
    out = []
    for a, b in windows:
        i0 = int(np.searchsorted(record.t, a - 0.5 * record.dt))
        out.append((i0, i0 + int(round((b - a) * record.fs))))
    lengths = {b - a for a, b in out}
    if len(lengths) != 1 or out[-1][1] > n:
        raise ValueError(f"windows must all have the same length inside the record, got {windows}")
    return out, steady


LINE_FLOOR = 1e-10  # of the largest input power, below which a bin carries no input line
# (spectra masked to their lines compare with it alone)


def input_lines(P) -> np.ndarray:
    """The bins of the input power ``P`` (any shape) that carry an input line of a periodic
    input: above ``LINE_FLOOR`` of the largest and 100 times the median (the leakage and
    noise between lines)."""
    return P > LINE_FLOOR * P.max() + 100 * np.median(P)


# kinds of the output lines of a steady-state window (Window.kind); OUT_OF_BAND: reached by
# the model's harmonics, but only through unknowns outside its band (not fitted); DRIFT: left
# out where a drift taken off the record stood far above the noise (SteadyWindows.unfit_lines)
FIT, TRUNCATED, DETECTION, EVEN, DC, OUT_OF_BAND, DRIFT = 0, 1, 2, 3, 4, 5, 6
UNREACHED = np.iinfo(np.int64).min  # Window.reach of a line no input line reaches


def line_reach(u, periods_in_window: int, m: int) -> np.ndarray:
    """For each output line ``l < m`` of a steady window, the harmonic ``k`` that carries an
    excited input line to it (``l = +-q + k K``), or ``UNREACHED``.

    The excited lines ``q`` are read off the input's own DFT
    (:func:`input_lines`), so no design file is needed.
    """
    q = np.flatnonzero(input_lines(np.abs(np.fft.rfft(u)) ** 2))
    K = int(periods_in_window)
    reach = np.full(m, UNREACHED, dtype=np.int64)
    ks = np.arange(-(m // K) - 2, m // K + 3)
    for sign in (1, -1):
        lines = sign * q[:, None] + ks[None, :] * K
        ok = (lines >= 0) & (lines < m)
        reach[lines[ok]] = np.broadcast_to(ks, lines.shape)[ok]
    return reach


@dataclass
class Window:
    """Spectra of one window on its own grid, and how they read the common grid."""

    U: np.ndarray  # (n_h, m) complex; None in a transient window once the problem is built
    Y: np.ndarray  # (m,) complex
    j: np.ndarray  # (m,) common-grid index at or below each bin
    frac: np.ndarray  # (m,) interpolation weight of j + 1
    L: int
    steady: bool
    excited: np.ndarray  # (m,) bool: rows that are fitted
    noise_rows: np.ndarray  # (m,) bool: unexcited lines that measure the noise (steady only)
    kind: np.ndarray = None  # (m,) int: FIT, TRUNCATED, DETECTION, EVEN, DC, OUT_OF_BAND or DRIFT (steady only)
    reach: np.ndarray = None  # (m,) int: the harmonic that reaches each line (steady only)
    group: tuple = (0, 0)  # (record, realisation): windows of one group repeat one input
    t0: float = 0.0  # s, the record's time at the window's first sample
    drift: np.ndarray = None  # (n_basis, m) complex: a transient window's drift columns, or None
