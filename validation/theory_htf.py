"""The model-based HTF of the saltation-aware linearisation (not in the paper: the ground truth
the identified HTFs are compared with).

For ``uc = exp(s t)``, ``s = j nu``, the periodic steady state of the
linearised hybrid system is ``dx = exp(s t) p(t)`` with ``p(0) = p(T)``,
``p' = (A(t) - s I) p + B(t)`` between events and ``p+ = S p- + J`` at
them. Over one step ``h`` of the orbit grid,

    p(t + h) = exp(-s h) [ E p(t) + int_0^h exp(s r) Phi(t+h, t+r) B(t+r) dr ],

so ``s`` enters only through scalar factors: the step matrices ``E`` are
computed once and a whole frequency grid is a batch of vector recursions.
The integral and the Fourier coefficients ``H_k(s) = 1/T int C p(t)
exp(-j k wp t) dt`` use Filon's rule (the exponential exact, the rest
linear between nodes). ``G_k(nu + k wp) = H_k(j nu)``, the convention of
:mod:`estimation.htf`.
"""
from __future__ import annotations

from typing import Literal, get_args

import numpy as np
import scipy.linalg

from estimation.htf import HTF, check_n_harmonics
from estimation.marginal import MarginalMode, filon_weights
from vhop_casadi.hybrid import affine_mode
from vhop_casadi.linearize import OrbitLinearization, closing_jump, orbit_event_jumps, orbit_linearization

Method = Literal["auto", "closed-form", "grid"]
METHODS = get_args(Method)


class TheoryHTF:
    """Evaluates ``H_k(s)`` of a linearised orbit for batches of ``s``.

    Parameters
    ----------
    lin : OrbitLinearization
    monodromy : ndarray, shape (n_x, n_x), optional
        Default: the product of the step matrices and saltations.
    """

    def __init__(self, lin: OrbitLinearization, monodromy=None):
        self.lin = lin
        n = lin.n_x
        # homogeneous part: C Phi(t, 0) at every node, saltations included
        Phi = np.eye(n)
        nodes, CPhi = [], []
        for j, seg in enumerate(lin.segments):
            if j > 0:
                Phi = lin.jumps[j - 1].S @ Phi
            for m in range(len(seg.t)):
                if m > 0:
                    Phi = seg.E[m - 1] @ Phi
                nodes.append(seg.t[m])
                CPhi.append(lin.C @ Phi)
        self.nodes = np.array(nodes)
        self.CPhi = np.array(CPhi)
        if lin.closing is not None:  # the restarting event closes the period
            Phi = lin.closing.S @ Phi
        self.monodromy = Phi if monodromy is None else np.asarray(monodromy)
        self._W, self._W_N = None, None

    def harmonics(self, s, n_harmonics: int, only=None) -> np.ndarray:
        """``H[i, k + N] = H_k(s_i)`` for ``k = -N..N``; ``s`` (rad/s) complex, shape (n_s,).

        ``only``: a list of ``k`` to compute (columns in that order) instead
        of all; the Fourier projection is the costly part.
        """
        s = np.atleast_1d(np.asarray(s, dtype=complex))
        N = (n_harmonics - 1) // 2
        T = self.lin.period
        z0, qT = self.forced(s)
        eye = np.eye(self.lin.n_x)
        lhs = eye[None] - np.exp(-s * T)[:, None, None] * self.monodromy[None]
        p0 = np.linalg.solve(lhs, qT[..., None])[..., 0]
        cp = z0 + np.exp(-s[:, None] * self.nodes[None, :]) * (p0 @ self.CPhi.T)
        W = self._fourier_weights(N)
        if only is not None:
            W = W[:, np.asarray(only) + N]
        return cp @ W / T

    def forced(self, s):
        """``(C p(t) at the nodes, p(T+))`` of ``p`` from ``p(0) = 0`` for the input
        ``exp(s t)`` (``s`` (n_s,) rad/s): the forced part of one period."""
        lin = self.lin
        n = lin.n_x
        p = np.zeros((len(s), n), complex)
        z0 = np.empty((len(s), len(self.nodes)), complex)
        col = 0
        for j, seg in enumerate(lin.segments):
            if j > 0:
                jump = lin.jumps[j - 1]
                p = p @ jump.S.T + jump.J[None, :]
            h = seg.t[1] - seg.t[0]
            decay = np.exp(-s * h)[:, None]
            wa, wb = filon_weights(s, h)
            EB = np.einsum("mij,mj->mi", seg.E, seg.B[:-1])
            ET = np.ascontiguousarray(seg.E.transpose(0, 2, 1)).astype(complex)
            constant = np.ptp(seg.E, axis=0).max() == 0 and np.ptp(seg.B, axis=0).max() == 0
            if constant:  # affine mode: the forcing term is the same every step
                r = decay * (wa[:, None] * EB[0] + wb[:, None] * seg.B[0])
            z0[:, col] = p @ lin.C
            for m in range(1, len(seg.t)):
                if not constant:
                    r = decay * (wa[:, None] * EB[m - 1] + wb[:, None] * seg.B[m])
                p = (p @ ET[m - 1]) * decay + r
                z0[:, col + m] = p @ lin.C
            col += len(seg.t)
        if lin.closing is not None:
            p = p @ lin.closing.S.T + lin.closing.J[None, :]
        return z0, p

    def marginal_mode(self, L: int, M: int, flow0) -> MarginalMode:
        """The phase mode of an autonomous orbit: ``b_l`` (``|l| <= L``) and ``c_m`` (``|m| <=
        M``) in this object's numerics, from the monodromy's eigenvectors of the
        multiplier 1 (the right one scaled to ``flow0``, the flow at ``t = 0+``).

        ``c_m`` are the Fourier coefficients of ``C Phi(t, 0) f0 = ydot_lc(t)``; ``b_l =
        w^T p_l(T+) / T`` with ``p_l`` the forced period of the input ``exp(-j l wp t)``
        (``w^T Phi(T, t) = Z(t)^T``): the poles :meth:`harmonics` has, with its residues.
        """
        if self.lin.closing is None:
            raise ValueError("a clock-driven orbit has no marginal mode")
        T, wp = self.lin.period, 2 * np.pi / self.lin.period
        mu, V = np.linalg.eig(self.monodromy)
        v = np.real(V[:, np.argmin(np.abs(mu - 1))])
        f0 = np.asarray(flow0, dtype=float)
        v = v * (f0 @ v) / (v @ v)
        mu, U = np.linalg.eig(self.monodromy.T)
        w = np.real(U[:, np.argmin(np.abs(mu - 1))])
        w = w / (w @ v)
        c = (self.CPhi @ v) @ self._fourier_weights(M) / T
        b = self.forced(-1j * wp * np.arange(-L, L + 1))[1] @ w / T
        return MarginalMode(T, b, c)

    def _fourier_weights(self, N):
        if self._W_N == N:
            return self._W
        wp = 2 * np.pi / self.lin.period
        k = np.arange(-N, N + 1)
        W = np.zeros((len(self.nodes), len(k)), complex)
        for a in range(len(self.nodes) - 1):
            h = self.nodes[a + 1] - self.nodes[a]
            if h <= 0:
                continue  # the duplicated node at an event
            c = -1j * k * wp
            wa, wb = filon_weights(c, h)
            ph = np.exp(c * self.nodes[a])
            W[a] += ph * wa
            W[a + 1] += ph * wb
        self._W, self._W_N = W, N
        return W


