"""HTF estimation as one regularised, sparse quadratic program (paper eqs. 8-12).

Siddiqi's estimator, on one or several records of the same system. Every
record is cut into windows (by default the whole record, trimmed to a whole
number of periods); window ``r`` has its own DFT grid ``w_m = 2 pi m / (L_r
dt)`` on which, exactly for the periodic extension of the window,

    Y_r(w_m) = sum_k G_k(w_m) U_{r,k}(w_m) + F_r(w_m),

with ``U_{r,k}`` the window DFT of ``u(t) exp(j k wp t)`` (``t`` absolute, so
the shift by ``k wp`` is exact) and ``F_r`` the free response at the wrap.
The unknowns ``G_k`` live on one common grid, that of the longest window
(``df = 1 / L_max`` Hz); a shorter window reads them by linear interpolation.
The estimate minimises

    J = 1/(R s) sum_r sum_m |Y_r - sum_k G_k U_{r,k} - F_r|^2
        + alpha / df^4 sum_k sum_n |Gt_k(w_{n-1}) - 2 Gt_k(w_n) + Gt_k(w_{n+1})|^2,

``s`` the mean input power per entry, ``alpha`` in Hz^4 (the penalty is the
discretised integral of ``|d^2 Gt_k / df^2|^2``, the same smoothness on any
grid). ``Gt_k = d(w) G_k`` with ``d`` a *peak prior*: for an orbit with
Floquet exponents ``lambda``, every ``G_k`` has poles at the output
frequencies ``Im(lambda) + m wp`` of half-width ``-Re(lambda)`` (about
0.08 Hz on the VHOP), and ``d(w) = prod_m (j (w - w_m) - Re lambda) /
(j (w - w_m) + Sigma)`` trades each narrow pole for one ``Sigma`` wide, so a
penalty large enough to average noise leaves the peaks intact. Unknowns
exist only where the input has energy, ``|w_n - k wp| <= 2 pi band_hz``;
elsewhere ``G_k`` is 0 and unidentified. The normal matrix is block-banded
and is solved by a banded Cholesky; the free response adds a few dense
columns per window, eliminated by a Schur complement.

Free response. It follows the orbit's Floquet modes; given
``floquet_multipliers`` it is ``sum_p c_p exp(p t)`` on their exponents
(see :func:`floquet_poles`). A periodic experiment in steady state (a
record whose metadata carries ``steady_windows_s``, as
:func:`estimation.signals.multisine` makes) has none.

Uncertainty. The estimate is linear in ``Y``: ``theta = K^-1 A^H Y``. With
independent noise of variance ``s_m^2`` on each DFT bin the covariance is
``K^-1 A^H S A K^-1``; ``G_std`` is its diagonal (per complex value,
``sqrt(E |G_hat - E G_hat|^2)``), computed by propagating random bin noise
of the estimated variance through the same factorisation. ``s_m^2`` is
estimated from the data: the residual power, smoothed over 0.5 Hz of output
frequency and divided by the residual fraction a pure-noise record leaves
(``diag (I - H)(I - H)^H``, from the same random probes). What ``G_std``
covers: measurement noise, and whatever else the residual holds (nonlinear
distortion). What it does not: the bias of the penalty (``alpha K^-1
D^T D theta``; its plug-in size is reported as ``bias_over_std``) and the
truncation to ``n_h`` harmonics.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Sequence, get_args

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .htf import HTF, check_n_harmonics
from .record import Record, RecordError

Solver = Literal["scipy", "casadi"]
SOLVERS = get_args(Solver)
Smoothness = Literal["relative", "uniform"]
SMOOTHNESS = get_args(Smoothness)
InputNoise = Literal["ignore", "correct"]
INPUT_NOISE = get_args(InputNoise)

PEAK_PRIOR_WIDTH_HZ = 0.5  # Sigma / 2 pi: the width a narrow pole is traded for
NOISE_SMOOTH_HZ = 0.5  # smoothing of the residual power for the noise level
MU_HARMONICS = 11  # harmonics of the estimate that finds the slow multiplier
AUTO_MU_ALPHA = 1e-7  # alpha (Hz^4) used to estimate the multiplier when alpha is "auto"


@dataclass
class EstimateInfo:
    """How an estimate was made: grid, sizes, the ``alpha`` used, GCV scores, noise."""

    alpha: float
    band_hz: float
    n_windows: int
    window_s: float
    df_hz: float
    n_unknowns: int
    solver: str
    cv_alphas: list = field(default_factory=list)
    cv_scores: list = field(default_factory=list)
    floquet_multipliers: list = field(default_factory=list)
    n_records: int = 1
    peak_prior: bool = False
    noise_rms_per_bin: float = float("nan")
    effective_parameters: float = float("nan")
    bias_over_std: float = float("nan")
    input_noise_variance: float = 0.0

    def to_dict(self) -> dict:
        return {k: (v if not isinstance(v, np.ndarray) else v.tolist()) for k, v in self.__dict__.items()}


def detect_band_hz(record: Record, energy_fraction: float = 1 - 1e-4) -> float:
    """Input frequency (Hz) below which ``energy_fraction`` of the input's signal energy lies.

    The input's noise floor (the median power of its upper half band, where
    an identification input has no energy) is taken off first, so white
    measurement noise on ``u`` does not push the band to Nyquist.
    """
    P = np.abs(np.fft.rfft(record.u)) ** 2
    f = np.fft.rfftfreq(len(record.u), record.dt)
    if not P.any():
        raise RecordError("the input u is identically zero: nothing to identify")
    floor = input_noise_floor(record)
    n_s = max(1, int(round(1.0 / (f[1] - f[0]))))  # 1 Hz of smoothing
    excess = np.convolve(P, np.ones(n_s) / n_s, mode="same") - 10 * floor
    c = np.cumsum(np.where(excess > 0, P, 0.0))
    return float(f[np.searchsorted(c, energy_fraction * c[-1])])


def input_noise_floor(record: Record) -> float:
    """Mean ``|DFT(u)|^2`` of white noise on ``u``, from the upper half band.

    The median of an exponential variable is ``ln 2`` times its mean; an
    input that is exactly zero there (a simulated, noise-free one) gives 0.
    """
    P = np.abs(np.fft.rfft(record.u)) ** 2
    upper = P[len(P) // 2:]
    return float(np.median(upper) / np.log(2)) if len(upper) else 0.0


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


def _windows(record: Record, windows):
    """``[(start, stop)]`` sample ranges and whether they are steady-state windows."""
    n = len(record.t)
    if windows is None and record.metadata.get("steady_windows_s"):
        windows = record.metadata["steady_windows_s"]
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


def check_same_system(records: Sequence[Record]):
    """Refuse records that disagree in period or sample rate (names both values)."""
    a = records[0]
    for i, r in enumerate(records[1:], start=1):
        if abs(r.period - a.period) > 1e-9 * a.period:
            raise RecordError(f"record {i} has period {r.period:g} s, record 0 has {a.period:g} s: "
                              "records of one estimate must come from the same orbit")
        if abs(r.fs - a.fs) > 1e-6 * a.fs:
            raise RecordError(f"record {i} is sampled at {r.fs:g} Hz, record 0 at {a.fs:g} Hz: "
                              "resample them to one rate first")


def peak_prior(omega, exponents, width_hz: float = PEAK_PRIOR_WIDTH_HZ) -> np.ndarray:
    """``d(w)`` on ``omega`` (rad/s) for the Floquet exponents ``lambda`` (rad/s).

    ``prod (j (w - w_m) - Re lambda) / (j (w - w_m) + Sigma)`` over the
    output frequencies ``w_m = +-Im(lambda) + m wp`` that ``exponents``
    list (with their mirror images, so ``d(-w) = conj(d(w))``).
    """
    lam = np.asarray(exponents, complex)
    sig = 2 * np.pi * width_hz
    w_m = np.concatenate([lam.imag, -lam.imag])
    s_m = np.concatenate([-lam.real, -lam.real])
    _, first = np.unique(np.round(w_m, 9), return_index=True)
    d = np.ones(len(omega), complex)
    for w, s in zip(w_m[first], s_m[first]):
        d *= (1j * (omega - w) + s) / (1j * (omega - w) + sig)
    return d


@dataclass
class _Window:
    """Spectra of one window on its own grid, and how they read the common grid."""

    U: np.ndarray  # (n_h, m) complex
    Y: np.ndarray  # (m,) complex
    j: np.ndarray  # (m,) common-grid index at or below each bin
    frac: np.ndarray  # (m,) interpolation weight of j + 1
    L: int
    steady: bool
    excited: np.ndarray  # (m,) bool: rows that are fitted
    noise_rows: np.ndarray  # (m,) bool: unexcited lines that measure the noise (steady only)


class HTFProblem:
    """The spectra, the unknown set and the normal equations of one estimate.

    Parameters
    ----------
    records : list of Record
        Same period and sample rate (see :func:`check_same_system`).
    n_harmonics : int
        ``n_h`` (odd).
    band_hz : float
        Input band (Hz) of the unknowns.
    windows : None, int or list of (start_s, stop_s)
        Applied to every record (see :func:`estimate_htf`).
    peak_exponents : array_like of complex, optional
        Floquet exponents (rad/s) for the peak prior; None: ``d = 1``.
    input_noise_variance : float
        Mean ``|DFT(u)|^2`` of white noise on the input; its expected
        contribution to the normal matrix is taken off (errors in variables).
    linsol : str
        CasADi ``Linsol`` plugin used with ``solver="casadi"`` (e.g. "csparse", "ma27").
    """

    def __init__(self, records, n_harmonics: int, band_hz: float, windows=None, *,
                 peak_exponents=None, input_noise_variance: float = 0.0, linsol: str = "csparse"):
        self.linsol = linsol
        records = list(records)
        rec0 = records[0]
        self.period = rec0.period
        self.fs = rec0.fs
        N = (n_harmonics - 1) // 2
        self.harmonics = np.arange(-N, N + 1)
        n_h = len(self.harmonics)
        wp = 2 * np.pi / self.period
        spans = []
        for rec in records:
            wins, steady = _windows(rec, windows)
            spans += [(rec, a, b, steady) for a, b in wins]
        L_max = max(b - a for _, a, b, _ in spans)
        self.df_hz = self.fs / L_max
        f_top = N / self.period + band_hz
        n_bins = int(np.floor(f_top / self.df_hz)) + 2
        self.omega = 2 * np.pi * self.df_hz * np.arange(n_bins)
        self.active = np.abs(self.omega[None, :] - self.harmonics[:, None] * wp) <= 2 * np.pi * band_hz
        self.index = -np.ones(self.active.shape, dtype=np.int64)
        order = np.argwhere(self.active.T)  # bin-major ordering keeps the normal matrix banded
        self.index[order[:, 1], order[:, 0]] = np.arange(len(order))
        self.n_unknowns = len(order)
        self.windows = []
        for rec, a, b, steady in spans:
            L = b - a
            df = self.fs / L
            m = int(np.floor(f_top / df)) + 1
            U = modulated_spectra(rec.u[a:b], rec.t[a:b], self.harmonics, wp, m)
            x = np.arange(m) * (df / self.df_hz)
            j = np.floor(x + 1e-9).astype(np.int64)
            frac = x - j
            frac[frac < 1e-9] = 0.0
            excited, noise_rows = np.ones(m, bool), np.zeros(m, bool)
            if steady:
                # periodic input in steady state: only lines that carry input through some
                # harmonic are fitted; the others measure noise and distortion
                P = np.abs(U) ** 2
                excited = np.any(P > 1e-10 * P.max() + 100 * np.median(P), axis=0)
                U[:, ~excited] = 0
                odd = np.arange(m) % 2 == 1
                odd_design = not np.any(excited & ~odd)
                noise_rows = ~excited & (odd if odd_design else True)
                noise_rows[0] = False
            self.windows.append(_Window(U, np.fft.fft(rec.y[a:b])[:m], j, frac, L, steady,
                                        excited, noise_rows))
        self.n_windows = len(self.windows)
        self.window_s = L_max / self.fs
        self.n_rows = sum(len(w.Y) for w in self.windows)
        self.fit_rows = np.concatenate([w.excited for w in self.windows])
        self.noise_rows = np.concatenate([w.noise_rows for w in self.windows])
        self.steady_rows = np.concatenate([np.full(len(w.Y), w.steady) for w in self.windows])
        self.prior = (np.ones(n_bins, complex) if peak_exponents is None
                      else peak_prior(self.omega, peak_exponents))
        self.A, A_noise = self._design(noise_design=bool(input_noise_variance))
        if self.A.nnz == 0:
            raise RecordError("the input has no energy in the band asked for")
        self.P = self._symmetry_map()
        self.set_penalty_weight(None)
        Kc = (self.A.conj().T @ self.A).tocsr()
        if input_noise_variance:
            Kc = Kc - input_noise_variance * self.norm * (A_noise.conj().T @ A_noise)
        self.data_normal = (self.P.T @ _real_form(Kc) @ self.P).tocsc()
        self.Ys = np.concatenate([w.Y for w in self.windows]) * np.sqrt(self.norm)
        self.set_poles(None)

    def _design(self, noise_design: bool = False):
        """Complex sparse ``A`` (window bins x unknowns), scaled by ``sqrt(1/(R s))``.

        With ``noise_design`` also ``A_noise`` (else None): the same with every
        input value replaced by 1, so that ``s_u^2 A_noise^H A_noise`` is the
        expected part of ``A^H A`` that white input noise of bin variance
        ``s_u^2`` adds.
        """
        rows, cols, vals, ones, raw = [], [], [], [], []
        offset = 0
        n_g = len(self.omega)
        for w in self.windows:
            m = np.arange(len(w.Y))
            for a, coef in ((0, 1 - w.frac), (1, w.frac)):
                jj = w.j + a
                ok = (coef > 0) & (jj < n_g)
                if not ok.any():
                    continue
                for i in range(len(self.harmonics)):
                    idx = np.where(ok, self.index[i, np.minimum(jj, n_g - 1)], -1)
                    sel = idx >= 0
                    c = coef[sel] / self.prior[jj[sel]]
                    rows.append(offset + m[sel])
                    cols.append(idx[sel])
                    vals.append(w.U[i, sel] * c)
                    ones.append(c)
                    raw.append(w.U[i, sel] * coef[sel])
            offset += len(w.Y)
        rows, cols = np.concatenate(rows), np.concatenate(cols)
        vals, ones = np.concatenate(vals), np.concatenate(ones)
        shape = (self.n_rows, self.n_unknowns)
        scale = float(np.mean(np.abs(np.concatenate(raw)) ** 2))
        if scale == 0:
            raise RecordError("the input has no energy in the band asked for")
        self.norm = 1.0 / (self.n_windows * scale)
        r = np.sqrt(self.norm)
        A = sp.csr_matrix((vals * r, (rows, cols)), shape=shape)
        A_noise = sp.csr_matrix((ones, (rows, cols)), shape=shape) if noise_design else None
        return A, A_noise

    def set_poles(self, transient_poles):
        """Use the free-response exponents ``transient_poles`` (rad/s), or none."""
        # Free response of each window, sum_p c_{r,p} exp(p t): its DFT on the
        # window grid in closed form (a geometric sum; exp(-j w_m L dt) = 1).
        poles = np.zeros(0, complex) if transient_poles is None else np.asarray(transient_poles, complex)
        # Poles far outside the grid give nearly collinear, smooth columns:
        # keep those within 1 Hz of [0, f_top] (the conjugate relaxation covers
        # the mirror images, since only w >= 0 is fitted).
        margin = 2 * np.pi * 1.0
        poles = poles[(poles.imag >= -margin) & (poles.imag <= self.omega[-1] + margin)]
        self.poles = poles
        dt = 1.0 / self.fs
        n_p = len(poles)
        col, offset = 0, 0
        rows, cols, vals = [], [], []
        for w in self.windows:
            m = len(w.Y)
            if n_p and not w.steady:
                om = 2 * np.pi * self.fs / w.L * np.arange(m)
                Phi = (1 - np.exp(poles * w.L * dt))[:, None] / (
                    1 - np.exp((poles[:, None] - 1j * om[None, :]) * dt))
                rr, cc = np.meshgrid(offset + np.arange(m), col + np.arange(n_p), indexing="ij")
                rows.append(rr.ravel())
                cols.append(cc.ravel())
                vals.append(Phi.T.ravel())
                col += n_p
            offset += m
        self.n_c = col
        if col:
            self.Ac = sp.csr_matrix((np.concatenate(vals) * np.sqrt(self.norm),
                                     (np.concatenate(rows), np.concatenate(cols))),
                                    shape=(self.n_rows, col))
            Kgc = (self.A.conj().T @ self.Ac).toarray()
            self.Kgc = np.asarray(self.P.T @ _real_form_dense(Kgc))
            Kcc = (self.Ac.conj().T @ self.Ac).toarray()
            self.Kcc = _real_form_dense(Kcc)
        else:
            self.Ac = sp.csr_matrix((self.n_rows, 0), dtype=complex)
        self._schur = {}

    # Real form: complex unknown j is (Re, Im) at rows 2j, 2j+1.
    def _symmetry_map(self):
        """``z = P theta``: at w = 0, ``G_-k = conj(G_k)`` and ``G_0`` is real."""
        n_h = len(self.harmonics)
        c = n_h // 2
        idx0 = self.index[:, 0]
        free = np.ones(2 * self.n_unknowns, dtype=bool)
        mirror = {}
        for i in range(n_h):
            if idx0[i] < 0:
                continue
            if i < c:  # k < 0: the mirror of k > 0
                free[2 * idx0[i]] = free[2 * idx0[i] + 1] = False
                mirror[2 * idx0[i]] = (2 * idx0[n_h - 1 - i], 1.0)
                mirror[2 * idx0[i] + 1] = (2 * idx0[n_h - 1 - i] + 1, -1.0)
            elif i == c:
                free[2 * idx0[i] + 1] = False
        theta_of = -np.ones(2 * self.n_unknowns, dtype=np.int64)
        theta_of[free] = np.arange(int(free.sum()))
        z = np.flatnonzero(free)
        rows = [z] + [[zr] for zr in mirror]
        cols = [theta_of[z]] + [[theta_of[src]] for src, _ in mirror.values()]
        vals = [np.ones(len(z))] + [[sign] for _, sign in mirror.values()]
        return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                             shape=(2 * self.n_unknowns, int(free.sum())))

    def set_penalty_weight(self, weight=None):
        """Weight the curvature penalty per harmonic and bin (``weight`` (n_h, n_bins) > 0)."""
        self.penalty = self.P.T @ self._curvature(weight) @ self.P
        self._factors, self._schur = {}, {}

    def _curvature(self, weight=None):
        """``D2^T W D2 / df^4`` in real form, stencils crossing w = 0 through the mirror."""
        n_h = len(self.harmonics)
        n_bins = len(self.omega)
        rows, cols, vals = [], [], []
        r = 0
        for i in range(n_h):
            # value of harmonic i at bin m < 0 is conj of harmonic n_h-1-i at -m
            ext = np.concatenate([self.index[n_h - 1 - i, 2:0:-1], self.index[i]])
            sgn = np.concatenate([-np.ones(2), np.ones(n_bins)])
            ok = (ext[:-2] >= 0) & (ext[1:-1] >= 0) & (ext[2:] >= 0)
            n = np.flatnonzero(ok)
            m = len(n)
            # the stencil centred on bin n - 1 (bin 0 for the one centred on the mirror)
            sq = np.ones(m) if weight is None else np.sqrt(weight[i, np.maximum(n - 1, 0)])
            for part in (0, 1):
                rr = r + np.arange(m)
                for off, coef in ((0, 1.0), (1, -2.0), (2, 1.0)):
                    rows.append(rr)
                    cols.append(2 * ext[n + off] + part)
                    vals.append(sq * coef * (sgn[n + off] if part else np.ones(m)))
                r += m
        D2 = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                           shape=(r, 2 * self.n_unknowns))
        return (D2.T @ D2).tocsr() / self.df_hz ** 4

    def rhs(self, Ys):
        """``(A^H Y, Ac^H Y)`` in the reduced real form, for scaled bin data ``Ys`` (n_rows[, n])."""
        b = self.A.conj().T @ Ys
        br = np.empty((2 * b.shape[0],) + b.shape[1:])
        br[0::2], br[1::2] = b.real, b.imag
        bc = self.Ac.conj().T @ Ys
        bcr = np.empty((2 * bc.shape[0],) + bc.shape[1:])
        bcr[0::2], bcr[1::2] = bc.real, bc.imag
        return self.P.T @ br, bcr

    def factor(self, alpha: float, solver: Solver = "scipy"):
        """A solve function for ``K = A^H A + alpha D^T D`` (cached for the last alpha)."""
        key = (float(alpha), solver)
        if key not in self._factors:
            K = (self.data_normal + alpha * self.penalty).tocsc()
            if solver == "scipy":
                f = banded_cholesky(K)
            elif solver == "casadi":
                f = casadi_solver(K, self.linsol)
            else:
                raise ValueError(f"solver={solver!r} must be one of {SOLVERS}")
            self._factors = {key: f}
            self._schur = {}
        return self._factors[key]

    def solve(self, alpha: float, rhs=None, solver: Solver = "scipy"):
        """``(theta, c)`` for ``rhs = (b, bc)`` (default: the record's own); columns allowed."""
        b, bc = self.rhs(self.Ys) if rhs is None else rhs
        solve = self.factor(alpha, solver)
        if not self.n_c:
            return solve(b), np.zeros((0,) + b.shape[1:])
        key = (float(alpha), solver)
        if key not in self._schur:
            Z = solve(self.Kgc)
            S = self.Kcc - self.Kgc.T @ Z
            # a relative ridge of 1e-12 keeps nearly collinear free-response
            # columns from making S singular; it moves c by ~1e-12
            S = S + 1e-12 * np.trace(S) / len(S) * np.eye(len(S))
            self._schur[key] = (Z, scipy.linalg.cho_factor(S))
        Z, Sf = self._schur[key]
        zb = solve(b)
        cr = scipy.linalg.cho_solve(Sf, bc - self.Kgc.T @ zb)
        return zb - Z @ cr, cr

    def unknowns(self, theta):
        """Complex ``Gt`` values (n_unknowns[, n]) from the reduced real ``theta``."""
        z = self.P @ theta
        return z[0::2] + 1j * z[1::2]

    def to_grid(self, g):
        """``G`` on the common grid, shape (n_h, n_bins), from unknowns ``Gt``."""
        G = np.zeros(self.active.shape, dtype=complex)
        G[self.active] = g[self.index[self.active]]
        return G / self.prior[None, :]

    def fitted(self, theta, cr):
        """Model of the scaled bin data, ``A Gt + Ac c`` (n_rows[, n])."""
        c = cr[0::2] + 1j * cr[1::2]
        return self.A @ self.unknowns(theta) + (self.Ac @ c if self.n_c else 0)

    def residual_power(self, alpha, solver: Solver = "scipy"):
        """``sum |Y - A Gt - Ac c|^2 / sum |Y|^2`` of the estimate with ``alpha``."""
        theta, cr = self.solve(alpha, None, solver)
        e = self.Ys - self.fitted(theta, cr)
        return float(np.vdot(e, e).real / np.vdot(self.Ys, self.Ys).real)

    def smooth_rows(self, x):
        """Moving average of a per-row quantity over ``NOISE_SMOOTH_HZ``, window by window."""
        out = np.empty_like(x, dtype=float)
        offset = 0
        for w in self.windows:
            m = len(w.Y)
            n_s = max(1, int(round(NOISE_SMOOTH_HZ * w.L / self.fs)))
            k = np.ones(n_s)
            seg = x[offset:offset + m]
            out[offset:offset + m] = (np.convolve(seg, k, mode="same")
                                      / np.convolve(np.ones(m), k, mode="same"))
            offset += m
        return out


def _real_form(Kc):
    """Complex sparse ``M`` as the real interleaved ``[[Re, -Im], [Im, Re]]`` per entry."""
    c = Kc.tocoo()
    r, k = c.row, c.col
    rows = np.concatenate([2 * r, 2 * r, 2 * r + 1, 2 * r + 1])
    cols = np.concatenate([2 * k, 2 * k + 1, 2 * k, 2 * k + 1])
    vals = np.concatenate([c.data.real, -c.data.imag, c.data.imag, c.data.real])
    return sp.csr_matrix((vals, (rows, cols)), shape=(2 * Kc.shape[0], 2 * Kc.shape[1]))


def _real_form_dense(M):
    out = np.empty((2 * M.shape[0], 2 * M.shape[1]))
    out[0::2, 0::2], out[0::2, 1::2] = M.real, -M.imag
    out[1::2, 0::2], out[1::2, 1::2] = M.imag, M.real
    return out


def banded_cholesky(K):
    """A solve function for the symmetric positive definite, banded ``K``.

    In bin-major order the bandwidth is about two bins of unknowns, so a
    banded Cholesky (LAPACK pbtrf) beats a general sparse LU by several
    times; SuperLU is the fallback when ``K`` is only semi-definite.
    """
    coo = sp.triu(K).tocoo()
    u = int(np.max(coo.col - coo.row)) if coo.nnz else 0
    if u > 400:
        return spla.splu(K).solve
    ab = np.zeros((u + 1, K.shape[0]), order="F")  # Fortran order: factored in place
    ab[u + coo.row - coo.col, coo.col] = coo.data
    try:
        cb = scipy.linalg.cholesky_banded(ab, lower=False, overwrite_ab=True, check_finite=False)
    except np.linalg.LinAlgError:
        return spla.splu(K).solve
    return lambda rhs: scipy.linalg.cho_solve_banded((cb, False), rhs, check_finite=False)


def casadi_solver(K, plugin: str = "csparse"):
    """A solve function for the real sparse ``K`` by CasADi's ``Linsol`` (``plugin``)."""
    import casadi as ca

    K = K.tocsc()
    K.sort_indices()
    n = K.shape[0]
    sparsity = ca.Sparsity(n, n, K.indptr.tolist(), K.indices.tolist())
    lin = ca.Linsol("htf", plugin, sparsity)
    Kdm = ca.DM(sparsity, K.data)

    def solve(b):
        x = np.asarray(lin.solve(Kdm, ca.DM(b)))
        return x.ravel() if np.ndim(b) == 1 else x
    return solve


def estimate_floquet_multiplier(record: Record | Sequence[Record], n_harmonics: int, *,
                                band_hz: float, alpha: float = AUTO_MU_ALPHA,
                                transient_harmonics: int = 5, windows=None,
                                solver: Solver = "scipy") -> complex:
    """The slow Floquet multiplier, from the records' own free response.

    Without a free-response term, the residual spectrum of the estimate peaks
    at the slow mode's frequencies ``Im(lambda) + m wp`` with half-power
    half-width ``-Re(lambda)`` (a Lorentzian): that gives a first guess,
    refined by minimising the in-sample residual with the term (Nelder-Mead
    over ``log|mu|`` and ``arg mu``; the factorisation is shared).
    """
    import scipy.optimize

    records = [record] if isinstance(record, Record) else list(record)
    prob = HTFProblem(records, n_harmonics, band_hz, windows)
    T = prob.period
    theta, cr = prob.solve(alpha, None, solver)
    R = np.abs(prob.Ys - prob.fitted(theta, cr)) ** 2
    w0 = prob.windows[0]
    R = R[:len(w0.Y)]
    df = prob.fs / w0.L
    f = df * np.arange(len(R))
    n_s = max(1, int(round(0.02 / df)))
    Rs = np.convolve(R, np.ones(n_s) / n_s, mode="same")
    i = int(np.argmax(Rs[1:])) + 1
    half = Rs[i] / 2
    lo, hi = i, i
    while lo > 0 and Rs[lo] > half:
        lo -= 1
    while hi < len(Rs) - 1 and Rs[hi] > half:
        hi += 1
    sigma_hz = max(0.5 * (f[hi] - f[lo]), df)
    fp = 1 / T
    f0 = np.mod(f[i], fp)
    f0 = min(f0, fp - f0)

    def mu_of(x):
        return np.exp(x[0] + 1j * x[1])

    def cost(x):
        mu = mu_of(x)
        if not 0 < abs(mu) < 1:
            return np.inf
        prob.set_poles(floquet_poles([mu], T, transient_harmonics))
        return prob.residual_power(alpha, solver)

    x0 = np.array([-2 * np.pi * sigma_hz * T, 2 * np.pi * f0 * T])
    if min(f0, fp / 2 - f0) <= sigma_hz:
        # a real multiplier (peak within its half-width of 0 or wp/2): its conjugate is itself, and
        # a nearly real complex pair would add a spurious t exp(lambda t) term
        arg = 0.0 if f0 <= fp / 4 else np.pi
        res = scipy.optimize.minimize_scalar(lambda a: cost([a, arg]), bounds=(-8.0, -1e-3),
                                             method="bounded", options={"xatol": 1e-3})
        return complex(np.exp(res.x + 1j * arg).real)
    res = scipy.optimize.minimize(cost, x0, method="Nelder-Mead",
                                  options={"xatol": 1e-3, "fatol": 1e-12, "maxfev": 40,
                                           "initial_simplex": [x0, x0 + [0.05, 0], x0 + [0, 0.05]]})
    return complex(mu_of(res.x))


def floquet_poles(multipliers, period: float, n_harmonics: int) -> np.ndarray:
    """Exponents ``log(mu) / T + j m wp`` (rad/s), ``|m| <= n_harmonics``, of the
    non-zero multipliers and their conjugates."""
    mu = np.atleast_1d(np.asarray(multipliers, dtype=complex))
    bad = mu[(np.abs(mu) >= 1) | (np.abs(mu) == 0)]
    if bad.size:
        raise ValueError(f"floquet_multipliers {bad} must have 0 < |mu| < 1 (a stable orbit)")
    lam = np.log(np.concatenate([mu, np.conj(mu[mu.imag != 0])])) / period
    lam = np.unique(np.round(lam, 12))
    m = np.arange(-n_harmonics, n_harmonics + 1)
    return (lam[:, None] + 1j * m[None, :] * 2 * np.pi / period).ravel()


def _probes(prob: HTFProblem, n: int, seed: int):
    """``n`` complex unit-variance noise vectors on the window bins."""
    rng = np.random.default_rng(seed)
    return (rng.standard_normal((prob.n_rows, n)) + 1j * rng.standard_normal((prob.n_rows, n))) / np.sqrt(2)


def gcv_score(prob: HTFProblem, alpha: float, probes, solver: Solver = "scipy"):
    """``(score, tr H)`` of ``alpha`` over the fitted rows, ``tr H`` by Hutchinson.

    Generalised cross-validation ``n |r|^2 / (n - tr H)^2`` over the fitted
    rows and, for steady-state windows, the unexcited lines that measure the
    noise (without them every line of a multisine is fitted exactly and GCV
    cannot tell noise from signal).
    """
    theta, cr = prob.solve(alpha, None, solver)
    fit = prob.fit_rows | prob.noise_rows
    r = (prob.Ys - prob.fitted(theta, cr))[fit]
    th, ch = prob.solve(alpha, prob.rhs(probes * fit[:, None]), solver)
    Hz = prob.fitted(th, ch)[fit]
    tr = float(np.mean(np.sum(np.conj(probes[fit]) * Hz, axis=0).real))
    n = int(fit.sum())
    return float(n * np.vdot(r, r).real / (n - tr) ** 2), tr


def line_noise(prob: HTFProblem) -> np.ndarray:
    """Noise variance per row of steady-state windows, from their unexcited lines.

    The mean ``|Y|^2`` of the noise rows (unexcited odd lines of an odd
    design: noise and odd-order distortion) within ``NOISE_SMOOTH_HZ``.
    """
    y2 = np.where(prob.noise_rows, np.abs(prob.Ys) ** 2, 0.0)
    num = prob.smooth_rows(y2)
    den = prob.smooth_rows(prob.noise_rows.astype(float))
    if not prob.noise_rows.any():
        raise RecordError("the steady-state windows have no unexcited lines to measure the noise on")
    overall = float(np.mean(np.abs(prob.Ys[prob.noise_rows]) ** 2))
    s2 = np.where(den > 1e-9, num / np.maximum(den, 1e-9), overall)
    return np.maximum(s2, 1e-30 * max(overall, 1e-300))


def choose_alpha(prob: HTFProblem, alphas, *, n_probes: int = 4, seed: int = 0,
                 solver: Solver = "scipy", extend: bool = False):
    """The ``alpha`` of least generalised cross-validation score.

    ``alphas``: a list of candidates, all scored; or None for a search over
    1e-9..1e-1 (every second decade, then around the best at one and half a
    decade). Returns ``(alpha, scored alphas, their scores)`` in the order tried.
    With ``extend``, a best candidate at either end of ``alphas`` is
    followed outwards by half decades (at most four steps).
    """
    probes = _probes(prob, n_probes, seed)
    tried = {}

    def score(a):
        if a not in tried:
            tried[a] = gcv_score(prob, a, probes, solver)[0]
        return tried[a]

    if alphas is not None:
        alphas = sorted(float(a) for a in alphas)
        for a in alphas:
            score(a)
        for _ in range(4 if extend else 0):
            best = min(tried, key=tried.get)
            if best == min(tried):
                score(best / 10 ** 0.5)
            elif best == max(tried):
                score(best * 10 ** 0.5)
            else:
                break
    else:
        for e in range(-9, 0, 2):
            score(10.0 ** e)
        best = min(tried, key=tried.get)
        for a in (best / 10, best * 10):
            score(float(a))
    best = min(tried, key=tried.get)
    return best, list(tried), list(tried.values())


def relative_weight(prob: HTFProblem, theta, floor: float = 1e-3) -> np.ndarray:
    """Curvature weight ``1 / |Gt_k|^2`` from a pilot ``theta``, smoothed over 1 Hz.

    Penalising relative curvature smooths a harmonic more where it is small
    (low frequencies, high harmonics), where noise would dominate it; the
    weight is capped at ``1 / floor^2`` of the largest harmonic and scaled to
    a median of 1 over the unknowns.
    """
    G = np.zeros(prob.active.shape, complex)
    G[prob.active] = prob.unknowns(theta)[prob.index[prob.active]]
    n_s = max(1, int(round(1.0 / prob.df_hz)))
    k = np.ones(n_s) / n_s
    mag = np.array([np.convolve(np.abs(g) ** 2, k, mode="same") for g in G])
    mag = np.maximum(mag, floor ** 2 * mag.max())
    w = 1.0 / mag
    return w / np.median(w[prob.active])


def uncertainty(prob: HTFProblem, alpha: float, theta, cr, *, n_probes: int = 32, seed: int = 0,
                solver: Solver = "scipy"):
    """``(G_std, noise variance per row, tr H, bias_over_std)`` of the estimate ``theta``.

    See the module docstring: the noise level comes from the residual, the
    spread from random bin noise of that level pushed through the solver.
    """
    fit = prob.fit_rows
    probes = _probes(prob, max(8, n_probes // 4), seed + 1) * fit[:, None]
    th, ch = prob.solve(alpha, prob.rhs(probes), solver)
    Hz = prob.fitted(th, ch) * fit[:, None]
    tr = float(np.mean(np.sum(np.conj(probes) * Hz, axis=0).real))
    leave = np.mean(np.abs(probes - Hz) ** 2, axis=1)  # diag (I - H)(I - H)^H
    r = (prob.Ys - prob.fitted(theta, cr)) * fit
    s2 = prob.smooth_rows(np.abs(r) ** 2) / np.maximum(prob.smooth_rows(leave), 1e-12)
    if prob.steady_rows.any():
        s2 = np.where(prob.steady_rows, line_noise(prob), s2)
    s2 = np.where(fit & np.isfinite(s2), s2, 0.0)
    z = _probes(prob, n_probes, seed + 2) * np.sqrt(s2)[:, None]
    th, _ = prob.solve(alpha, prob.rhs(z), solver)
    g = prob.unknowns(th)
    var = np.mean(np.abs(g) ** 2, axis=1)
    G_std = np.sqrt(_to_grid_abs(prob, var))
    # plug-in size of the penalty's bias: alpha K^-1 D^T D theta
    bias = prob.unknowns(alpha * prob.factor(alpha, solver)(prob.penalty @ theta))
    ok = var > 0
    bias_over_std = float(np.median(np.abs(bias[ok]) / np.sqrt(var[ok]))) if ok.any() else float("nan")
    return G_std, s2[fit] / prob.norm, tr, bias_over_std


def _to_grid_abs(prob, var):
    """Variance of ``G = Gt / d`` on the grid from the variance of ``Gt``."""
    V = np.zeros(prob.active.shape)
    V[prob.active] = var[prob.index[prob.active]]
    return V / np.abs(prob.prior[None, :]) ** 2


def _check_arguments(records, n_harmonics, alpha, band_hz, solver, smoothness, input_noise,
                     n_probes) -> float:
    """Refuse bad arguments of :func:`estimate_htf`; returns the band (Hz) to use."""
    if not records or not all(isinstance(r, Record) for r in records):
        raise ValueError("records must be a Record or a non-empty list of Records")
    check_n_harmonics(n_harmonics)
    if solver not in SOLVERS:
        raise ValueError(f"solver={solver!r} must be one of {SOLVERS}")
    if smoothness not in SMOOTHNESS:
        raise ValueError(f"smoothness={smoothness!r} must be one of {SMOOTHNESS}")
    if input_noise not in INPUT_NOISE:
        raise ValueError(f"input_noise={input_noise!r} must be one of {INPUT_NOISE}")
    if isinstance(alpha, str) and alpha != "auto":
        raise ValueError(f"alpha={alpha!r} must be a number >= 0 or 'auto'")
    if not isinstance(alpha, str) and not (np.isfinite(alpha) and alpha >= 0):
        raise ValueError(f"alpha={alpha} must be >= 0")
    if not (isinstance(n_probes, (int, np.integer)) and n_probes >= 4):
        raise ValueError(f"n_probes={n_probes} must be an integer >= 4")
    check_same_system(records)
    if band_hz is None:
        band_hz = detect_band_hz(records[0])
    if not (np.isfinite(band_hz) and band_hz > 0):
        raise ValueError(f"band_hz={band_hz} must be > 0 (Hz)")
    for r in records:
        r.check_for(n_harmonics=n_harmonics, band_hz=band_hz)
    return float(band_hz)


def _regularised_solve(prob: HTFProblem, alpha, alphas, smoothness, seed, solver):
    """``(alpha, theta, c, cv_alphas, cv_scores)``: alpha chosen if "auto", and with
    relative smoothness a second pass with the penalty weighted by the first estimate."""
    cv_alphas, cv_scores = [], []
    auto = alpha == "auto"
    if auto:
        alpha, cv_alphas, cv_scores = choose_alpha(prob, alphas, seed=seed, solver=solver)
    alpha = float(alpha)
    theta, cr = prob.solve(alpha, None, solver)
    if smoothness == "relative":
        prob.set_penalty_weight(relative_weight(prob, theta))
        if auto:
            alpha, a2, s2 = choose_alpha(prob, [alpha * 10 ** e for e in (0, 0.5, 1, 1.5)],
                                         seed=seed, solver=solver, extend=True)
            cv_alphas, cv_scores = cv_alphas + a2, cv_scores + s2
        theta, cr = prob.solve(alpha, None, solver)
    return alpha, theta, cr, cv_alphas, cv_scores


def estimate_htf(records: Record | Sequence[Record], n_harmonics: int, *,
                 alpha: float | str = "auto", band_hz: float | None = None, windows=None,
                 solver: Solver = "scipy", linsol: str = "csparse", alphas=None,
                 floquet_multipliers=None,
                 transient: bool = True, peak_prior: bool = True,
                 transient_harmonics: int = 5, input_noise: InputNoise = "ignore",
                 smoothness: Smoothness = "relative",
                 n_probes: int = 32, seed: int = 0):
    """Estimate the HTF from one record or several (see the module docstring).

    Parameters
    ----------
    records : Record or list of Record
        One experiment, or several of the same system (same period and
        sample rate, any lengths): they make one estimate.
    n_harmonics : int
        ``n_h = 2 N + 1`` (odd).
    alpha : float >= 0 or "auto"
        Curvature weight (Hz^4). ``"auto"`` picks it from ``alphas``
        (default: a search over 1e-9..1e-1, see :func:`choose_alpha`) by
        generalised cross-validation: it moves with the noise.
    band_hz : float, optional
        Input band (Hz) on which ``G_k`` is identified, margin included.
        Default: :func:`detect_band_hz` of the first record.
    windows : None, int or list of (start_s, stop_s)
        For every record. None: the record's ``steady_windows_s`` if its
        metadata has them (a periodic experiment in steady state), else the
        whole record trimmed at its end to a whole number of periods. An int
        splits each record into that many equal windows (the naive estimate
        when the record is gap-free); a list gives equal-length windows.
    solver : {"scipy", "casadi"}
        Banded Cholesky (LAPACK, SuperLU as fallback) or CasADi's ``Linsol``.
    linsol : str
        The CasADi ``Linsol`` plugin of ``solver="casadi"`` (default "csparse").
    floquet_multipliers : array_like of complex, "auto" or None
        Non-zero Floquet multipliers of the orbit (``0 < |mu| < 1``), or
        ``"auto"`` to estimate the slow one from the records
        (:func:`estimate_floquet_multiplier`). They give the free-response
        term of every window that is not steady-state (with ``transient``)
        and the peak prior (with ``peak_prior``).
    transient, peak_prior : bool
        Use the multipliers for the free-response term / the peak prior.
    transient_harmonics : int
        Harmonics of each exponent in the free-response term.
    input_noise : {"ignore", "correct"}
        ``"correct"`` estimates white input noise from the input's upper
        half band (:func:`input_noise_floor`) and takes its expected
        contribution off the normal matrix, which removes the bias of least
        squares towards zero where the input is weak.
    smoothness : {"relative", "uniform"}
        ``"relative"``: after a first estimate, the penalty of each harmonic
        is weighted by ``1 / |Gt_k|^2`` (:func:`relative_weight`) and, with
        ``alpha="auto"``, ``alpha`` is chosen again around the first choice.
    n_probes : int
        Random noise vectors for ``G_std`` (its relative error is about
        ``1 / (2 sqrt(n_probes))``).
    seed : int
        Seed of the probes.

    Returns
    -------
    htf : HTF
        With ``G_std``.
    info : EstimateInfo
    """
    records = [records] if isinstance(records, Record) else list(records)
    band_hz = _check_arguments(records, n_harmonics, alpha, band_hz, solver, smoothness,
                               input_noise, n_probes)
    n_harmonics = int(n_harmonics)
    if isinstance(floquet_multipliers, str):
        if floquet_multipliers != "auto":
            raise ValueError(f"floquet_multipliers={floquet_multipliers!r} must be 'auto', "
                             "None or a list of complex multipliers")
        a0 = AUTO_MU_ALPHA if isinstance(alpha, str) else float(alpha)
        # the free response's peaks are as clear with 11 harmonics as with more, at a fraction
        # of the cost
        floquet_multipliers = [estimate_floquet_multiplier(
            records, min(n_harmonics, MU_HARMONICS), band_hz=band_hz, alpha=a0,
            transient_harmonics=transient_harmonics, windows=windows, solver=solver)]
    period = records[0].period
    poles = prior_exp = None
    if floquet_multipliers is not None:
        poles = floquet_poles(floquet_multipliers, period, transient_harmonics)
        if peak_prior:
            prior_exp = floquet_poles(floquet_multipliers, period,
                                      n_harmonics // 2 + int(np.ceil(band_hz * period)) + 1)
    s_u = float(np.mean([input_noise_floor(r) for r in records])) if input_noise == "correct" else 0.0
    prob = HTFProblem(records, n_harmonics, band_hz, windows, peak_exponents=prior_exp,
                      input_noise_variance=s_u, linsol=linsol)
    if transient and poles is not None:
        prob.set_poles(poles)
    alpha, theta, cr, cv_alphas, cv_scores = _regularised_solve(prob, alpha, alphas, smoothness,
                                                                seed, solver)
    G = prob.to_grid(prob.unknowns(theta))
    G_std, s2, tr, bias_over_std = uncertainty(prob, alpha, theta, cr, n_probes=int(n_probes),
                                               seed=seed, solver=solver)
    mus = [] if floquet_multipliers is None else [complex(m) for m in np.atleast_1d(floquet_multipliers)]
    info = EstimateInfo(alpha, band_hz, prob.n_windows, prob.window_s, prob.df_hz,
                        prob.n_unknowns, solver, cv_alphas, [float(s) for s in cv_scores],
                        [[m.real, m.imag] for m in mus], len(records), prior_exp is not None,
                        float(np.sqrt(np.median(s2))), tr, bias_over_std, s_u)
    htf = HTF(prob.harmonics, prob.omega, G, period, prob.active,
              {"estimate": info.to_dict()}, G_std=G_std)
    return htf, info
