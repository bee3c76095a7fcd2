"""HTF estimation as one regularised, sparse quadratic program (SPEC section 5).

Siddiqi's estimator (paper eqs. 8-12). For windows ``r = 1..R`` of the
record, all of the same length ``L`` samples, on their DFT grid
``w_n = 2 pi n fs / L`` (``n >= 0``, output frequency), minimise over
``G_k(w_n)``::

    J = 1/(R s) sum_r sum_n |Y_r(w_n) - sum_k G_k(w_n) U_{r,k}(w_n)|^2
        + alpha / df^4 sum_k sum_n |G_k(w_{n-1}) - 2 G_k(w_n) + G_k(w_{n+1})|^2

where ``U_{r,k}`` is the window DFT of ``u(t) exp(j k wp t)`` with ``t`` the
record's absolute time (so the shift by ``k wp`` is exact, never rounded to a
bin), ``s`` the mean of ``|U_{r,k}|^2`` over the identified set and ``df``
the grid spacing in Hz: the penalty is the discretised integral of
``|d^2 G_k / df^2|^2``, so ``alpha`` (Hz^4) means the same smoothness on any
grid. Unknowns exist only where the input has energy,
``|w_n - k wp| <= 2 pi band_hz``; elsewhere ``G_k`` is 0 and unidentified.
The normal matrix is block-banded (a rank-R block per bin, tridiagonal
coupling per harmonic through the penalty) and is solved sparsely.

What the estimator assumes: the record is one LTP experiment, the system
on its limit cycle when it starts. The default single window (the whole
record trimmed to a whole number of periods) then obeys the DFT relation
above for the periodic extension of the record, except for one free
response of the system at the wrap (the response the record's end cuts
off, missing at its start), whatever the transients between chirp copies
inside it. That free response follows the orbit's Floquet modes; given
``floquet_multipliers`` it is modelled as ``sum_p c_p exp(p t)`` on their
exponents (a few dense columns, eliminated by a Schur complement), so the
slow mode's sharp peak is not absorbed by ``G``. Splitting a gap-free
record into per-copy windows (``windows=n``) is the naive estimate: each
window then also carries the previous copy's free response (SPEC section 8),
and without the free-response term that is an error in ``G``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .htf import HTF
from .record import Record, RecordError


@dataclass
class EstimateInfo:
    """How an estimate was made: grid, sizes, the ``alpha`` used and any CV scores."""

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

    def to_dict(self) -> dict:
        return {k: (v if not isinstance(v, np.ndarray) else v.tolist()) for k, v in self.__dict__.items()}


def detect_band_hz(record: Record, energy_fraction: float = 1 - 1e-4) -> float:
    """Input frequency (Hz) below which ``energy_fraction`` of the input energy lies."""
    U = np.abs(np.fft.rfft(record.u)) ** 2
    f = np.fft.rfftfreq(len(record.u), record.dt)
    c = np.cumsum(U)
    if c[-1] == 0:
        raise RecordError("the input u is identically zero: nothing to identify")
    return float(f[np.searchsorted(c, energy_fraction * c[-1])])


def _whole_periods(n_samples: int, record: Record) -> int:
    """Largest length <= n_samples that is (to the nearest sample) a whole number of periods."""
    per = record.period * record.fs
    m = int(np.floor((n_samples + 0.5) / per))
    if m < 1:
        raise RecordError(f"a window of {n_samples} samples is shorter than one period "
                          f"({per:.1f} samples)")
    return int(round(m * per))


def _windows(record: Record, windows) -> list:
    n = len(record.t)
    if windows is None:
        return [(0, _whole_periods(n, record))]
    if isinstance(windows, (int, np.integer)):
        if windows < 1:
            raise ValueError(f"windows={windows} must be >= 1")
        L = n // int(windows)
        return [(i * L, (i + 1) * L) for i in range(int(windows))]
    out = []
    for a, b in windows:
        i0 = int(np.searchsorted(record.t, a - 0.5 * record.dt))
        out.append((i0, i0 + int(round((b - a) * record.fs))))
    lengths = {b - a for a, b in out}
    if len(lengths) != 1 or out[-1][1] > n:
        raise ValueError(f"windows must all have the same length inside the record, got {windows}")
    return out


AUTO_MU_ALPHA = 1e-7  # alpha (Hz^4) used to estimate the multiplier when alpha is "auto"


class _Problem:
    """The spectra, the unknown set and the assembled normal equations."""

    def __init__(self, record: Record, n_harmonics: int, band_hz: float, windows,
                 transient_poles=None):
        self.record = record
        N = (n_harmonics - 1) // 2
        self.harmonics = np.arange(-N, N + 1)
        wins = _windows(record, windows)
        L = wins[0][1] - wins[0][0]
        fs = record.fs
        self.df_hz = fs / L
        wp = record.omega_p
        f_top = N / record.period + band_hz
        n_bins = int(np.floor(f_top / self.df_hz)) + 1
        self.omega = 2 * np.pi * self.df_hz * np.arange(n_bins)
        # active[i, n]: harmonic i has input energy at bin n
        nu = self.omega[None, :] - self.harmonics[:, None] * wp
        self.active = np.abs(nu) <= 2 * np.pi * band_hz
        self.index = -np.ones(self.active.shape, dtype=np.int64)
        # bin-major ordering keeps the normal matrix banded
        order = np.argwhere(self.active.T)  # rows (n, i)
        self.index[order[:, 1], order[:, 0]] = np.arange(len(order))
        self.n_unknowns = len(order)
        R = len(wins)
        self.U = np.empty((R, n_harmonics, n_bins), dtype=complex)
        self.Y = np.empty((R, n_bins), dtype=complex)
        for r, (a, b) in enumerate(wins):
            t = record.t[a:b]
            for i, k in enumerate(self.harmonics):
                self.U[r, i] = np.fft.fft(record.u[a:b] * np.exp(1j * k * wp * t))[:n_bins]
            self.Y[r] = np.fft.fft(record.y[a:b])[:n_bins]
        self.U *= self.active[None]
        self.scale = float(np.mean(np.abs(self.U[:, self.active]) ** 2))
        if self.scale == 0:
            raise RecordError("the input has no energy in the band asked for")
        self.n_windows = R
        self.window_s = L / fs
        self._P = self._symmetry_map()
        self._penalty = self._P.T @ self._curvature() @ self._P
        self._L = L
        self._data_normal = None
        self._factors = {}
        self.set_poles(transient_poles)

    def set_poles(self, transient_poles):
        """Use the free-response exponents ``transient_poles`` (rad/s), or none."""
        # Free response of each window, sum_p c_{r,p} exp(p t): its DFT on the
        # window grid in closed form (a geometric sum; exp(-j w_n L dt) = 1).
        poles = np.zeros(0, complex) if transient_poles is None else np.asarray(transient_poles, complex)
        # Poles far outside the grid give nearly collinear, smooth columns:
        # keep those within 1 Hz of [0, f_top] (the conjugate relaxation covers
        # the mirror images, since only w >= 0 is fitted).
        margin = 2 * np.pi * 1.0
        poles = poles[(poles.imag >= -margin) & (poles.imag <= self.omega[-1] + margin)]
        self.poles = poles
        dt = self.record.dt
        if len(poles):
            num = 1 - np.exp(poles * self._L * dt)
            self.Phi = num[:, None] / (1 - np.exp((poles[:, None] - 1j * self.omega[None, :]) * dt))
        else:
            self.Phi = np.zeros((0, len(self.omega)), complex)
        self.n_c = len(poles) * self.n_windows

    # Real form: unknown j of the complex set is (Re, Im) at rows 2j, 2j+1.
    def _symmetry_map(self):
        """``z = P theta``: at w = 0, ``G_-k = conj(G_k)`` and ``G_0`` is real."""
        n_h = len(self.harmonics)
        c = n_h // 2
        rows, cols, vals = [], [], []
        idx0 = self.index[:, 0]
        # free parameters: every unknown off bin 0; at bin 0, k > 0 and Re of k = 0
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
        rows.append(z)
        cols.append(theta_of[z])
        vals.append(np.ones(len(z)))
        for zr, (src, sign) in mirror.items():
            rows.append([zr])
            cols.append([theta_of[src]])
            vals.append([sign])
        return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                             shape=(2 * self.n_unknowns, int(free.sum())))

    def _curvature(self):
        """``D2^T D2 / df^4`` in real form, stencils crossing w = 0 through the mirror."""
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
            for part in (0, 1):
                rr = r + np.arange(m)
                for off, coef in ((0, 1.0), (1, -2.0), (2, 1.0)):
                    rows.append(rr)
                    cols.append(2 * ext[n + off] + part)
                    vals.append(coef * (sgn[n + off] if part else np.ones(m)))
                r += m
        D2 = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                           shape=(r, 2 * self.n_unknowns))
        return (D2.T @ D2).tocsr() / self.df_hz ** 4

    def normal(self, bin_weight=None):
        """The reduced real normal equations ``(A, b, transient blocks or None)``."""
        if bin_weight is None:
            if self._data_normal is None:
                self._data_normal = self._data_part(np.ones(len(self.omega)))
            A, rhs = self._data_normal
        else:
            A, rhs = self._data_part(bin_weight)
        w = np.ones(len(self.omega)) if bin_weight is None else bin_weight
        return A, rhs, self._transient_part(w)

    def _data_part(self, w):
        norm = 1.0 / (self.n_windows * self.scale)
        rows, cols, vals = [], [], []
        b = np.zeros(self.n_unknowns, dtype=complex)
        n_h = len(self.harmonics)
        for i in range(n_h):
            ai = self.active[i]
            b_i = norm * w * np.sum(np.conj(self.U[:, i]) * self.Y, axis=0)
            b[self.index[i, ai]] = b_i[ai]
            for j in range(n_h):
                both = ai & self.active[j] & (w > 0)
                if not both.any():
                    continue
                v = norm * np.sum(np.conj(self.U[:, i, both]) * self.U[:, j, both], axis=0)
                p, q = self.index[i, both], self.index[j, both]
                # Hermitian A g = b  <=>  [[Ar, -Ai], [Ai, Ar]] [gr; gi] = [br; bi]
                rows += [2 * p, 2 * p, 2 * p + 1, 2 * p + 1]
                cols += [2 * q, 2 * q + 1, 2 * q, 2 * q + 1]
                vals += [v.real, -v.imag, v.imag, v.real]
        K = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(2 * self.n_unknowns,) * 2)
        rhs = np.empty(2 * self.n_unknowns)
        rhs[0::2], rhs[1::2] = b.real, b.imag
        return (self._P.T @ K @ self._P).tocsc(), self._P.T @ rhs

    def _transient_part(self, w):
        if not self.n_c:
            return None
        # transient unknowns c_{r,p}: dense coupling to G of the same window
        norm = 1.0 / (self.n_windows * self.scale)
        n_h = len(self.harmonics)
        n_p = len(self.poles)
        Kgc = np.zeros((self.n_unknowns, self.n_c), complex)
        Kcc = np.zeros((self.n_c, self.n_c), complex)
        bc = np.zeros(self.n_c, complex)
        Phw = self.Phi * w[None, :]
        for r in range(self.n_windows):
            cols = slice(r * n_p, (r + 1) * n_p)
            for i in range(n_h):
                ai = self.active[i] & (w > 0)
                Kgc[self.index[i, ai], cols] = norm * (np.conj(self.U[r, i, ai])[:, None] * Phw[:, ai].T)
            Kcc[cols, cols] = norm * (np.conj(self.Phi) @ Phw.T)
            bc[cols] = norm * (np.conj(Phw) @ self.Y[r])
        Kgc_real = np.empty((2 * self.n_unknowns, 2 * self.n_c))
        Kgc_real[0::2, 0::2], Kgc_real[0::2, 1::2] = Kgc.real, -Kgc.imag
        Kgc_real[1::2, 0::2], Kgc_real[1::2, 1::2] = Kgc.imag, Kgc.real
        Kcc_real = np.empty((2 * self.n_c, 2 * self.n_c))
        Kcc_real[0::2, 0::2], Kcc_real[0::2, 1::2] = Kcc.real, -Kcc.imag
        Kcc_real[1::2, 0::2], Kcc_real[1::2, 1::2] = Kcc.imag, Kcc.real
        bc_real = np.empty(2 * self.n_c)
        bc_real[0::2], bc_real[1::2] = bc.real, bc.imag
        return np.asarray(self._P.T @ Kgc_real), Kcc_real, bc_real

    def solve(self, alpha, normal=None, solver="scipy"):
        """``(G, c)``: the HTF on the grid and the transient coefficients (n_windows, n_poles)."""
        A, b, tr = self.normal() if normal is None else normal
        if solver == "scipy":
            key = (float(alpha), id(A))
            if key not in self._factors:  # the factor does not depend on the poles
                K = (A + alpha * self._penalty).tocsc()
                self._factors = {key: (_banded_cholesky(K), A)}
            solve = self._factors[key][0]
        elif solver == "casadi":
            K = (A + alpha * self._penalty).tocsc()

            def solve(rhs):
                return _casadi_solve(K, rhs)
        else:
            raise ValueError(f"solver={solver!r} must be 'scipy' or 'casadi'")
        c = np.zeros(self.n_c, complex)
        if tr is None:
            theta = solve(b)
        else:
            # Schur complement on the few dense transient unknowns
            Kgc, Kcc, bc = tr
            Z = solve(Kgc)
            zb = solve(b)
            S = Kcc - Kgc.T @ Z
            # a relative ridge of 1e-12 keeps nearly collinear free-response
            # columns from making S singular; it moves c by ~1e-12
            S = S + 1e-12 * np.trace(S) / len(S) * np.eye(len(S))
            cr = scipy.linalg.solve(S, bc - Kgc.T @ zb, assume_a="sym")
            theta = zb - Z @ cr
            c = cr[0::2] + 1j * cr[1::2]
        z = self._P @ theta
        g = z[0::2] + 1j * z[1::2]
        G = np.zeros(self.active.shape, dtype=complex)
        G[self.active] = g[self.index[self.active]]
        return G, c.reshape(self.n_windows, len(self.poles))

    def residual_power(self, G, c, bin_weight):
        """``sum |Y - sum_k G_k U_k - T|^2 / sum |Y|^2`` over the bins with weight 1."""
        pred = np.einsum("in,rin->rn", G, self.U) + c @ self.Phi
        e = np.abs(self.Y - pred) ** 2
        sel = bin_weight > 0
        return float(np.sum(e[:, sel]) / np.sum(np.abs(self.Y[:, sel]) ** 2))


def _banded_cholesky(K):
    """A solver for the symmetric positive definite, banded ``K``.

    In bin-major order the bandwidth is about two bins of unknowns, so a
    banded Cholesky (LAPACK pbtrf) beats a general sparse LU by several
    times; SuperLU is the fallback when ``K`` is only semi-definite.
    """
    coo = sp.triu(K).tocoo()
    u = int(np.max(coo.col - coo.row)) if coo.nnz else 0
    if u > 400:
        return spla.splu(K).solve
    ab = np.zeros((u + 1, K.shape[0]))
    ab[u + coo.row - coo.col, coo.col] = coo.data
    try:
        cb = scipy.linalg.cholesky_banded(ab, lower=False, check_finite=False)
    except np.linalg.LinAlgError:
        return spla.splu(K).solve
    return lambda rhs: scipy.linalg.cho_solve_banded((cb, False), rhs, check_finite=False)


def _casadi_solve(K, b):
    """Solve the real sparse system ``K x = b`` with CasADi's sparse LU (csparse)."""
    import casadi as ca

    K = K.tocsc()
    K.sort_indices()
    n = K.shape[0]
    sparsity = ca.Sparsity(n, n, K.indptr.tolist(), K.indices.tolist())
    solver = ca.Linsol("htf", "csparse", sparsity)
    x = np.asarray(solver.solve(ca.DM(sparsity, K.data), ca.DM(b)))
    return x.ravel() if np.ndim(b) == 1 else x


