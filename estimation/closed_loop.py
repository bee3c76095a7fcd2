"""Feedback around an LTP system from its HTF: the harmonic matrix, the closed loop's HTF, the
harmonic Nyquist criterion and the gains where the orbit loses stability.

The harmonic matrix at input frequency ``nu`` (rad/s) maps the input's lines at
``nu + m wp`` to the output's at ``nu + n wp``:

    H(nu)[n, m] = G_(n-m)(nu + n wp),        n, m = -M..M,

with ``M`` large enough that the rows and columns at ``+-M`` lie outside the HTF's grid (they
are zero there). An LTI controller in the loop ``u = r - c * y`` acts on every line alone,
``C(nu) = diag(c(nu + n wp))``, so the closed loop from a reference ``r`` added to ``u`` is

    T(nu) = (I + H(nu) C(nu))^-1 H(nu)

(Wereley 1991; Mollerstedt 2000; Sandberg, Mollerstedt & Bernhardsson 2005). The closed loop
has the Floquet multiplier ``exp(j nu T)`` where ``det(I + H C)`` vanishes at ``nu``: for
``c = K d(s)``, where ``-1/K`` is an eigenvalue of ``H D``; a multiplier crosses +1 at
``nu = 0`` and -1 at ``nu = wp/2``. The number of closed-loop Floquet exponents in the right
half of the strip ``|Im s| < wp/2`` is minus the winding number of ``det(I + H(nu) C(nu))``
over one period of ``nu`` (the open loop's orbit is stable, so it adds none).

A digital controller sampled at ``fs`` is taken in continuous time: its delay
``exp(-j w d / fs)`` is exact, its first-order hold is ``sinc^2(w / (2 fs))`` (the linear
interpolation's response), the sampling's aliases are left out (the HTF's band is well
below ``fs / 2``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
from scipy.optimize import linear_sum_assignment

from .htf import HTF

# the largest relative change of a critical gain between the HTF's whole input band and its
# lower half for which the band is taken as wide enough to say
BAND_CHANGE_LIMIT = 0.05
# an eigenvalue is taken as the system's, not the noise's, beyond this many times the radius
# of the disc that the errors' own eigenvalues fill, and beyond 2 sigma
NOISE_DISC = 3.0
NU_CHUNK = 32  # input frequencies whose harmonic matrices are held at a time


@dataclass(frozen=True)
class DigitalGain:
    """``c = gain exp(-j w delay_samples / fs)``, first-order hold at ``fs`` (Hz) or none.

    ``delay_samples = 0`` and ``hold=False`` is a continuous gain (``fs`` unused).
    """

    gain: float = 1.0
    delay_samples: int = 0
    fs: float | None = None
    hold: bool = True

    def __post_init__(self):
        if not np.isfinite(self.gain):
            raise ValueError(f"gain={self.gain} must be finite")
        if not (isinstance(self.delay_samples, (int, np.integer)) and self.delay_samples >= 0):
            raise ValueError(f"delay_samples={self.delay_samples} must be an integer >= 0")
        if (self.delay_samples or self.hold) and not (self.fs is not None and np.isfinite(self.fs)
                                                      and self.fs > 0):
            raise ValueError(f"fs={self.fs} must be > 0 (Hz) for a delay or a hold")

    def response(self, omega) -> np.ndarray:
        """``c(j omega)`` at angular frequencies ``omega`` (rad/s)."""
        w = np.asarray(omega, dtype=float)
        c = np.full(w.shape, complex(self.gain))
        if self.delay_samples:
            c = c * np.exp(-1j * w * self.delay_samples / self.fs)
        if self.hold:
            c = c * np.sinc(w / (2 * np.pi * self.fs)) ** 2
        return c

    def with_gain(self, gain: float) -> "DigitalGain":
        return DigitalGain(float(gain), self.delay_samples, self.fs, self.hold)


def controller_response(controller, omega) -> np.ndarray:
    """``c(j omega)`` of a :class:`DigitalGain`, a number (a gain) or a python-control
    ``TransferFunction`` / ``StateSpace`` (SISO; a discrete one at ``z = exp(j omega dt)``)."""
    w = np.asarray(omega, dtype=float)
    if isinstance(controller, DigitalGain):
        return controller.response(w)
    if np.isscalar(controller) and np.isreal(controller):
        if not np.isfinite(controller):
            raise ValueError(f"gain={controller} must be finite")
        return np.full(w.shape, complex(controller))
    if not (hasattr(controller, "isdtime") and hasattr(controller, "ninputs")):
        raise TypeError(f"controller {controller!r} must be a number, a DigitalGain or a "
                        "python-control TransferFunction / StateSpace")
    if controller.ninputs != 1 or controller.noutputs != 1:
        raise ValueError(f"controller has {controller.ninputs} inputs and {controller.noutputs} "
                         "outputs: the loop is single-input single-output")
    x = np.exp(1j * w * controller.dt) if controller.isdtime(strict=True) else 1j * w
    return np.asarray(controller(x.ravel()), dtype=complex).reshape(w.shape)


def matrix_order(htf: HTF) -> int:
    """``M`` of the harmonic matrix: the lines ``n = -M..M`` reach past the HTF's grid."""
    return int(np.ceil(np.max(np.abs(htf.omega)) / htf.omega_p)) + 1