class AffineTheoryHTF:
    """``H_k(j nu)`` in closed form for an orbit whose every mode is affine.

    On a segment of constant ``A``, ``b`` (length ``h``, start ``t_a``) the
    periodic part obeys ``p' = (A - s I) p + b``; with ``q = (A - s I)^-1 b``
    and ``E = expm(A h)`` (independent of ``s``),

        p(t_a + h) = exp(-s h) E (p(t_a) + q) - q,

    and its share of ``T H_k = int C p exp(-j k wp t) dt`` is

        exp(-j k wp t_a) [C F (p(t_a) + q) - g C q],
        C F v = w (exp(-z h) E v - v),   w = C (A - z I)^-1,   z = s + j k wp,

    ``g = int_0^h exp(-j k wp r) dr``. Every value is a few 4x4 solves,
    batched over all values: no time grid. ``s = 0`` or ``z = 0`` make
    ``A - s I`` or ``A - z I`` singular (a removable singularity); those
    values are left to the grid method (:class:`TheoryHTF`).

    Parameters
    ----------
    lc : LimitCycle
        An orbit whose modes are all affine (raises ValueError otherwise).
    """

    def __init__(self, lc):
        model = lc.model
        self.period = lc.period
        self.C = model.output_row.copy()
        self.segments = []
        for j, mode in enumerate(lc.modes):
            aff = affine_mode(model.mode(mode), model.n_x)
            if aff is None:
                raise ValueError(f"mode {mode!r} is not affine: use the grid method (TheoryHTF)")
            ta, tb = lc.segment_bounds[j]
            self.segments.append((aff.A, aff.b_u, ta, tb - ta, scipy.linalg.expm(aff.A * (tb - ta))))
        self.jumps = orbit_event_jumps(lc)
        self.closing = closing_jump(lc)
        mono = np.eye(model.n_x)
        for j, (_, _, _, _, E) in enumerate(self.segments):
            if j > 0:
                mono = self.jumps[j - 1].S @ mono
            mono = E @ mono
        if self.closing is not None:
            mono = self.closing.S @ mono
        self.monodromy = mono

    def values(self, s, k) -> np.ndarray:
        """``H_k(s)`` for pairs of ``s`` (rad/s, complex) and ``k`` (int), shape (n,)."""
        s = np.atleast_1d(np.asarray(s, dtype=complex))
        k = np.broadcast_to(np.asarray(k), s.shape)
        wp = 2 * np.pi / self.period
        ck = 1j * k * wp
        z = s + ck
        tiny = 1e-9 * wp
        if np.any(np.abs(s) < tiny) or np.any(np.abs(z) < tiny):
            raise ValueError("s = 0 or s + j k wp = 0 is a removable singularity of the closed "
                             "form: evaluate those values with the grid method (TheoryHTF)")
        n = len(self.C)
        eye = np.eye(n)
        qs = [np.linalg.solve(A[None] - s[:, None, None] * eye, np.broadcast_to(b, (len(s), n))[..., None])[..., 0]
              for A, b, _, _, _ in self.segments]
        # p(T) = exp(-s T) M p(0) + r: r from p(0) = 0
        r = np.zeros((len(s), n), complex)
        for j, ((_, _, _, h, E), q) in enumerate(zip(self.segments, qs)):
            if j > 0:
                r = r @ self.jumps[j - 1].S.T + self.jumps[j - 1].J
            r = np.exp(-s * h)[:, None] * ((r + q) @ E.T) - q
        if self.closing is not None:
            r = r @ self.closing.S.T + self.closing.J
        lhs = eye[None] - np.exp(-s * self.period)[:, None, None] * self.monodromy[None]
        p = np.linalg.solve(lhs, r[..., None])[..., 0]
        H = np.zeros(len(s), complex)
        for j, ((A, _, ta, h, E), q) in enumerate(zip(self.segments, qs)):
            if j > 0:
                p = p @ self.jumps[j - 1].S.T + self.jumps[j - 1].J
            w = np.linalg.solve(A.T[None] - z[:, None, None] * eye,
                                np.broadcast_to(self.C, (len(s), n))[..., None])[..., 0]
            v = p + q
            CFv = np.sum(w * (np.exp(-z * h)[:, None] * (v @ E.T) - v), axis=1)
            with np.errstate(divide="ignore", invalid="ignore"):
                g = np.where(k == 0, h, (np.exp(-ck * h) - 1) / np.where(k == 0, 1, -ck))
            H += np.exp(-ck * ta) * (CFv - g * (q @ self.C))
            p = np.exp(-s * h)[:, None] * (v @ E.T) - q
        return H / self.period