def estimate_floquet_multiplier(prob: "_Problem", alpha: float, transient_harmonics: int,
                                solver: str = "scipy") -> complex:
    """The slow Floquet multiplier, from the record's own free response.

    Without a free-response term, the residual spectrum of the estimate peaks
    at the slow mode's frequencies ``Im(lambda) + m wp`` with half-power
    half-width ``-Re(lambda)`` (a Lorentzian): that gives a first guess,
    refined by minimising the in-sample residual with the term (Nelder-Mead
    over ``log|mu|`` and ``arg mu``; the factorisation is shared).
    """
    import scipy.optimize

    T = prob.record.period
    prob.set_poles(None)
    G, c = prob.solve(alpha, None, solver)
    R = np.sum(np.abs(prob.Y - np.einsum("in,rin->rn", G, prob.U)) ** 2, axis=0)
    f = prob.omega / (2 * np.pi)
    n_s = max(1, int(round(0.02 / prob.df_hz)))
    Rs = np.convolve(R, np.ones(n_s) / n_s, mode="same")
    i = int(np.argmax(Rs[1:])) + 1
    half = Rs[i] / 2
    lo, hi = i, i
    while lo > 0 and Rs[lo] > half:
        lo -= 1
    while hi < len(Rs) - 1 and Rs[hi] > half:
        hi += 1
    sigma_hz = max(0.5 * (f[hi] - f[lo]), prob.df_hz)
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
        G, c = prob.solve(alpha, None, solver)
        return prob.residual_power(G, c, np.ones(len(prob.omega)))

    x0 = np.array([-2 * np.pi * sigma_hz * T, 2 * np.pi * f0 * T])
    if min(f0, fp / 2 - f0) <= sigma_hz:
        # a real multiplier (peak within its half-width of 0 or wp/2): its conjugate is itself, and
        # a nearly real complex pair would add a spurious t exp(lambda t) term
        arg = 0.0 if f0 <= fp / 4 else np.pi
        res = scipy.optimize.minimize_scalar(lambda a: cost([a, arg]), bounds=(-8.0, -1e-3),
                                             method="bounded", options={"xatol": 1e-3})
        mu = np.exp(res.x + 1j * arg).real
    else:
        res = scipy.optimize.minimize(cost, x0, method="Nelder-Mead",
                                      options={"xatol": 1e-3, "fatol": 1e-12, "maxfev": 60,
                                               "initial_simplex": [x0, x0 + [0.05, 0], x0 + [0, 0.05]]})
        mu = mu_of(res.x)
    prob.set_poles(None)
    return complex(mu)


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


