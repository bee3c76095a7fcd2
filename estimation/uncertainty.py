"""The noise level of the data and the standard deviation it gives the estimate."""
from __future__ import annotations

import numpy as np

from .problem import HTFProblem
from .record import RecordError
from .regularisation import noise_probes
from .solvers import Solver


def line_noise(prob: HTFProblem) -> np.ndarray:
    """Noise variance per row of steady-state windows, from their unexcited lines.

    The mean ``|Y|^2`` of the noise rows (unexcited odd lines of an odd
    design: noise and odd-order distortion) within ``NOISE_SMOOTH_HZ``.
    """
    y2 = np.where(prob.noise_rows, np.abs(prob.Ys) ** 2, 0.0)
    num = prob.smooth_rows(y2)
    den = prob.smooth_rows(prob.noise_rows.astype(float))
    if not prob.noise_rows.any():
        raise RecordError("the steady-state windows have no unexcited lines to measure the noise on")
    overall = float(np.mean(np.abs(prob.Ys[prob.noise_rows]) ** 2))
    s2 = np.where(den > 1e-9, num / np.maximum(den, 1e-9), overall)
    return np.maximum(s2, 1e-30 * max(overall, 1e-300))


def uncertainty(prob: HTFProblem, alpha: float, theta, cr, *, n_probes: int = 32, seed: int = 0,
                solver: Solver = "scipy"):
    """``(G_std, noise variance per row, tr H, bias_over_std)`` of the estimate ``theta``.

    See the module docstring: the noise level comes from the residual, the
    spread from random bin noise of that level pushed through the solver.
    """
    fit = prob.fit_rows
    probes = noise_probes(prob, max(8, n_probes // 4), seed + 1) * fit[:, None]
    th, ch = prob.solve(alpha, prob.rhs(probes), solver)
    Hz = prob.fitted(th, ch) * fit[:, None]
    tr = float(np.mean(np.sum(np.conj(probes) * Hz, axis=0).real))
    leave = np.mean(np.abs(probes - Hz) ** 2, axis=1)  # diag (I - H)(I - H)^H
    r = (prob.Ys - prob.fitted(theta, cr)) * fit
    s2 = prob.smooth_rows(np.abs(r) ** 2) / np.maximum(prob.smooth_rows(leave), 1e-12)
    if prob.steady_rows.any():
        s2 = np.where(prob.steady_rows, line_noise(prob), s2)
    s2 = np.where(fit & np.isfinite(s2), s2, 0.0)
    z = noise_probes(prob, n_probes, seed + 2) * np.sqrt(s2)[:, None]
    th, _ = prob.solve(alpha, prob.rhs(z), solver)
    g = prob.unknowns(th)
    var = np.mean(np.abs(g) ** 2, axis=1)
    G_std = np.sqrt(grid_variance(prob, var))
    # plug-in size of the penalty's bias: alpha K^-1 D^T D theta
    bias = prob.unknowns(alpha * prob.factor(alpha, solver)(prob.penalty @ theta))
    ok = var > 0
    bias_over_std = float(np.median(np.abs(bias[ok]) / np.sqrt(var[ok]))) if ok.any() else float("nan")
    return G_std, s2[fit] / prob.norm, tr, bias_over_std


def grid_variance(prob, var):
    """Variance of ``G = Gt / d`` on the grid from the variance of ``Gt``."""
    V = np.zeros(prob.active.shape)
    V[prob.active] = var[prob.index[prob.active]]
    return V / np.abs(prob.prior[None, :]) ** 2