MARGINAL_STEPS = 5  # the marginal mode's node step a fifth of max_step (the VHOP's: 2e-5 s, 1e-5 of its residues)
POLE_OFFSET = 1e-3  # of wp: an autonomous HTF's regular part on a pole, the mean of two values this far


def theory_htf(lc, n_harmonics: int, *, band_hz: float, df_hz: float, max_step: float = 1e-4,
               chunk: int = 4000, progress=None, method: Method = "auto") -> HTF:
    """The model-based HTF of ``lc`` as an :class:`~estimation.htf.HTF`.

    The grid of output frequency has spacing ``df_hz`` and covers
    ``|w - k wp| <= band`` for every ``|k| <= N``; ``G_k`` is filled (and
    marked identified) exactly there, each value computed at its own input
    frequency ``nu = w - k wp`` (no interpolation).

    ``method``: ``"closed-form"`` (:class:`AffineTheoryHTF`, every mode
    affine; the values at ``nu = 0`` or ``w = 0`` by the grid method),
    ``"grid"`` (:class:`TheoryHTF`, steps of at most ``max_step`` s, any
    modes) or ``"auto"`` (closed form where possible).

    An orbit that keeps its own time (SPEC 14) has poles on the imaginary axis at every
    ``w = m wp``: they are the HTF's :class:`~estimation.marginal.MarginalMode` (``b_l`` for
    the poles within the band, from :meth:`TheoryHTF.marginal_mode`), and its grid holds the
    rest, regular there (on a pole itself, the mean of the values ``POLE_OFFSET wp`` to
    either side).
    """
    check_n_harmonics(n_harmonics)
    if not (np.isfinite(band_hz) and band_hz > 0):
        raise ValueError(f"band_hz={band_hz} must be > 0 (Hz)")
    if not (np.isfinite(df_hz) and df_hz > 0):
        raise ValueError(f"df_hz={df_hz} must be > 0 (Hz)")
    if method not in METHODS:
        raise ValueError(f"method={method!r} must be one of {METHODS}")
    N = (n_harmonics - 1) // 2
    fp = 1 / lc.period
    f_max = band_hz + N * fp
    m = int(np.ceil(f_max / df_hz))
    f = df_hz * np.arange(-m, m + 1)
    G = np.zeros((n_harmonics, len(f)), complex)
    ident = np.zeros(G.shape, bool)
    for i, k in enumerate(range(-N, N + 1)):
        ident[i] = np.abs(f - k * fp) <= band_hz
    rows, cols = np.nonzero(ident)
    ks = rows - N
    nu = f[cols] - ks * fp
    affine = all(affine_mode(lc.model.mode(mo), lc.model.n_x) is not None for mo in lc.modes)
    if method == "closed-form" and not affine:
        raise ValueError("method='closed-form' needs every mode affine; use 'grid'")
    values = _ModelValues(lc, n_harmonics, method, affine, max_step, chunk, progress)
    marginal = None
    if not lc.model.autonomous:
        G[rows, cols] = values(nu, ks)
    else:
        # the poles nu = -l fp within the band and beyond to N: what is left on the grid decays
        L = max(int(np.ceil(band_hz / fp)) + 1, N)
        f0 = np.asarray(lc.model.mode(lc.modes[0]).flow(lc.state0, 0.0, lc.model.clock(0.0)),
                        dtype=float).ravel()
        lin = orbit_linearization(lc, max_step / MARGINAL_STEPS)
        marginal = TheoryHTF(lin).marginal_mode(L, N + L, f0)

        def regular(nu_, ks_):
            H = values(nu_, ks_)
            for k in np.unique(ks_):
                on = ks_ == k
                H[on] -= marginal.pole_part(int(k), 2 * np.pi * (nu_[on] + k * fp))
            return H

        pole = np.abs(nu / fp - np.round(nu / fp)) < 1e-9
        off = np.flatnonzero(~pole)
        G[rows[off], cols[off]] = regular(nu[off], ks[off])
        on = np.flatnonzero(pole)
        if len(on):
            d = POLE_OFFSET * fp
            G[rows[on], cols[on]] = 0.5 * (regular(nu[on] + d, ks[on]) + regular(nu[on] - d, ks[on]))
    return HTF(np.arange(-N, N + 1), 2 * np.pi * f, G, lc.period, ident,
               {"source": "model-based (saltation-aware linearisation)", "band_hz": band_hz,
                "df_hz": df_hz, "max_step_s": max_step, "method": values.method_used},
               marginal=marginal)