def input_band(htf: HTF) -> float:
    """The widest input frequency ``|w - k wp|`` (rad/s) at which ``G`` is identified."""
    k = htf.harmonics[:, None] * htf.omega_p
    nu = np.abs(htf.omega[None, :] - k)
    if not htf.identified.any():
        raise ValueError("the HTF is identified nowhere")
    return float(nu[htf.identified].max())


def harmonic_matrices(htf: HTF, nu, *, std: bool = False, input_limit: float | None = None):
    """``H(nu)`` for each input frequency in ``nu`` (rad/s), shape ``(len(nu), 2M+1, 2M+1)``
    (``std``: the entries' ``G_std`` instead). ``input_limit`` (rad/s): the columns whose input
    line ``|nu + m wp|`` lies above it are zero (the HTF truncated to that input band)."""
    nu = np.atleast_1d(np.asarray(nu, dtype=float))
    M = matrix_order(htf)
    n = np.arange(-M, M + 1)
    S = len(n)
    W = nu[:, None] + n[None, :] * htf.omega_p
    H = np.zeros((len(nu), S, S), dtype=float if std else complex)
    for k in htf.harmonics:
        k = int(k)
        rows = np.arange(max(0, k), min(S, S + k))  # i - k within 0..S-1
        if not len(rows):
            continue
        g = (htf.evaluate_std if std else htf.evaluate)(k, W[:, rows])
        H[:, rows, rows - k] = g
    if input_limit is not None:
        H *= (np.abs(W) <= input_limit + 1e-9 * htf.omega_p)[:, None, :]
    return H


def controller_matrices(htf: HTF, controller, nu) -> np.ndarray:
    """The diagonals ``c(nu + n wp)``, shape ``(len(nu), 2M+1)``."""
    nu = np.atleast_1d(np.asarray(nu, dtype=float))
    M = matrix_order(htf)
    W = nu[:, None] + np.arange(-M, M + 1)[None, :] * htf.omega_p
    return controller_response(controller, W)


def return_difference_det(htf: HTF, controller, nu) -> np.ndarray:
    """``det(I + H(nu) C(nu))`` for each ``nu`` (rad/s)."""
    H = harmonic_matrices(htf, nu)
    L = H * controller_matrices(htf, controller, nu)[:, None, :]
    L += np.eye(L.shape[1])
    return np.linalg.det(L)


