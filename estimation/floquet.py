"""The orbit's Floquet exponents in the estimate: the peak prior and the free-response poles."""
from __future__ import annotations

import numpy as np

PEAK_PRIOR_WIDTH_HZ = 0.5  # Sigma / 2 pi: the width a narrow pole is traded for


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
