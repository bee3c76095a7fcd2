"""The slow Floquet multiplier estimated from a record: from the peaks every ``G_k`` shares,
or from the record's own free response."""
from __future__ import annotations

from typing import Sequence

import numpy as np
import scipy.optimize

from .floquet import floquet_poles
from .problem import HTFProblem
from .record import Record
from .regularisation import choose_alpha
from .smoothing import moving_average
from .solvers import Solver
from .spectra import LINE_FLOOR

MU_HARMONICS = 11  # harmonics of the estimate that finds the slow multiplier
MU_HARMONICS_WIDE = 41  # the same with a wide band (its lines reach low outputs through |k| <= 20)
PEAK_HARMONICS = 2  # the G_k, |k| <= 2, whose peaks locate the pole
PEAK_WINDOW_HZ = 0.4  # half-width of the output-frequency window fitted around each peak
PEAK_LINES = 2  # input lines a peak's half-width must hold for the peaks to be believed
AUTO_MU_ALPHA = 1e-7  # alpha (Hz^4) used to estimate the multiplier when alpha is "auto"
REFINE_ALPHA = 1.0  # alpha (Hz^4) of the refinement: the structured fit's own GCV choice on the VHOP
REFINE_STEP = 0.02  # first simplex step (rad/s) of the refinement
REFINE_XATOL = 2e-3  # its tolerance on lambda (rad/s): |d mu| ~ 3e-4 at T = 0.33 s
REFINE_EVALUATIONS = 40
# harmonics of the refinement's model: on the VHOP chirps |mu - true| 0.0003 with 5,
# 0.0001-0.0002 with 11 at 5 times the time
REFINE_HARMONICS = 5


def pole_from_peaks(omega, G, identified, harmonics, period: float):
    """The slow Floquet exponent ``lambda`` (rad/s) from an HTF estimate, or None.

    Every ``G_k`` has poles at the output frequencies ``lambda + j m wp``
    (SPEC 11). Around each of them that lies inside the band of a ``G_k``,
    ``|k| <= PEAK_HARMONICS``, ``G_k`` is fitted by one pole with its own
    residue plus a straight background over ``+-PEAK_WINDOW_HZ``; the
    residues and backgrounds are linear (solved for each trial), and the
    shared ``lambda`` minimises the total misfit (Nelder-Mead from the
    largest peak of ``G_-1, G_0, G_1``, folded into ``(0, wp / 2)``). On the
    VHOP's 440 s multisine with output noise at SNR 12.5 this finds ``|mu|``
    0.847 against 0.848 (the free-response residual gives 0.93-0.97).
    None when no peak stands in the band or the fit finds no stable pole.
    """
    wp = 2 * np.pi / period
    harmonics = list(harmonics)
    top = (0.0, None)
    for k in (-1, 0, 1):
        if k not in harmonics:
            continue
        i = harmonics.index(k)
        sel = identified[i] & (omega > 0)
        if sel.any():
            j = int(np.argmax(np.abs(G[i, sel])))
            if abs(G[i, sel][j]) > top[0]:
                top = (abs(G[i, sel][j]), omega[sel][j])
    if top[1] is None:
        return None
    f0 = np.mod(top[1] / wp, 1.0)
    lam0 = np.array([-2 * np.pi * 0.1, min(f0, 1 - f0) * wp])
    half = 2 * np.pi * PEAK_WINDOW_HZ
    windows = []
    for i, k in enumerate(harmonics):
        if abs(k) > PEAK_HARMONICS:
            continue
        for m in range(-PEAK_HARMONICS - 2, PEAK_HARMONICS + 3):
            for sign in (1, -1):
                sel = identified[i] & (np.abs(omega - sign * lam0[1] - m * wp) <= half) & (omega > 0)
                if sel.sum() >= 20:
                    windows.append((i, sign, m, np.flatnonzero(sel)))
    if not windows:
        return None

    def misfit(x):
        if x[0] >= 0 or not 0 < x[1] < wp / 2:
            return np.inf
        total = 0.0
        for i, sign, m, idx in windows:
            w = omega[idx] - sign * x[1] - m * wp
            A = np.column_stack([1.0 / (1j * w - x[0]), np.ones(len(w)), w])
            c, *_ = np.linalg.lstsq(A, G[i, idx], rcond=None)
            r = G[i, idx] - A @ c
            total += float(np.vdot(r, r).real)
        return total

    res = scipy.optimize.minimize(misfit, lam0, method="Nelder-Mead",
                                  options={"xatol": 1e-4, "fatol": 0.0, "maxfev": 400})
    if not np.isfinite(res.fun):
        return None
    return complex(res.x[0], res.x[1])