def unstable_exponents(htf: HTF, controller, *, n_grid: int = 512, max_depth: int = 12) -> int:
    """The number of closed-loop Floquet exponents with a positive real part (harmonic Nyquist).

    Minus the winding number of ``det(I + H C)`` over ``nu`` in ``[-wp/2, wp/2]``, from a
    grid of ``n_grid`` intervals, each split in two until the phase moves by less than
    pi/4 across it (ValueError if that takes more than ``max_depth`` splits: a zero on the
    axis, the loop at the edge of stability).
    """
    wp = htf.omega_p
    nu = np.linspace(-wp / 2, wp / 2, n_grid + 1)
    f = return_difference_det(htf, controller, nu)
    total = 0.0
    stack = [(nu[i], nu[i + 1], f[i], f[i + 1], 0) for i in range(n_grid)]
    while stack:
        a, b, fa, fb, depth = stack.pop()
        step = np.angle(fb / fa)
        if abs(step) < np.pi / 4:
            total += step
            continue
        if depth >= max_depth:
            raise ValueError(f"det(I + H C) passes near zero at nu = {a / (2 * np.pi):.6g} Hz: "
                             "the loop is at the edge of stability")
        m = 0.5 * (a + b)
        fm = return_difference_det(htf, controller, [m])[0]
        stack += [(a, m, fa, fm, depth + 1), (m, b, fm, fb, depth + 1)]
    return int(round(-total / (2 * np.pi)))


def closed_loop_htf(htf: HTF, controller, *, check_stable: bool = True) -> HTF:
    """The HTF from a reference ``r`` added to the input to the output, ``u = r - c y``.

    On a grid of step ``wp / P`` (``P`` the smallest whole number of points per ``wp`` at
    least as fine as the open loop's grid), the harmonics ``|k| <= N`` of the open loop's
    ``n_h``, identified where the input line lies in the open loop's input band. ``G_std``
    is propagated to first order, ``dT = S dH S'`` with ``S = (I + H C)^-1`` and ``S' = (I + C
    H)^-1``, the entries' errors taken as independent. An unstable closed loop has no steady
    response: refused when ``check_stable``.
    """
    if check_stable:
        z = unstable_exponents(htf, controller)
        if z:
            raise ValueError(f"the closed loop has {z} unstable Floquet exponent(s): it has no "
                             "steady response (see critical_gains)")
    wp = htf.omega_p
    dw = htf.omega[1] - htf.omega[0]
    P = int(np.ceil(wp / dw - 1e-9))
    nu = wp * np.arange(P) / P
    M = matrix_order(htf)
    S_n = 2 * M + 1
    N = htf.n_harmonics // 2
    # output line n of nu_j is the grid point (j + n P) of step wp / P
    w_max = np.max(np.abs(htf.omega))
    n_out = int(np.floor(w_max / wp))
    lines = np.arange(-n_out - 1, n_out + 1)
    omega = (np.arange(P)[None, :] + lines[:, None] * P).ravel() * (wp / P)
    G = np.zeros((2 * N + 1, len(omega)), complex)
    Gv = np.zeros(G.shape)
    eye = np.eye(S_n)
    for j0 in range(0, P, NU_CHUNK):  # a chunk of nu at a time: (chunk, S, S) arrays
        sel = slice(j0, min(j0 + NU_CHUNK, P))
        H = harmonic_matrices(htf, nu[sel])
        C = controller_matrices(htf, controller, nu[sel])
        Sens = np.linalg.inv(eye + H * C[:, None, :])  # (I + H C)^-1
        T = Sens @ H
        Tvar = (np.abs(Sens) ** 2) @ (harmonic_matrices(htf, nu[sel], std=True) ** 2) \
            @ (np.abs(np.linalg.inv(eye + C[:, :, None] * H)) ** 2)  # S' = (I + C H)^-1
        for a, n in enumerate(lines):
            i = n + M
            cols = slice(a * P + sel.start, a * P + sel.stop)
            for k in range(-N, N + 1):
                if 0 <= i - k < S_n:
                    G[k + N, cols] = T[:, i, i - k]
                    Gv[k + N, cols] = Tvar[:, i, i - k]
    keep = np.abs(omega) <= w_max
    omega, G, Gv = omega[keep], G[:, keep], Gv[:, keep]
    band = input_band(htf)
    ident = np.abs(omega[None, :] - np.arange(-N, N + 1)[:, None] * wp) <= band + 1e-9 * wp
    meta = {"source": "closed loop u = r - c y", "open_loop": dict(htf.metadata),
            "controller": repr(controller)}
    return HTF(np.arange(-N, N + 1), omega, np.where(ident, G, 0), htf.period, ident, meta,
               np.sqrt(np.where(ident, Gv, 0.0)))


