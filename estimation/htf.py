"""The harmonic transfer function (HTF) of a linear time-periodic system.

Convention (SPEC section 3, paper eqs. 3-7): for an input ``u`` with
Fourier transform ``U`` and output ``y`` with ``Y``,

    Y(w) = sum_{k=-N..N} G_k(w) U(w - k wp),     G_k(w) = H_k(w - k wp),

where ``w`` is the *output* angular frequency (rad/s), ``wp = 2 pi / T`` and
``U(w - k wp)`` is the transform of ``u(t) exp(j k wp t)`` with ``t = 0`` at
cycle phase 0. Real systems satisfy ``G_{-k}(-w) = conj(G_k(w))``, which
:meth:`HTF.evaluate` uses for frequencies only their mirror covers.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class HTF:
    """Harmonic transfer functions on a uniform output-frequency grid.

    Attributes
    ----------
    harmonics : ndarray of int, shape (n_h,)
        ``k = -N..N``.
    omega : ndarray, shape (n_freq,)
        Uniform output angular-frequency grid ``w`` (rad/s).
    G : ndarray of complex, shape (n_h, n_freq)
        ``G[i, n] = G_{harmonics[i]}(omega[n])``.
    period : float
        ``T`` (s).
    identified : ndarray of bool, shape (n_h, n_freq)
        Where ``G`` was identified (the input had energy at ``w - k wp``).
        Elsewhere ``G`` is 0: an HTF predicts no response to input energy
        outside the band it was identified on.
    metadata : dict
    """

    harmonics: np.ndarray
    omega: np.ndarray
    G: np.ndarray
    period: float
    identified: np.ndarray = None
    metadata: dict = field(default_factory=dict)

    def __post_init__(self):
        self.harmonics = np.asarray(self.harmonics, dtype=int)
        self.omega = np.asarray(self.omega, dtype=float)
        self.G = np.asarray(self.G, dtype=complex)
        n_h = len(self.harmonics)
        if n_h % 2 != 1 or not np.array_equal(self.harmonics, np.arange(n_h) - n_h // 2):
            raise ValueError(f"harmonics must be -N..N (odd count), got {self.harmonics}")
        if self.G.shape != (n_h, len(self.omega)):
            raise ValueError(f"G has shape {self.G.shape}, expected {(n_h, len(self.omega))}")
        if len(self.omega) < 2 or np.ptp(np.diff(self.omega)) > 1e-9 * abs(self.omega[1] - self.omega[0]) + 1e-12:
            raise ValueError("omega must be a uniform increasing grid of at least 2 points")
        if not self.period > 0:
            raise ValueError(f"period={self.period!r} must be > 0 (s)")
        if self.identified is None:
            self.identified = self.G != 0
        self.identified = np.asarray(self.identified, dtype=bool)

    @property
    def n_harmonics(self) -> int:
        return len(self.harmonics)

    @property
    def omega_p(self) -> float:
        return 2 * np.pi / self.period

    @property
    def f_hz(self) -> np.ndarray:
        """The grid in Hz."""
        return self.omega / (2 * np.pi)

    def __repr__(self):
        return (f"HTF(n_h={self.n_harmonics}, omega=[{self.omega[0]:.4g}, {self.omega[-1]:.4g}] "
                f"rad/s x {len(self.omega)}, T={self.period:g} s)")

    def _interp(self, i, w):
        w0, dw = self.omega[0], self.omega[1] - self.omega[0]
        x = (w - w0) / dw
        inside = (x >= 0) & (x <= len(self.omega) - 1)
        j = np.clip(np.floor(x).astype(int), 0, len(self.omega) - 2)
        frac = x - j
        g = (1 - frac) * self.G[i, j] + frac * self.G[i, j + 1]
        return np.where(inside, g, 0.0), inside

    def evaluate(self, k: int, omega) -> np.ndarray:
        """``G_k(omega)`` at any real ``omega`` (rad/s), linearly interpolated.

        Frequencies outside the grid use ``conj(G_{-k}(-omega))``; where
        neither covers them the result is 0.
        """
        if abs(k) > self.n_harmonics // 2:
            raise ValueError(f"k={k} is outside the harmonics -{self.n_harmonics // 2}..{self.n_harmonics // 2}")
        w = np.asarray(omega, dtype=float)
        i = k + self.n_harmonics // 2
        g, inside = self._interp(i, w)
        gm, inside_m = self._interp(self.n_harmonics - 1 - i, -w)
        return np.where(inside, g, np.where(inside_m, np.conj(gm), 0.0))

    def predict(self, u, *, fs: float, t0: float = 0.0, pad_s: float | None = None) -> np.ndarray:
        """Output ``yhat`` for input samples ``u`` at rate ``fs`` (Hz) from time ``t0`` (s).

        ``Yhat(w) = sum_k G_k(w) U(w - k wp)`` on the FFT grid of the input
        zero-padded by ``pad_s`` (default: 30 periods or the record length,
        whichever is longer, so the response is a linear not a circular
        convolution; the system is assumed on its limit cycle before ``t0``).
        """
        u = np.asarray(u, dtype=float)
        if not (np.isfinite(fs) and fs > 0):
            raise ValueError(f"fs={fs!r} must be > 0 (Hz)")
        if u.ndim != 1 or not np.all(np.isfinite(u)):
            raise ValueError(f"u must be a one-dimensional array of finite samples (shape {u.shape})")
        n = len(u)
        pad = max(30 * self.period, n / fs) if pad_s is None else float(pad_s)
        n_fft = int(2 ** np.ceil(np.log2(n + int(pad * fs))))
        t = t0 + np.arange(n) / fs
        w = 2 * np.pi * np.fft.fftfreq(n_fft, 1 / fs)
        Y = np.zeros(n_fft, dtype=complex)
        for k in self.harmonics:
            Uk = np.fft.fft(u * np.exp(1j * k * self.omega_p * t), n_fft)
            Y += self.evaluate(int(k), w) * Uk
        return np.fft.ifft(Y)[:n].real

    def save(self, path) -> Path:
        """``.npz`` with keys ``omega``, ``harmonics``, ``G``, ``period``, ``identified``."""
        path = Path(path)
        np.savez(path, omega=self.omega, harmonics=self.harmonics, G=self.G, period=self.period,
                 identified=self.identified, metadata=json.dumps(self.metadata, default=float))
        return path

    @classmethod
    def load(cls, path) -> "HTF":
        with np.load(path) as f:
            missing = {"omega", "harmonics", "G", "period"} - set(f.files)
            if missing:
                raise ValueError(f"{path} is not an HTF file: it lacks {sorted(missing)}")
            ident = f["identified"] if "identified" in f.files else None
            meta = json.loads(str(f["metadata"])) if "metadata" in f.files else {}
            return cls(f["harmonics"], f["omega"], f["G"], float(f["period"]), ident, meta)

    def plot(self, harmonics=None, axes=None, label=None, **kw):
        """``|G_k|`` and phase over frequency (Hz), one column per harmonic.

        Returns the axes array (2 rows: magnitude, phase in degrees).
        """
        import matplotlib.pyplot as plt

        ks = list(harmonics) if harmonics is not None else [k for k in self.harmonics if abs(k) <= 2]
        if axes is None:
            _, axes = plt.subplots(2, len(ks), figsize=(3.2 * len(ks), 5), squeeze=False,
                                   sharex="col")
        for col, k in enumerate(ks):
            i = k + self.n_harmonics // 2
            g = np.where(self.identified[i], self.G[i], np.nan)
            axes[0, col].plot(self.f_hz, np.abs(g), label=label, **kw)
            axes[1, col].plot(self.f_hz, np.degrees(np.angle(g)), **kw)
            axes[0, col].set_title(f"k = {k}")
            axes[1, col].set_xlabel("output frequency (Hz)")
        axes[0, 0].set_ylabel("|G_k|")
        axes[1, 0].set_ylabel("phase (deg)")
        return axes