class _ModelValues:
    """``(nu (Hz), k) -> H_k(j 2 pi nu)`` for arrays of pairs, by the closed form where every
    mode is affine (the removable singularities ``nu = 0``, ``w = 0`` by the grid), by the
    grid method otherwise."""

    def __init__(self, lc, n_harmonics, method, affine, max_step, chunk, progress):
        self.lc, self.n_harmonics, self.method, self.affine = lc, n_harmonics, method, affine
        self.max_step, self.chunk, self.progress = max_step, chunk, progress
        self._af = self._th = None
        self.used = set()

    @property
    def method_used(self) -> str:
        return "closed-form" if "closed-form" in self.used else "grid"

    def __call__(self, nu, ks):
        fp = 1 / self.lc.period
        H = np.zeros(len(nu), complex)
        by_grid = np.ones(len(nu), bool)
        if self.method != "grid" and self.affine:
            # the closed form's removable singularities: nu = 0 and w = 0
            by_grid = (np.abs(nu) < 2e-9 * fp) | (np.abs(nu + ks * fp) < 2e-9 * fp)
            if self._af is None:
                self._af = AffineTheoryHTF(self.lc)
            ok = np.flatnonzero(~by_grid)
            for a in range(0, len(ok), 16 * self.chunk):  # 64k values a batch: ~60 MB of 4x4 systems
                sel = ok[a:a + 16 * self.chunk]
                H[sel] = self._af.values(2j * np.pi * nu[sel], ks[sel])
            if len(ok):
                self.used.add("closed-form")
        if by_grid.any():
            if self._th is None:
                self._th = TheoryHTF(orbit_linearization(self.lc, self.max_step))
            N = (self.n_harmonics - 1) // 2
            todo = np.flatnonzero(by_grid)
            batches = [todo[ks[todo] == k] for k in range(-N, N + 1)]
            batches = [b[a:a + self.chunk] for b in batches if len(b)
                       for a in range(0, len(b), self.chunk)]
            for n_done, sel in enumerate(batches):
                out = self._th.harmonics(2j * np.pi * nu[sel], self.n_harmonics,
                                         only=[int(ks[sel[0]])])
                H[sel] = out[:, 0]
                if self.progress is not None:
                    self.progress(n_done + 1, len(batches))
            self.used.add("grid")
        return H