@dataclass(frozen=True)
class CriticalGain:
    """A gain ``K`` of ``c = K d`` at which a closed-loop multiplier reaches the unit circle.

    Attributes
    ----------
    gain : float
        ``K`` (the controller's unit: N/m for the VHOP's height feedback).
    multiplier : complex
        ``exp(j nu T)``: 1, -1 or one of a complex pair.
    nu_hz : float
        The input frequency of the crossing (Hz), in ``[0, 1/(2T)]``.
    interval : tuple of float
        ``K`` over the 2-sigma range of the eigenvalue that ``G_std`` gives (first order);
        ``(-inf, inf)`` where that range reaches 0.
    band_change : float
        ``|K_half - K| / |K|``, ``K_half`` from the HTF cut to the lower half of its input
        band: how much the band's edge still moves the gain (inf where the half band has
        no such crossing or, at +1 and -1, keeps every line of the whole).
    """

    gain: float
    multiplier: complex
    nu_hz: float
    interval: tuple
    band_change: float

    def to_dict(self) -> dict:
        mu = complex(self.multiplier)
        return {"gain": self.gain,
                "multiplier": mu.real if abs(mu.imag) < 1e-12 else [mu.real, mu.imag],
                "nu_hz": float(self.nu_hz), "interval": [float(v) for v in self.interval],
                "band_change": float(self.band_change)}


def _eigen(htf, d, nu, input_limit=None):
    """Eigenvalues of ``H(nu) D(nu)`` and the first-order standard deviation of each from
    ``G_std``: ``d lambda = w^H dH D v / (w^H v)`` (left and right eigenvectors ``w``,
    ``v``), the entries' errors independent."""
    H = harmonic_matrices(htf, [nu], input_limit=input_limit)[0]
    Hs = harmonic_matrices(htf, [nu], std=True, input_limit=input_limit)[0]
    D = controller_matrices(htf, d, [nu])[0]
    L = H * D[None, :]
    flip = _mirror(htf, nu, len(L))
    if flip is not None:
        # a real system's lines at -w are the conjugates of those at w: at nu = 0 and wp/2
        # the loop maps onto itself, so its eigenvalues are real or pairs. An estimate holds
        # it but at w = 0, where G_k(0) and G_-k(0) are separate unknowns (their errors
        # nearly equal: the same bin's data): made to hold.
        L = 0.5 * (L + np.conj(L[np.ix_(flip, flip)]))
    lam, vl, vr = scipy.linalg.eig(L, left=True, right=True)
    num = np.einsum("ni,nm,mi->i", np.abs(vl) ** 2, Hs ** 2, np.abs(D[:, None] * vr) ** 2)
    sigma = np.sqrt(num) / np.abs(np.sum(np.conj(vl) * vr, axis=0))
    radius = float(noise_radius(Hs * np.abs(D)[None, :]))
    significant = (np.abs(lam) > NOISE_DISC * radius) & (np.abs(lam) > 2 * sigma)
    return lam, sigma, significant


