"""The marginal mode of an orbit that keeps its own time (SPEC 14), as part of an HTF.

An input ``u`` moves the phase for good: ``dphi/dt = b(t) u(t)`` (``phi`` the time advance,
s; ``b = Z^T B`` the phase response curve times the input's direction, periodic), and the
output's deviation holds ``ydot_lc(t) phi(t)``. With ``b(t) = sum_l b_l exp(j l wp t)`` and
``ydot_lc(t) = sum_m c_m exp(j m wp t)`` this part of ``G_k(w)`` is

    sum_l c_(k-l) b_l / (j w - j (k - l) wp),

poles on the imaginary axis at every ``j m wp`` with residues ``c_m b_(k-m)``. An HTF keeps
these poles exactly (:class:`MarginalMode`) and the rest on its grid; a prediction
integrates the phase in time, so an input with a mean (a constant force shifts the period)
is predicted too.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class MarginalMode:
    """The phase mode's Fourier coefficients.

    Attributes
    ----------
    period : float
        ``T`` (s).
    b : ndarray of complex (2 L + 1,)
        ``b_l``, ``l = -L..L``: the phase's gain from the input (s per N s for the VHOP).
    c : ndarray of complex (2 M + 1,)
        ``c_m``, ``m = -M..M``: the output's rate on the orbit (m/s for the VHOP).
    """

    period: float
    b: np.ndarray
    c: np.ndarray

    def __post_init__(self):
        for name in ("b", "c"):
            v = np.asarray(getattr(self, name), dtype=complex)
            if v.ndim != 1 or len(v) % 2 != 1 or not np.all(np.isfinite(v)):
                raise ValueError(f"{name} must be finite coefficients -L..L (an odd count), "
                                 f"got shape {v.shape}")
            object.__setattr__(self, name, v)
        if not self.period > 0:
            raise ValueError(f"period={self.period} must be > 0 (s)")

    @property
    def omega_p(self) -> float:
        return 2 * np.pi / self.period

    def residue(self, k: int, m: int) -> complex:
        """``c_m b_(k-m)``: the residue of ``G_k`` at ``w = m wp`` (0 beyond the coefficients)."""
        L, M = len(self.b) // 2, len(self.c) // 2
        if abs(m) > M or abs(k - m) > L:
            return 0j
        return complex(self.c[m + M] * self.b[k - m + L])

    def pole_part(self, k: int, omega) -> np.ndarray:
        """The poles' part of ``G_k`` at ``omega`` (rad/s): ``sum_l c_(k-l) b_l / (j w - j (k -
        l) wp)`` (infinite on a pole)."""
        w = np.asarray(omega, dtype=float)
        L, M = len(self.b) // 2, len(self.c) // 2
        out = np.zeros(w.shape, complex)
        with np.errstate(divide="ignore", invalid="ignore"):
            for l in range(-L, L + 1):
                if abs(k - l) <= M:
                    out += self.c[k - l + M] * self.b[l + L] / (1j * (w - (k - l) * self.omega_p))
        return out

    def response(self, u, fs: float, t0: float = 0.0, n_harmonics: int | None = None) -> np.ndarray:
        """``ydot_lc(t) phi(t)`` for input samples ``u`` at rate ``fs`` (Hz) from ``t0`` (s),
        the input linear between samples and ``phi(t0) = 0`` (on the orbit before ``t0``);
        with ``n_harmonics = 2 N + 1`` only its output harmonics ``|k| <= N``, as an HTF
        truncated there has them (its grid part has no others to cancel theirs).

        ``phi = sum_l b_l phi_l``, ``phi_l = int exp(j l wp t) u dt`` integrated exactly:
        over each sample step in closed form (Filon's weights).
        """
        u = np.asarray(u, dtype=float)
        h = 1.0 / fs
        t = t0 + np.arange(len(u)) * h
        L, M = len(self.b) // 2, len(self.c) // 2
        N = None if n_harmonics is None else n_harmonics // 2
        wave = {m: np.exp(1j * m * self.omega_p * t) for m in range(-M, M + 1)}
        out = np.zeros(len(u))
        for l in range(-L, L + 1):
            z = 1j * l * self.omega_p
            wa, wb = filon_weights(z, h)
            phi = np.zeros(len(u), complex)
            phi[1:] = np.cumsum(wave.get(l, np.exp(z * t))[:-1] * (wa * u[:-1] + wb * u[1:]))
            ms = range(-M, M + 1) if N is None else range(max(-M, -N - l), min(M, N - l) + 1)
            rate = sum(self.c[m + M] * wave[m] for m in ms)
            out += (self.b[l + L] * phi * rate).real
        return out

    def to_arrays(self) -> dict:
        return {"marginal_b": self.b, "marginal_c": self.c}

    @classmethod
    def from_arrays(cls, f, period: float) -> "MarginalMode | None":
        """The mode from an HTF file's arrays, or None where it has none."""
        if "marginal_b" not in f.files:
            return None
        return cls(period, f["marginal_b"], f["marginal_c"])


def filon_weights(c, h):
    """``(int_0^h exp(c r) (1 - r/h) dr, int_0^h exp(c r) r/h dr)`` for complex ``c`` (an
    array or a number): the weights of a linear function's nodes in an exponential's
    integral (Filon's rule)."""
    z = np.asarray(c * h)
    small = np.abs(z) < 1e-2
    zs = np.where(small, 0, z)
    with np.errstate(divide="ignore", invalid="ignore"):
        ez = np.exp(zs)
        I0 = np.where(small, h * (1 + z / 2 + z ** 2 / 6 + z ** 3 / 24 + z ** 4 / 120),
                      h * (ez - 1) / np.where(small, 1, zs))
        I1 = np.where(small, h * (0.5 + z / 3 + z ** 2 / 8 + z ** 3 / 30 + z ** 4 / 144),
                      h * (ez * (zs - 1) + 1) / np.where(small, 1, zs) ** 2)
    return I0 - I1, I1
