"""A smooth scalar LTP system with a harmonic-balance HTF, for estimator tests.

``xdot = -(a0 + a1 cos(wp t)) x + (b0 + b1 sin(wp t)) u``, ``y = x``.
"""
import numpy as np

A0, A1, B0, B1, T = 2.0, 1.0, 1.0, 0.5, 0.33
WP = 2 * np.pi / T


def htf_harmonic_balance(k, omega, n_trunc=40):
    """``G_k(omega)`` by harmonic balance (Toeplitz), convention of estimation.htf."""
    omega = np.atleast_1d(np.asarray(omega, float))
    n = np.arange(-n_trunc, n_trunc + 1)
    out = np.empty(len(omega), complex)
    for j, w in enumerate(omega):
        nu = w - k * WP
        M = np.diag(1j * (nu + n * WP) + A0).astype(complex)
        M += np.diag(np.full(2 * n_trunc, A1 / 2), 1) + np.diag(np.full(2 * n_trunc, A1 / 2), -1)
        b = np.zeros(2 * n_trunc + 1, complex)
        b[n_trunc] = B0
        b[n_trunc + 1] = B1 / 2j
        b[n_trunc - 1] = -B1 / 2j
        out[j] = np.linalg.solve(M, b)[n_trunc + k]
    return out


def simulate(t, u, n_nodes=6):
    """Response from x(0) = 0 to ``u`` held first-order between uniform samples ``t``.

    Exact integrating factor ``exp(-int a)`` with ``int a = a0 t + a1/wp sin(wp t)``;
    the input integral over each step by Gauss-Legendre with ``n_nodes`` nodes
    (error ~1e-14 relative for 1 ms steps).
    """
    h = t[1] - t[0]
    xg, wg = np.polynomial.legendre.leggauss(n_nodes)
    s = 0.5 * (xg + 1)  # nodes in [0, 1]

    def Aint(tt):
        return A0 * tt + A1 / WP * np.sin(WP * tt)

    ta = t[:-1, None]
    tau = ta + h * s[None, :]
    uu = u[:-1, None] + (u[1:] - u[:-1])[:, None] * s[None, :]
    b = B0 + B1 * np.sin(WP * tau)
    t_end = t[1:, None]
    q = 0.5 * h * np.sum(wg * np.exp(-(Aint(t_end) - Aint(tau))) * b * uu, axis=1)
    phi = np.exp(-(Aint(t[1:]) - Aint(t[:-1])))
    x = np.zeros(len(t))
    xn = 0.0
    for n in range(len(t) - 1):
        xn = phi[n] * xn + q[n]
        x[n + 1] = xn
    return x