def noise_radius(E) -> np.ndarray:
    """The radius of the disc in which a matrix of independent errors of sizes ``E`` (the
    last two axes) has its eigenvalues (the circular law): the rms norm of its rows that
    hold errors. An eigenvalue inside it may be the noise's own."""
    rows = np.maximum(1, np.count_nonzero(E.any(axis=-1), axis=-1))
    return np.sqrt(np.sum(E ** 2, axis=(-2, -1)) / rows)


def _mirror(htf, nu, size):
    """The index of the line at ``-(nu + n wp)`` for each line ``n`` when ``nu`` is 0 or
    ``wp/2`` (the outermost line, zero, maps onto itself), else None."""
    i = np.arange(size)
    if nu == 0:
        return i[::-1]
    if np.isclose(nu, htf.omega_p / 2, rtol=1e-12, atol=0):
        return np.r_[i[-2::-1], size - 1]
    return None


def _real_crossings(htf, d, nu, input_limit=None):
    """``(K, lambda, sigma_lambda)`` of each real non-zero eigenvalue of ``H(nu) D(nu)``."""
    lam, sigma, significant = _eigen(htf, d, nu, input_limit)
    scale = np.max(np.abs(lam))
    real = (np.abs(lam.imag) <= 1e-7 * scale) & (np.abs(lam) > 1e-9 * scale) & significant
    return [(-1.0 / lam[i].real, lam[i].real, float(sigma[i])) for i in np.flatnonzero(real)]


def _interval(lam, sigma):
    lo, hi = lam - 2 * sigma, lam + 2 * sigma
    if lo <= 0 <= hi:
        return (-np.inf, np.inf)
    return tuple(sorted((-1.0 / lo, -1.0 / hi)))


def _complex_crossings(htf, d, n_scan, bounds, input_limit=None):
    """``(nu, lambda, sigma)`` where an eigenlocus of ``H D`` crosses the real axis for ``nu``
    in ``(0, wp/2)`` at a gain ``-1/lambda`` within ``bounds`` (``K_min < 0 < K_max``): the
    eigenvalues tracked between scan points by the nearest match, the crossing bisected on
    ``nu``."""
    wp = htf.omega_p
    nus = np.linspace(0, wp / 2, n_scan + 1)[1:-1]
    H = harmonic_matrices(htf, nus, input_limit=input_limit)
    D = controller_matrices(htf, d, nus)
    lams = np.linalg.eigvals(H * D[:, None, :])
    radius = noise_radius(harmonic_matrices(htf, nus, std=True, input_limit=input_limit)
                          * np.abs(D)[:, None, :])

    def eig_near(nu, target):
        Hn = (harmonic_matrices(htf, [nu], input_limit=input_limit)[0]
              * controller_matrices(htf, d, [nu])[0][None, :])
        lam = np.linalg.eigvals(Hn)
        return lam[np.argmin(np.abs(lam - target))]

    found = []
    for j in range(len(nus) - 1):
        a, b = lams[j], lams[j + 1]
        r, c = linear_sum_assignment(np.abs(a[:, None] - b[None, :]))
        for i, m in zip(r, c):
            la, lb = a[i], b[m]
            if la.imag * lb.imag >= 0:
                continue
            K_est = -1.0 / (0.5 * (la.real + lb.real))
            if not bounds[0] < K_est < bounds[1]:
                continue  # past the real crossings: the orbit is already unstable there
            if min(abs(la), abs(lb)) <= NOISE_DISC * max(radius[j], radius[j + 1]):
                continue  # within the noise's disc
            lo, hi, llo = nus[j], nus[j + 1], la
            for _ in range(30):  # nu to 2^-30 of the scan's step
                mid = 0.5 * (lo + hi)
                lm = eig_near(mid, llo)
                if lm.imag * llo.imag > 0:
                    lo, llo = mid, lm
                else:
                    hi = mid
            nu = 0.5 * (lo + hi)
            lam, sigma, significant = _eigen(htf, d, nu, input_limit)
            i = np.argmin(np.abs(lam - llo))
            if significant[i]:
                found.append((nu, lam[i], float(sigma[i])))
    return found