def multiplier_from_peaks(records: Sequence[Record], n_harmonics: int, *, band_hz: float,
                          solver: Solver = "banded", solver_options: dict | None = None,
                          transient_multiplier=None, transient_harmonics: int = 5,
                          drift: bool | int = False):
    """The slow multiplier ``exp(lambda T)`` from the peaks of a pilot estimate (no prior,
    ``alpha`` by GCV, the records' own windows and no wide band: without the peak prior a
    wide band's coarse nodes cannot draw the peak) by :func:`pole_from_peaks`, or None.

    Steady windows need no free-response term. Transient ones take it on
    ``transient_multiplier`` (a first guess, e.g. from
    :func:`estimate_floquet_multiplier`): on the VHOP's 440 s multisine read
    as a transient record at SNR 12.5, |mu - true| 0.03-0.11 from the
    residual, 0.005 from the peaks of the pilot with that term; on its
    chirps, 0.024 and 0.04: a start for :func:`refine_multiplier`, not a result.

    None too where the input's lines are too sparse to draw the peak: fewer
    than ``PEAK_LINES`` within its half-width ``-Re lambda``. Between lines
    the pilot is the penalty's interpolation, not a measured peak (60 s VHOP
    multisine, a line every 0.17 Hz against 0.08 Hz: |mu - true| 0.12 from the
    peaks, 0.06 from the residual; 440 s, every 0.016 Hz: 0.0008 and 0.11).
    """
    prob = HTFProblem(list(records), n_harmonics, band_hz, solver=solver,
                      solver_options=solver_options, drift=drift)
    if transient_multiplier is not None:
        prob.use_columns(prob.dense_columns(
            floquet_poles([transient_multiplier], prob.period, transient_harmonics)))
    alpha = choose_alpha(prob, None)[0]
    theta, cr = prob.solve(alpha)
    G = prob.to_grid(prob.values(theta, cr))
    lam = pole_from_peaks(prob.omega, G, prob.active, prob.harmonics, prob.period)
    if lam is None:
        return None
    i0 = list(prob.harmonics).index(0)
    spacing = []
    for w in prob.windows:
        if not w.steady:
            continue  # a transient window's input is broadband
        P = np.abs(w.U[i0]) ** 2  # steady windows: 0 off the input's lines
        f = np.flatnonzero(P > LINE_FLOOR * P.max()) * prob.fs / w.L
        f = f[f <= band_hz]
        if len(f) >= 2:
            spacing.append(float(np.median(np.diff(f))))
    if spacing and max(spacing) * PEAK_LINES > -lam.real / (2 * np.pi):
        return None
    if not spacing and transient_multiplier is None:
        return None
    return complex(np.exp(lam * prob.period))