def estimate_htf(record: Record, n_harmonics: int, *, alpha: float | str = "auto",
                 band_hz: float | None = None, windows=None, solver: str = "scipy",
                 alphas=None, holdout_fraction: float = 0.1, floquet_multipliers=None,
                 transient_harmonics: int = 5):
    """Estimate the HTF of ``record`` (see the module docstring for the QP).

    Parameters
    ----------
    record : Record
    n_harmonics : int
        ``n_h = 2 N + 1`` (odd).
    alpha : float >= 0 or "auto"
        Curvature weight (Hz^4). ``"auto"`` picks it from ``alphas`` (default
        1e-10..1e-6) by hold-out in time: each candidate is estimated on the
        first ``1 - holdout_fraction`` of the record and scored by the E_rms
        (%) of its prediction of the rest, from the whole input. (Leaving out
        frequency bins instead was tried: it cannot see the spurious narrow
        peaks a too small ``alpha`` leaves, which ring in predictions.)
    band_hz : float, optional
        Input band (Hz) on which ``G_k`` is identified, margin included.
        Default: where 99.99 % of the input energy lies.
    windows : None, int or list of (start_s, stop_s)
        None: the whole record as one window (recommended), trimmed at its
        end to a whole number of periods so that the harmonic shifts fall on
        whole bins and the DFT of the response is that of the periodic
        extension. An int splits it
        into that many equal windows; a list gives equal-length windows.
    solver : {"scipy", "casadi"}
        Solver of the normal equations: banded Cholesky (LAPACK, SuperLU as
        fallback) or CasADi's sparse LU (csparse); a test checks they agree.
    floquet_multipliers : array_like of complex, "auto" or None
        Non-zero Floquet multipliers of the orbit (``0 < |mu| < 1``), or
        ``"auto"`` to estimate the slow one from the record itself
        (:func:`estimate_floquet_multiplier`, reported in ``info``). Given,
        each window gets a free-response term ``sum c exp(p t)`` on the
        exponents ``p = log(mu)/T + j m wp``, ``|m| <= transient_harmonics``
        (and their conjugates): the response the record's start and end
        cut off. Without it that response is an error in ``G``.
    transient_harmonics : int
        Harmonics of each exponent in the free-response term.

    Returns
    -------
    htf : HTF
    info : EstimateInfo
    """
    if not (isinstance(n_harmonics, (int, np.integer)) and n_harmonics >= 1 and n_harmonics % 2 == 1):
        raise ValueError(f"n_harmonics={n_harmonics!r} must be an odd integer >= 1 (n_h = 2N + 1)")
    if band_hz is None:
        band_hz = detect_band_hz(record)
    if not (np.isfinite(band_hz) and band_hz > 0):
        raise ValueError(f"band_hz={band_hz!r} must be > 0 (Hz)")
    record.check_for(n_harmonics=n_harmonics, band_hz=band_hz)
    prob = _Problem(record, int(n_harmonics), float(band_hz), windows, None)
    if isinstance(floquet_multipliers, str):
        if floquet_multipliers != "auto":
            raise ValueError(f"floquet_multipliers={floquet_multipliers!r} must be 'auto', "
                             "None or a list of complex multipliers")
        a0 = AUTO_MU_ALPHA if isinstance(alpha, str) else float(alpha)
        floquet_multipliers = [estimate_floquet_multiplier(prob, a0, transient_harmonics, solver)]
    poles = None
    if floquet_multipliers is not None:
        poles = floquet_poles(floquet_multipliers, record.period, transient_harmonics)
        prob.set_poles(poles)
    normal = prob.normal()
    cv_alphas, cv_scores = [], []
    if isinstance(alpha, str):
        if alpha != "auto":
            raise ValueError(f"alpha={alpha!r} must be a number >= 0 or 'auto'")
        if not 0 < holdout_fraction < 0.5:
            raise ValueError(f"holdout_fraction={holdout_fraction!r} must be in (0, 0.5)")
        cv_alphas = list(np.logspace(-10, -6, 5) if alphas is None else alphas)
        n_fit = int(round((1 - holdout_fraction) * len(record.t)))
        fit = Record(record.t[:n_fit], record.u[:n_fit], record.y[:n_fit], record.period)
        fit_prob = _Problem(fit, int(n_harmonics), float(band_hz), None, poles)
        fit_normal = fit_prob.normal()
        for a in cv_alphas:
            G_fit, _ = fit_prob.solve(float(a), fit_normal, solver)
            htf_fit = HTF(fit_prob.harmonics, fit_prob.omega, G_fit, record.period, fit_prob.active)
            yhat = htf_fit.predict(record.u, fs=record.fs, t0=record.t[0])
            e = record.y[n_fit:] - yhat[n_fit:]
            cv_scores.append(float(100 * np.sqrt(np.mean(e ** 2) / np.mean(record.y[n_fit:] ** 2))))
        alpha = float(cv_alphas[int(np.argmin(cv_scores))])
    if not (np.isfinite(alpha) and alpha >= 0):
        raise ValueError(f"alpha={alpha!r} must be >= 0")
    G, c = prob.solve(float(alpha), normal, solver)
    mus = [] if floquet_multipliers is None else [complex(m) for m in np.atleast_1d(floquet_multipliers)]
    info = EstimateInfo(float(alpha), float(band_hz), prob.n_windows, prob.window_s, prob.df_hz,
                        prob.n_unknowns, solver, [float(a) for a in cv_alphas],
                        [float(s) for s in cv_scores], [[m.real, m.imag] for m in mus])
    htf = HTF(prob.harmonics, prob.omega, G, record.period, prob.active,
              {"estimate": info.to_dict()})
    return htf, info
