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
from vhop_casadi.hybrid import affine_mode
from vhop_casadi.linearize import OrbitLinearization, orbit_event_jumps, orbit_linearization

Method = Literal["auto", "closed-form", "grid"]
METHODS = get_args(Method)


def _filon(c, h):
    """``(I0 - I1, I1)``: ``int_0^h exp(c r) (1 - r/h, r/h) dr`` for complex ``c``."""
    z = c * h
    small = np.abs(z) < 1e-2
    zs = np.where(small, 0, z)
    with np.errstate(divide="ignore", invalid="ignore"):
        ez = np.exp(zs)
        I0 = np.where(small, h * (1 + z / 2 + z ** 2 / 6 + z ** 3 / 24 + z ** 4 / 120),
                      h * (ez - 1) / np.where(small, 1, zs))
        I1 = np.where(small, h * (0.5 + z / 3 + z ** 2 / 8 + z ** 3 / 30 + z ** 4 / 144),
                      h * (ez * (zs - 1) + 1) / np.where(small, 1, zs) ** 2)
    return I0 - I1, I1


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
        self.monodromy = Phi if monodromy is None else np.asarray(monodromy)
        self._W, self._W_N = None, None

    def harmonics(self, s, n_harmonics: int, only=None) -> np.ndarray:
        """``H[i, k + N] = H_k(s_i)`` for ``k = -N..N``; ``s`` (rad/s) complex, shape (n_s,).

        ``only``: a list of ``k`` to compute (columns in that order) instead
        of all; the Fourier projection is the costly part.
        """
        s = np.atleast_1d(np.asarray(s, dtype=complex))
        N = (n_harmonics - 1) // 2
        lin = self.lin
        n = lin.n_x
        T = lin.period
        p = np.zeros((len(s), n), complex)
        z0 = np.empty((len(s), len(self.nodes)), complex)
        col = 0
        for j, seg in enumerate(lin.segments):
            if j > 0:
                jump = lin.jumps[j - 1]
                p = p @ jump.S.T + jump.J[None, :]
            h = seg.t[1] - seg.t[0]
            decay = np.exp(-s * h)[:, None]
            wa, wb = _filon(s, h)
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
        qT = p
        eye = np.eye(n)
        lhs = eye[None] - np.exp(-s * T)[:, None, None] * self.monodromy[None]
        p0 = np.linalg.solve(lhs, qT[..., None])[..., 0]
        cp = z0 + np.exp(-s[:, None] * self.nodes[None, :]) * (p0 @ self.CPhi.T)
        W = self._fourier_weights(N)
        if only is not None:
            W = W[:, np.asarray(only) + N]
        return cp @ W / T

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
            wa, wb = _filon(c, h)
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
        mono = np.eye(model.n_x)
        for j, (_, _, _, _, E) in enumerate(self.segments):
            if j > 0:
                mono = self.jumps[j - 1].S @ mono
            mono = E @ mono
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
    by_grid = np.ones(len(nu), bool)
    if method != "grid" and affine:
        # the closed form's removable singularities: nu = 0 and w = 0
        by_grid = (np.abs(nu) < 2e-9 * fp) | (np.abs(f[cols]) < 2e-9 * fp)
        af = AffineTheoryHTF(lc)
        ok = np.flatnonzero(~by_grid)
        for a in range(0, len(ok), 16 * chunk):  # batches of 64k values: ~60 MB of 4x4 systems
            sel = ok[a:a + 16 * chunk]
            G[rows[sel], cols[sel]] = af.values(2j * np.pi * nu[sel], ks[sel])
    if by_grid.any():
        th = TheoryHTF(orbit_linearization(lc, max_step))
        todo = np.flatnonzero(by_grid)
        batches = [todo[ks[todo] == k] for k in range(-N, N + 1)]
        batches = [b[a:a + chunk] for b in batches if len(b) for a in range(0, len(b), chunk)]
        for n_done, sel in enumerate(batches):
            H = th.harmonics(2j * np.pi * nu[sel], n_harmonics, only=[int(ks[sel[0]])])
            G[rows[sel], cols[sel]] = H[:, 0]
            if progress is not None:
                progress(n_done + 1, len(batches))
    return HTF(np.arange(-N, N + 1), 2 * np.pi * f, G, lc.period, ident,
               {"source": "model-based (saltation-aware linearisation)", "band_hz": band_hz,
                "df_hz": df_hz, "max_step_s": max_step,
                "method": "grid" if by_grid.all() else "closed-form"})