def refine_multiplier(prob: HTFProblem, mu: complex, transient_harmonics: int | None,
                      alpha: float = REFINE_ALPHA) -> complex:
    """The slow multiplier refined by variable projection on ``prob``'s structured fit.

    For a trial exponent ``lambda``, ``prob`` gets the residue columns
    (:meth:`~estimation.problem.HTFProblem.dense_columns`) and, with
    ``transient_harmonics``, the free-response term on it; the residues,
    the free response and ``Gt`` enter linearly, so the misfit
    (:meth:`~estimation.problem.HTFProblem.residual_power` at ``alpha``,
    one factorisation for every trial) is a function of ``lambda`` alone,
    minimised by Nelder-Mead from ``log(mu) / T`` (for a real ``mu``, over
    ``Re lambda`` alone). ``prob`` is left with the columns of the result.
    On the VHOP's 440 s multisine at SNR 12.5, |mu - true| 0.0006 (steady,
    from the peaks) and 0.005 (transient) become 0.0003; ``alpha`` 1e-4 /
    1e-2 / 1 Hz^4 give 0.0016 / 0.0005 / 0.0003.
    """
    T = prob.period

    def use(lam):
        m = np.exp(lam * T)
        prob.use_columns(prob.dense_columns(None if transient_harmonics is None
                                            else floquet_poles([m], T, transient_harmonics),
                                            floquet_poles([m], T, 0)))
        return m

    def cost(x):
        if x[0] >= 0:
            return np.inf
        use(complex(x[0], x[1]))
        try:
            return prob.residual_power(alpha)
        except np.linalg.LinAlgError:  # a trial whose residue columns make the fit singular
            return np.inf

    lam0 = np.log(complex(mu)) / T
    if complex(mu).imag == 0:
        lo, hi = lam0.real - 10 * REFINE_STEP, min(lam0.real + 10 * REFINE_STEP, -1e-6)
        res = scipy.optimize.minimize_scalar(lambda a: cost([a, lam0.imag]), method="bounded",
                                             bounds=(lo, hi), options={"xatol": REFINE_XATOL})
        lam = complex(res.x, lam0.imag)
    else:
        x0 = np.array([lam0.real, lam0.imag])
        res = scipy.optimize.minimize(
            cost, x0, method="Nelder-Mead",
            options={"xatol": REFINE_XATOL, "fatol": 0.0, "maxfev": REFINE_EVALUATIONS,
                     "initial_simplex": [x0, x0 + [REFINE_STEP, 0], x0 + [0, REFINE_STEP]]})
        lam = complex(res.x[0], res.x[1])
    m = use(lam)
    return complex(m.real, 0.0) if complex(mu).imag == 0 else complex(m)


def estimate_floquet_multiplier(record: Record | Sequence[Record], n_harmonics: int, *,
                                band_hz: float, alpha: float = AUTO_MU_ALPHA,
                                transient_harmonics: int = 5, windows=None,
                                solver: Solver = "banded",
                                solver_options: dict | None = None, **bands) -> complex:
    """The slow Floquet multiplier, from the records' own free response.

    Without a free-response term, the residual spectrum of the estimate peaks
    at the slow mode's frequencies ``Im(lambda) + m wp`` with half-power
    half-width ``-Re(lambda)`` (a Lorentzian): that gives a first guess,
    refined by minimising the in-sample residual with the term (Nelder-Mead
    over ``log|mu|`` and ``arg mu``; the factorisation is shared).
    ``bands``: ``wide_band_hz``, ``wide_output_hz``, ``grid_step`` and ``drift`` of
    :class:`~estimation.problem.HTFProblem`.
    """
    records = [record] if isinstance(record, Record) else list(record)
    prob = HTFProblem(records, n_harmonics, band_hz, windows, solver=solver,
                      solver_options=solver_options, **bands)
    T = prob.period
    theta, cr = prob.solve(alpha)
    R = np.abs(prob.Ys - prob.fitted(theta, cr)) ** 2
    w0 = prob.windows[0]
    R = R[:len(w0.Y)]
    df = prob.fs / w0.L
    f = df * np.arange(len(R))
    n_s = max(1, int(round(0.02 / df)))
    Rs = moving_average(R, n_s)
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
        prob.use_columns(prob.dense_columns(floquet_poles([mu], T, transient_harmonics)))
        return prob.residual_power(alpha)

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
