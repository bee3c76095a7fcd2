"""The curvature penalty's weight: alpha by generalised cross-validation, relative smoothness."""
from __future__ import annotations

from typing import Literal, get_args

import numpy as np

from .problem import HTFProblem
from .solvers import Solver

Smoothness = Literal["relative", "uniform"]
SMOOTHNESS = get_args(Smoothness)


def noise_probes(prob: HTFProblem, n: int, seed: int):
    """``n`` complex unit-variance noise vectors on the window bins."""
    rng = np.random.default_rng(seed)
    return (rng.standard_normal((prob.n_rows, n)) + 1j * rng.standard_normal((prob.n_rows, n))) / np.sqrt(2)


def gcv_score(prob: HTFProblem, alpha: float, probes, solver: Solver = "scipy"):
    """``(score, tr H)`` of ``alpha`` over the fitted rows, ``tr H`` by Hutchinson.

    Generalised cross-validation ``n |r|^2 / (n - tr H)^2`` over the fitted
    rows and, for steady-state windows, the unexcited lines that measure the
    noise (without them every line of a multisine is fitted exactly and GCV
    cannot tell noise from signal).
    """
    theta, cr = prob.solve(alpha, None, solver)
    fit = prob.fit_rows | prob.noise_rows
    r = (prob.Ys - prob.fitted(theta, cr))[fit]
    th, ch = prob.solve(alpha, prob.rhs(probes * fit[:, None]), solver)
    Hz = prob.fitted(th, ch)[fit]
    tr = float(np.mean(np.sum(np.conj(probes[fit]) * Hz, axis=0).real))
    n = int(fit.sum())
    return float(n * np.vdot(r, r).real / (n - tr) ** 2), tr


def choose_alpha(prob: HTFProblem, alphas, *, n_probes: int = 4, seed: int = 0,
                 solver: Solver = "scipy", extend: bool = False):
    """The ``alpha`` of least generalised cross-validation score.

    ``alphas``: a list of candidates, all scored; or None for a search over
    1e-9..1e-1 (every second decade, then around the best at one and half a
    decade). Returns ``(alpha, scored alphas, their scores)`` in the order tried.
    With ``extend``, a best candidate at either end of ``alphas`` is
    followed outwards by half decades (at most four steps).
    """
    probes = noise_probes(prob, n_probes, seed)
    tried = {}

    def score(a):
        if a not in tried:
            tried[a] = gcv_score(prob, a, probes, solver)[0]
        return tried[a]

    if alphas is not None:
        alphas = sorted(float(a) for a in alphas)
        for a in alphas:
            score(a)
        for _ in range(4 if extend else 0):
            best = min(tried, key=tried.get)
            if best == min(tried):
                score(best / 10 ** 0.5)
            elif best == max(tried):
                score(best * 10 ** 0.5)
            else:
                break
    else:
        for e in range(-9, 0, 2):
            score(10.0 ** e)
        best = min(tried, key=tried.get)
        for a in (best / 10, best * 10):
            score(float(a))
    best = min(tried, key=tried.get)
    return best, list(tried), list(tried.values())


def relative_weight(prob: HTFProblem, theta, floor: float = 1e-3) -> np.ndarray:
    """Curvature weight ``1 / |Gt_k|^2`` from a pilot ``theta``, smoothed over 1 Hz.

    Penalising relative curvature smooths a harmonic more where it is small
    (low frequencies, high harmonics), where noise would dominate it; the
    weight is capped at ``1 / floor^2`` of the largest harmonic and scaled to
    a median of 1 over the unknowns.
    """
    G = np.zeros(prob.active.shape, complex)
    G[prob.active] = prob.unknowns(theta)[prob.index[prob.active]]
    n_s = max(1, int(round(1.0 / prob.df_hz)))
    k = np.ones(n_s) / n_s
    mag = np.array([np.convolve(np.abs(g) ** 2, k, mode="same") for g in G])
    mag = np.maximum(mag, floor ** 2 * mag.max())
    w = 1.0 / mag
    return w / np.median(w[prob.active])


def regularised_solve(prob: HTFProblem, alpha, alphas, smoothness, seed, solver):
    """``(alpha, theta, c, cv_alphas, cv_scores)``: alpha chosen if "auto", and with
    relative smoothness a second pass with the penalty weighted by the first estimate."""
    cv_alphas, cv_scores = [], []
    auto = alpha == "auto"
    if auto:
        alpha, cv_alphas, cv_scores = choose_alpha(prob, alphas, seed=seed, solver=solver)
    alpha = float(alpha)
    theta, cr = prob.solve(alpha, None, solver)
    if smoothness == "relative":
        prob.set_penalty_weight(relative_weight(prob, theta))
        if auto:
            alpha, a2, s2 = choose_alpha(prob, [alpha * 10 ** e for e in (0, 0.5, 1, 1.5)],
                                         seed=seed, solver=solver, extend=True)
            cv_alphas, cv_scores = cv_alphas + a2, cv_scores + s2
        theta, cr = prob.solve(alpha, None, solver)
    return alpha, theta, cr, cv_alphas, cv_scores