def critical_gains(htf: HTF, controller=None, *, n_scan: int = 64,
                   band_change_limit: float = BAND_CHANGE_LIMIT) -> list:
    """The two gains ``K`` of ``c = K d``, one positive and one negative, nearest 0 at which
    the orbit (stable in open loop) loses stability, through +1, -1 or a complex pair: the
    closed loop is stable for ``K`` between them.

    Parameters
    ----------
    htf : HTF
        The open loop.
    controller : DigitalGain, optional
        ``d``: its delay and hold are kept, its gain ignored (``K`` is sought). Default: a
        continuous gain.
    n_scan : int
        Points of ``nu`` in ``(0, wp/2)`` scanned for complex crossings.
    band_change_limit : float
        ValueError when a gain moves by more than this (relative) between the HTF's whole
        input band and its lower half: the band is too narrow to say.

    Returns
    -------
    list of CriticalGain, by increasing ``|K|`` (fewer than two where a side has none: only
    eigenvalues within 2 sigma of 0 or within ``NOISE_DISC`` times the radius of the disc
    that ``G_std``'s own eigenvalues fill count as none).
    """
    d = DigitalGain(1.0, 0, None, False) if controller is None else controller.with_gain(1.0)
    wp = htf.omega_p
    half = 0.5 * input_band(htf)
    cands = []
    for nu, mu in ((0.0, 1.0), (wp / 2, -1.0)):
        cut = _real_crossings(htf, d, nu, input_limit=half)
        lines = nu + np.arange(-matrix_order(htf), matrix_order(htf) + 1) * wp
        # a half band that keeps every line of the whole says nothing: too few lines
        tells = np.sum(np.abs(lines) <= half) < np.sum(np.abs(lines) <= 2 * half)
        for K, lam, sig in _real_crossings(htf, d, nu):
            near = [Kc for Kc, _, _ in cut if np.sign(Kc) == np.sign(K)]
            change = min(abs(Kc - K) for Kc in near) / abs(K) if near and tells else np.inf
            cands.append(CriticalGain(float(K), complex(mu), nu / (2 * np.pi), _interval(lam, sig),
                                      float(change)))
    bounds = (max([c.gain for c in cands if c.gain < 0], default=-np.inf),
              min([c.gain for c in cands if c.gain > 0], default=np.inf))
    cut = [-1.0 / lam.real for _, lam, _ in _complex_crossings(htf, d, n_scan, bounds, half)]
    for nu, lam, sig in _complex_crossings(htf, d, n_scan, bounds):
        K = -1.0 / lam.real
        near = [Kc for Kc in cut if np.sign(Kc) == np.sign(K)]
        change = min(abs(Kc - K) for Kc in near) / abs(K) if near else np.inf
        cands.append(CriticalGain(float(K), complex(np.exp(1j * nu * htf.period)),
                                  nu / (2 * np.pi), _interval(lam.real, sig), float(change)))
    out = [min(side, key=lambda c: abs(c.gain))
           for side in ([c for c in cands if c.gain > 0], [c for c in cands if c.gain < 0]) if side]
    out.sort(key=lambda c: abs(c.gain))
    for c in out:
        if c.band_change > band_change_limit:
            moves = (f"moves by {100 * c.band_change:.3g} %" if np.isfinite(c.band_change)
                     else "cannot be checked (the half band has no such crossing, or no fewer lines)")
            raise ValueError(
                f"the HTF's input band ({half / np.pi:.3g} Hz) is too narrow to say: the "
                f"critical gain {c.gain:.6g} {moves} when the band is halved (at most "
                f"{100 * band_change_limit:g} %); identify with a wider design (vhop excite "
                "--f-max-hz)")
    return out


def _kind(mu) -> str:
    mu = complex(mu)
    if abs(mu.imag) > 1e-9:
        return "complex"
    return "+1" if mu.real > 0 else "-1"
