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

import numpy as np

from estimation.htf import HTF, check_n_harmonics
from vhop_casadi.linearize import OrbitLinearization, orbit_linearization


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


def theory_htf(lc, n_harmonics: int, *, band_hz: float, df_hz: float, max_step: float = 1e-4,
               chunk: int = 4000, progress=None) -> HTF:
    """The model-based HTF of ``lc`` as an :class:`~estimation.htf.HTF`.

    The grid of output frequency has spacing ``df_hz`` and covers
    ``|w - k wp| <= band`` for every ``|k| <= N``; ``G_k`` is filled (and
    marked identified) exactly there, each value computed at its own input
    frequency ``nu = w - k wp`` (no interpolation).
    """
    check_n_harmonics(n_harmonics)
    if not (np.isfinite(band_hz) and band_hz > 0):
        raise ValueError(f"band_hz={band_hz} must be > 0 (Hz)")
    if not (np.isfinite(df_hz) and df_hz > 0):
        raise ValueError(f"df_hz={df_hz} must be > 0 (Hz)")
    N = (n_harmonics - 1) // 2
    fp = 1 / lc.period
    f_max = band_hz + N * fp
    m = int(np.ceil(f_max / df_hz))
    f = df_hz * np.arange(-m, m + 1)
    th = TheoryHTF(orbit_linearization(lc, max_step))
    G = np.zeros((n_harmonics, len(f)), complex)
    ident = np.zeros(G.shape, bool)
    wanted = []
    for i, k in enumerate(range(-N, N + 1)):
        sel = np.flatnonzero(np.abs(f - k * fp) <= band_hz)
        ident[i, sel] = True
        wanted.append((i, sel, f[sel] - k * fp))
    # one batch per harmonic's input frequencies; each row gives all H_k
    todo = [(i, sel[a:a + chunk], nu[a:a + chunk]) for i, sel, nu in wanted
            for a in range(0, len(sel), chunk)]
    for n_done, (i, sel, nu) in enumerate(todo):
        H = th.harmonics(2j * np.pi * nu, n_harmonics, only=[i - N])
        G[i, sel] = H[:, 0]
        if progress is not None:
            progress(n_done + 1, len(todo))
    return HTF(np.arange(-N, N + 1), 2 * np.pi * f, G, lc.period, ident,
               {"source": "model-based (saltation-aware linearisation)", "band_hz": band_hz,
                "df_hz": df_hz, "max_step_s": max_step})
