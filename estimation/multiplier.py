"""The slow Floquet multiplier estimated from a record's own free response."""
from __future__ import annotations

from typing import Sequence

import numpy as np
import scipy.optimize

from .floquet import floquet_poles
from .problem import HTFProblem
from .record import Record
from .smoothing import moving_average
from .solvers import Solver

MU_HARMONICS = 11  # harmonics of the estimate that finds the slow multiplier
MU_HARMONICS_WIDE = 41  # the same with a wide band (its lines reach low outputs through |k| <= 20)
AUTO_MU_ALPHA = 1e-7  # alpha (Hz^4) used to estimate the multiplier when alpha is "auto"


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
    ``bands``: ``wide_band_hz``, ``wide_output_hz`` and ``grid_step`` of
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
        prob.set_poles(floquet_poles([mu], T, transient_harmonics))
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
