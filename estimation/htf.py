"""The harmonic transfer function (HTF) of a linear time-periodic system.

Convention (paper eqs. 3-7 and 17): for an input ``u`` with
Fourier transform ``U`` and output ``y`` with ``Y``,

    Y(w) = sum_{k=-N..N} G_k(w) U(w - k wp),     G_k(w) = H_k(w - k wp),

where ``w`` is the *output* angular frequency (rad/s), ``wp = 2 pi / T`` and
``U(w - k wp)`` is the transform of ``u(t) exp(j k wp t)`` with ``t = 0`` at
cycle phase 0. Real systems satisfy ``G_{-k}(-w) = conj(G_k(w))``, which
:meth:`HTF.evaluate` uses for frequencies only their mirror covers.
"""
from __future__ import annotations

import hashlib
import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.fft

from .atomic import atomic_write
from .marginal import MarginalMode


def check_n_harmonics(n_harmonics) -> int:
    """``n_harmonics`` as an int, or ValueError unless it is an odd integer >= 1."""
    if not (isinstance(n_harmonics, (int, np.integer)) and n_harmonics >= 1 and n_harmonics % 2 == 1):
        raise ValueError(f"n_harmonics={n_harmonics} must be an odd integer >= 1 (n_h = 2N + 1)")
    return int(n_harmonics)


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
    G_std : ndarray of float, shape (n_h, n_freq), optional
        Standard deviation of each estimated value, ``sqrt(E |G_hat -
        E G_hat|^2)`` (same unit as ``G``), from the noise of the data; 0 where
        not identified and for a model-based HTF. It does not cover the
        bias of regularisation or of the truncation to ``n_h`` harmonics.
    G_std_noise, G_std_nonlinear : ndarray of float, shape (n_h, n_freq), optional
        The parts of ``G_std`` from measurement noise and from stochastic
        nonlinear distortion (``G_std^2`` is their sum of squares), where the
        experiment separates them (steady blocks, ``P >= 2`` per
        realisation); None otherwise.
    lines : LineReport, optional
        Levels of the output lines of a periodic experiment
        (:class:`estimation.lines.LineReport`).
    marginal : MarginalMode, optional
        Of a system that keeps its own time (SPEC 14), its phase mode: poles at every ``j m
        wp`` (:class:`estimation.marginal.MarginalMode`), kept exactly; ``G`` holds the
        rest. :meth:`evaluate` and :meth:`steady_sinusoid` add the poles, :meth:`predict`
        integrates the phase in time.
    """

    harmonics: np.ndarray
    omega: np.ndarray
    G: np.ndarray
    period: float
    identified: np.ndarray = None
    metadata: dict = field(default_factory=dict)
    G_std: np.ndarray = None
    G_std_noise: np.ndarray = None
    G_std_nonlinear: np.ndarray = None
    lines: object = None
    marginal: MarginalMode | None = None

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
            raise ValueError(f"period={self.period} must be > 0 (s)")
        if self.identified is None:
            self.identified = self.G != 0
        self.identified = np.asarray(self.identified, dtype=bool)
        if self.G_std is None:
            self.G_std = np.zeros(self.G.shape)
        self.G_std = np.where(self.identified, np.asarray(self.G_std, dtype=float), 0.0)
        if self.G_std.shape != self.G.shape or np.any(self.G_std < 0) or not np.all(np.isfinite(self.G_std)):
            raise ValueError(f"G_std must be finite, >= 0 and of G's shape {self.G.shape}, "
                             f"got shape {self.G_std.shape}")
        for name in ("G_std_noise", "G_std_nonlinear"):
            v = getattr(self, name)
            if v is None:
                continue
            v = np.where(self.identified, np.asarray(v, dtype=float), 0.0)
            if v.shape != self.G.shape or np.any(v < 0) or not np.all(np.isfinite(v)):
                raise ValueError(f"{name} must be finite, >= 0 and of G's shape {self.G.shape}")
            setattr(self, name, v)
        if self.marginal is not None and not (isinstance(self.marginal, MarginalMode)
                                              and abs(self.marginal.period - self.period)
                                              <= 1e-9 * self.period):
            raise ValueError(f"marginal must be a MarginalMode of period {self.period}, not "
                             f"{self.marginal!r}")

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

    def grid_position(self, w):
        """Where the frequencies ``w`` (rad/s) fall on the grid, for :meth:`_interp`: a
        prediction evaluates every harmonic at the same ones."""
        w0, dw = self.omega[0], self.omega[1] - self.omega[0]
        x = (w - w0) / dw
        inside = (x >= 0) & (x <= len(self.omega) - 1)
        # only the frequencies on the grid: a prediction's FFT grid reaches far past it
        idx = np.flatnonzero(inside)
        xi = x.ravel()[idx]
        j = np.minimum(xi.astype(np.int64), len(self.omega) - 2)
        return w.shape, inside, idx, j, xi - j

    def _interp(self, i, w, values=None, at=None):
        values = self.G if values is None else values
        shape, inside, idx, j, frac = self.grid_position(w) if at is None else at
        g = np.zeros(shape, dtype=values.dtype)
        g.ravel()[idx] = (1 - frac) * values[i, j] + frac * values[i, j + 1]
        return g, inside

    def evaluate_std(self, k: int, omega) -> np.ndarray:
        """``G_std`` of harmonic ``k`` at ``omega`` (rad/s), interpolated as :meth:`evaluate`."""
        if abs(k) > self.n_harmonics // 2:
            raise ValueError(f"k={k} is outside the harmonics -{self.n_harmonics // 2}..{self.n_harmonics // 2}")
        return self._on_grid(k, np.asarray(omega, dtype=float), self.G_std, mirror=np.abs)

    def evaluate(self, k: int, omega) -> np.ndarray:
        """``G_k(omega)`` at any real ``omega`` (rad/s), linearly interpolated.

        Frequencies outside the grid use ``conj(G_{-k}(-omega))``; where
        neither covers them the result is 0. With a :attr:`marginal` mode its poles are
        added (infinite on a pole).
        """
        if abs(k) > self.n_harmonics // 2:
            raise ValueError(f"k={k} is outside the harmonics -{self.n_harmonics // 2}..{self.n_harmonics // 2}")
        w = np.asarray(omega, dtype=float)
        g = self._evaluate_grid(k, w)
        return g if self.marginal is None else g + self.marginal.pole_part(k, w)

    def _evaluate_grid(self, k: int, w, at=None) -> np.ndarray:
        """``G_k`` at ``w`` off the marginal mode (see :meth:`_on_grid`)."""
        return self._on_grid(k, w, self.G, mirror=np.conj, at=at)

    def _on_grid(self, k: int, w, values, mirror, at=None) -> np.ndarray:
        """Harmonic ``k`` of ``values`` (``G`` or ``G_std``) at ``w``, interpolated, and off
        the grid ``mirror`` of harmonic ``-k`` at ``-w`` (``np.conj`` for ``G``; for
        ``G_std``, real, ``np.abs``); 0 where neither covers ``w``. ``at``: the grid
        positions of ``w`` and of ``-w`` (:meth:`grid_position`), when known."""
        i = k + self.n_harmonics // 2
        at_w, at_m = (None, None) if at is None else at
        g, inside = self._interp(i, w, values, at=at_w)
        gm, inside_m = self._interp(self.n_harmonics - 1 - i, -w, values, at=at_m)
        return np.where(inside, g, np.where(inside_m, mirror(gm), 0.0))

    def to_frd(self, k: int = 0, *, smooth: bool = True):
        """``G_k`` as python-control's ``FrequencyResponseData`` over its identified band.

        Indexed by the input frequency ``nu = omega - k wp > 0`` (rad/s): the
        response is the output at ``nu + k wp`` per unit input at ``nu``, so
        ``k = 0`` is the usual frequency response. ``smooth`` lets control
        interpolate between grid points. Needs the optional extra
        (``pip install -e ".[control]"``).
        """
        try:
            import control
        except ImportError:
            raise ImportError("HTF.to_frd needs python-control: pip install -e '.[control]'") from None
        if abs(k) > self.n_harmonics // 2:
            raise ValueError(f"k={k} is outside the harmonics -{self.n_harmonics // 2}..{self.n_harmonics // 2}")
        if self.marginal is not None:
            raise ValueError("an HTF with a marginal mode (poles on the imaginary axis) has no "
                             "frequency response data there: use evaluate")
        i = k + self.n_harmonics // 2
        nu = self.omega - k * self.omega_p
        sel = self.identified[i] & (nu > 0)
        if sel.sum() < 2:
            raise ValueError(f"G_{k} is identified at fewer than 2 positive input frequencies")
        return control.FrequencyResponseData(self.G[i, sel], nu[sel], smooth=smooth)

    def harmonic_matrix(self, nu: float) -> np.ndarray:
        """``H(nu)[n, m] = G_(n-m)(nu + n wp)`` for ``n, m = -M..M`` (``nu`` in rad/s), the
        lines from the input's ``nu + m wp`` to the output's ``nu + n wp``
        (:mod:`estimation.closed_loop`)."""
        from .closed_loop import harmonic_matrices

        return harmonic_matrices(self, [float(nu)])[0]

    def feedback(self, controller, *, delay_samples: int = 0, fs: float | None = None) -> "HTF":
        """The closed loop ``u = r - c y`` from the reference ``r`` to ``y``, as an HTF.

        ``controller``: a gain (with ``fs``, a digital one: ``delay_samples`` of delay and a
        first-order hold at ``fs`` Hz), an :class:`estimation.closed_loop.DigitalGain` or a
        python-control ``TransferFunction`` / ``StateSpace``. An unstable closed loop is
        refused (:func:`estimation.closed_loop.closed_loop_htf`).
        """
        from .closed_loop import DigitalGain, closed_loop_htf

        if self.marginal is not None:
            raise ValueError("feedback around an HTF with a marginal mode (a system that keeps "
                             "its own time) is not built: its poles sit on the Nyquist contour")
        if np.isscalar(controller) and fs is not None:
            controller = DigitalGain(float(controller), delay_samples, fs, True)
        elif delay_samples:
            raise ValueError(f"delay_samples={delay_samples} needs a gain and fs (the "
                             "controller's rate)")
        return closed_loop_htf(self, controller)

    def predict(self, u, *, fs: float, t0: float = 0.0, pad_s: float | None = None,
                return_std: bool = False):
        """Output ``yhat`` for input samples ``u`` at rate ``fs`` (Hz) from time ``t0`` (s).

        ``Yhat(w) = sum_k G_k(w) U(w - k wp)`` on the FFT grid of the input
        zero-padded by ``pad_s`` (default: 30 periods or the record length,
        whichever is longer, so the response is a linear not a circular
        convolution; the system is assumed on its limit cycle before ``t0``).

        With ``return_std`` also ``yhat_std`` (same shape), the standard
        deviation of ``yhat`` that ``G_std`` gives: ``yhat_std(t)^2 = sum_k
        |e_k(t)|^2`` with ``e_k`` the inverse transform of ``G_std,k U_k``.
        By Parseval its time sum is exact whatever the errors' correlation
        across frequency; in time it spreads the error as a coherent one
        would (errors of different harmonics taken as independent).

        With a :attr:`marginal` mode its part is integrated in time
        (:meth:`~estimation.marginal.MarginalMode.response`, ``phi(t0) = 0``) and added.
        """
        u = np.asarray(u, dtype=float)
        if not (np.isfinite(fs) and fs > 0):
            raise ValueError(f"fs={fs} must be > 0 (Hz)")
        if u.ndim != 1 or not np.all(np.isfinite(u)):
            raise ValueError(f"u must be a one-dimensional array of finite samples (shape {u.shape})")
        n = len(u)
        pad = max(30 * self.period, n / fs) if pad_s is None else float(pad_s)
        n_fft = prediction_length(n + int(pad * fs), self.period * fs)
        w = 2 * np.pi * np.fft.fftfreq(n_fft, 1 / fs)
        # G_k is zero off its grid and the grid's mirror: only those bins are summed
        sel = np.flatnonzero(np.abs(w) <= np.max(np.abs(self.omega)))
        lines = input_lines(u, fs, t0, self.omega_p, n_fft, sel)
        Y = np.zeros(n_fft, dtype=complex)
        V = np.zeros(n_fft)
        ws = w[sel]
        at = (self.grid_position(ws), self.grid_position(-ws))
        for k in self.harmonics:
            Uk = lines(int(k))
            Y[sel] += self._evaluate_grid(int(k), ws, at) * Uk
            if return_std:
                E = np.zeros(n_fft, dtype=complex)
                E[sel] = self._on_grid(int(k), ws, self.G_std, np.abs, at) * Uk
                V += np.abs(np.fft.ifft(E)) ** 2
        yhat = np.fft.ifft(Y)[:n].real
        if self.marginal is not None:
            yhat = yhat + self.marginal.response(u, fs, t0, self.n_harmonics)
        if not return_std:
            return yhat
        return yhat, np.sqrt(V[:n])

    def steady_sinusoid(self, f_hz: float, t, *, amplitude: float = 1.0, t_start: float = 0.0):
        """Exact steady-state response to ``amplitude sin(2 pi f_hz (t - t_start))``.

        A sinusoid of angular frequency ``w`` modulated by ``exp(j k wp t)``
        has lines at ``+-w + k wp`` only, so the LTP response is, with no
        window and no leakage (SPEC 11),

            yhat(t) = sum_k A/(2j) [G_k(w + k wp) e^{j(w + k wp) t} e^{-j w t_s}
                                   - G_k(-w + k wp) e^{j(-w + k wp) t} e^{j w t_s}],

        real by the symmetry ``G_-k(-w) = conj(G_k(w))``. ``t`` in s (cycle
        phase 0 at ``t = 0``); valid once the start-up transient has decayed.
        """
        if not (np.isfinite(f_hz) and f_hz > 0):
            raise ValueError(f"f_hz={f_hz} must be > 0 (Hz)")
        t = np.asarray(t, dtype=float)
        w = 2 * np.pi * f_hz
        # sum_k g_k e^{j k wp t} by Horner's rule in z = e^{j wp t} (|z| = 1: the rounding
        # grows as n_h eps), 3 exponentials over t instead of 2 n_h
        z = np.exp(1j * self.omega_p * t)
        s_plus = np.zeros(t.shape, dtype=complex)
        s_minus = np.zeros(t.shape, dtype=complex)
        for k in self.harmonics[::-1]:
            wk = k * self.omega_p
            g_plus, g_minus = self.evaluate(int(k), np.array([w + wk, -w + wk]))
            s_plus *= z
            s_plus += g_plus
            s_minus *= z
            s_minus += g_minus
        carrier = np.exp(1j * w * (t - t_start))
        y = (carrier * s_plus - np.conj(carrier) * s_minus) * np.exp(1j * self.harmonics[0] * self.omega_p * t)
        return (amplitude / 2j * y).real

    def save(self, path) -> Path:
        """``.npz`` with keys ``omega``, ``harmonics``, ``G``, ``G_std``, ``period``, ``identified``.

        Written to a temporary file and renamed: an interrupted save leaves no partial file.
        """
        extra = {k: getattr(self, k) for k in ("G_std_noise", "G_std_nonlinear")
                 if getattr(self, k) is not None}
        if self.lines is not None:
            extra.update(self.lines.to_arrays())
        if self.marginal is not None:
            extra.update(self.marginal.to_arrays())
        return atomic_write(path, lambda fh: np.savez(
            fh, omega=self.omega, harmonics=self.harmonics, G=self.G, period=self.period,
            identified=self.identified, G_std=self.G_std,
            metadata=json.dumps(self.metadata, default=float), **extra))

    @classmethod
    def load(cls, path) -> "HTF":
        """Read an HTF written by :meth:`save`; ValueError naming the file if it is not one."""
        if not Path(path).exists():
            raise FileNotFoundError(f"no such HTF file: {path}")
        if not zipfile.is_zipfile(path):
            raise ValueError(f"{path} is not an HTF file: an HTF is the .npz that HTF.save "
                             "(vhop identify --out) writes")
        with np.load(path) as f:
            missing = {"omega", "harmonics", "G", "period"} - set(f.files)
            if missing:
                raise ValueError(f"{path} is not an HTF file: it lacks {sorted(missing)}")
            ident = f["identified"] if "identified" in f.files else None
            meta = json.loads(str(f["metadata"])) if "metadata" in f.files else {}
            std = f["G_std"] if "G_std" in f.files else None
            parts = {k: f[k] for k in ("G_std_noise", "G_std_nonlinear") if k in f.files}
            if "lines_f_hz" in f.files:
                from .lines import LineReport
                parts["lines"] = LineReport.from_arrays(f)
            parts["marginal"] = MarginalMode.from_arrays(f, float(f["period"]))
            return cls(f["harmonics"], f["omega"], f["G"], float(f["period"]), ident, meta, std,
                       **parts)

    def plot(self, harmonics=None, ax=None, label=None, band_sigmas: float = 2.0, **kw):
        """``|G_k|`` and phase over frequency (Hz), one column per harmonic.

        Where ``G_std`` is non-zero, ``|G_k| +- band_sigmas G_std`` is shaded;
        where the noise and nonlinear parts are known, they are drawn as thin
        lines (``G_std_noise``, dotted; ``G_std_nonlinear``, dashed).
        ``ax``: an array of axes (2 rows, one column per harmonic) to draw on.
        Returns the axes array (2 rows: magnitude, phase in degrees).
        """
        import matplotlib.pyplot as plt

        ks = list(harmonics) if harmonics is not None else [k for k in self.harmonics if abs(k) <= 2]
        if ax is None:
            _, ax = plt.subplots(2, len(ks), figsize=(3.2 * len(ks), 5), squeeze=False,
                                 sharex="col")
        for col, k in enumerate(ks):
            i = k + self.n_harmonics // 2
            g = np.where(self.identified[i], self.G[i], np.nan)
            (line,) = ax[0, col].plot(self.f_hz, np.abs(g), label=label, **kw)
            if np.any(self.G_std[i] > 0):
                s = band_sigmas * np.where(self.identified[i], self.G_std[i], np.nan)
                ax[0, col].fill_between(self.f_hz, np.maximum(np.abs(g) - s, 0), np.abs(g) + s,
                                        color=line.get_color(), alpha=0.25, lw=0)
            for part, ls in ((self.G_std_noise, ":"), (self.G_std_nonlinear, "--")):
                if part is not None and np.any(part[i] > 0):
                    ax[0, col].plot(self.f_hz, np.where(self.identified[i], part[i], np.nan), ls=ls,
                                    lw=0.8, color=line.get_color())
            ax[1, col].plot(self.f_hz, np.degrees(np.angle(g)), **kw)
            ax[0, col].set_title(f"k = {k}")
            ax[1, col].set_xlabel("output frequency (Hz)")
        ax[0, 0].set_ylabel("|G_k|")
        ax[1, 0].set_ylabel("phase (deg)")
        return ax


def prediction_length(n_min: int, samples_per_period: float) -> int:
    """The FFT length of a prediction of at least ``n_min`` samples: a fast multiple of the
    period where it holds a whole number of samples (then a modulation by ``exp(j k wp
    t)`` is a shift by whole bins, one FFT for every harmonic), else a power of 2."""
    per = float(samples_per_period)
    if per >= 1 and abs(per - round(per)) <= 1e-9 * per:
        per = int(round(per))
        return per * scipy.fft.next_fast_len(-(-int(n_min) // per))
    return int(2 ** np.ceil(np.log2(n_min)))


_SPECTRA: dict = {}
SPECTRA_CACHE_BYTES = 2 ** 28  # at most 256 MB of one input's spectra are kept


def clear_input_cache():
    """Forget the last input's cached spectra (a benchmark's cold start)."""
    _SPECTRA.clear()


def input_lines(u, fs: float, t0: float, omega_p: float, n_fft: int, sel):
    """``k -> FFT(u exp(j k wp t), n_fft)[sel]``, ``t = t0 + m / fs``.

    Where ``wp`` is a whole number ``q`` of the FFT's bins (:func:`prediction_length`) the
    modulated transform is the plain one shifted by ``k q`` bins times ``exp(j k wp t0)``:
    one FFT. Otherwise one FFT per harmonic, cached for the last input (the HTFs of a
    sweep all predict the same test input); a long input's spectra (a training record at
    2^20 bins) are not kept beyond ``SPECTRA_CACHE_BYTES``."""
    q = n_fft * omega_p / (2 * np.pi * fs)
    aligned = abs(q - round(q)) <= 1e-9 * q
    # a digest of the samples, read in place: the cache keeps no copy of the input
    digest = hashlib.blake2b(np.ascontiguousarray(u).view(np.uint8), digest_size=16).digest()
    key = (digest, float(fs), float(t0), float(omega_p), int(n_fft), aligned)
    if _SPECTRA.get("key") != key:
        _SPECTRA.clear()
        _SPECTRA["key"] = key
    if aligned:
        if "base" not in _SPECTRA:
            U0 = np.fft.fft(u, n_fft)
            U0.setflags(write=False)
            _SPECTRA["base"] = U0
        U0, q = _SPECTRA["base"], int(round(q))
        return lambda k: np.exp(1j * k * omega_p * t0) * U0[(sel - k * q) % n_fft]
    t = t0 + np.arange(len(u)) / fs

    def spectrum(k: int) -> np.ndarray:
        if k in _SPECTRA:
            return _SPECTRA[k][sel]
        Uk = np.fft.fft(u * np.exp(1j * k * omega_p * t), n_fft)
        if len(_SPECTRA) * Uk.nbytes <= SPECTRA_CACHE_BYTES:  # the key and the spectra so far
            Uk.setflags(write=False)
            _SPECTRA[k] = Uk
        return Uk[sel]

    return spectrum
