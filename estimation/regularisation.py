"""The curvature penalty's weight: alpha by generalised cross-validation, relative smoothness."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np

from .problem import HTFProblem
from .smoothing import moving_average

Smoothness = Literal["relative", "uniform"]
SMOOTHNESS = get_args(Smoothness)


def noise_probes(prob: HTFProblem, n: int, seed: int):
    """``n`` complex unit-variance noise vectors on the window bins."""
    rng = np.random.default_rng(seed)
    return (rng.standard_normal((prob.n_rows, n)) + 1j * rng.standard_normal((prob.n_rows, n))) / np.sqrt(2)


def hat_applied(prob: HTFProblem, alpha: float, probes, rows):
    """``(H z, tr H)``: the hat matrix of ``alpha`` on ``rows`` (a mask) applied to
    ``z = probes`` on those rows, and Hutchinson's estimate ``mean z^H H z`` of its trace."""
    z = probes * rows[:, None]
    th, ch = prob.solve(alpha, prob.rhs(z), overwrite_rhs=True)
    Hz = prob.fitted(th, ch) * rows[:, None]
    return Hz, hutchinson_trace(z, Hz)


def hutchinson_trace(z, Hz) -> float:
    """``mean z^H H z`` over the probe columns of ``z`` and ``Hz = H z``."""
    return float(np.mean(np.sum(np.conj(z) * Hz, axis=0).real))


def gcv_score(prob: HTFProblem, alpha: float, probes):
    """``(score, tr H)`` of ``alpha`` over the fitted rows, ``tr H`` by Hutchinson.

    Generalised cross-validation ``n |r|^2 / (n - tr H)^2`` over the fitted
    rows and, for steady-state windows, the unexcited lines that measure the
    noise (without them every line of a multisine is fitted exactly and GCV
    cannot tell noise from signal). The data and the probes are solved together.
    """
    fit = prob.fit_rows | prob.noise_rows
    prob.prepare(alpha)  # before the right-hand sides: the factor's peak is without them
    z = probes * fit[:, None]
    th, ch = prob.solve(alpha, prob.rhs(np.column_stack([prob.Ys, z])), overwrite_rhs=True)
    f = prob.fitted(th, ch)
    r = (prob.Ys - f[:, 0])[fit]
    tr = hutchinson_trace(z, f[:, 1:] * fit[:, None])
    n = int(fit.sum())
    return float(n * np.vdot(r, r).real / (n - tr) ** 2), tr


SEARCH_DECADES = (-9, -1)  # the first pass's grid: every second decade
SEARCH_STEPS = 3  # steps a walk takes at most past its start (the old grids' reach)
PLATEAU = 1e-4  # a step that lowers the score by less than this (relative) ends the walk


def choose_alpha(prob: HTFProblem, alphas, *, n_probes: int = 4, seed: int = 0,
                 extend: bool = False, start: float | None = None):
    """The ``alpha`` of least generalised cross-validation score.

    ``alphas``: a list of candidates, all scored (with ``extend``, a best candidate at
    either end is followed outwards by half decades, at most four steps); or None for a
    search in log alpha (:func:`walk_and_refine`): from ``start`` in decade steps where
    one is given (the second pass, whose scale the first sets), else over 1e-9..1e-1 in
    steps of two decades from 1e-5. Each score is a factor and a solve (0.3-0.8 s on a 440 s
    record, 3-4 s on the 80 Hz design's). Returns ``(alpha, scored alphas, their scores)``
    in the order tried; an alpha whose solve fails (``LinAlgError``) scores inf, and where
    every one fails the first failure is raised.
    """
    if start is not None and not (np.isfinite(start) and start > 0):
        raise ValueError(f"start={start} must be a finite alpha > 0 (Hz^4)")
    probes = noise_probes(prob, n_probes, seed)
    tried, failed = {}, {}

    def score(a):
        a = float(a)
        if a not in tried:
            try:
                tried[a] = gcv_score(prob, a, probes)[0]
            except np.linalg.LinAlgError as e:
                # no solution to working precision at this alpha (a penalty 1e8 times the
                # data's, under a relative weight, leaves the Schur complement indefinite
                # by rounding): no candidate, scored inf; the search goes on without it
                tried[a], failed[a] = np.inf, e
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
    elif start is None:
        lo, hi = SEARCH_DECADES
        walk_and_refine(lambda e: score(10.0 ** e), (lo + hi) / 2, 2.0, bounds=(lo, hi))
    else:
        walk_and_refine(lambda e: score(10.0 ** e), np.log10(start), 1.0)
    best = min(tried, key=tried.get)
    if best in failed:
        raise failed[best]  # not one candidate could be solved: the first's reason
    return best, list(tried), list(tried.values())


def walk_and_refine(f, x0: float, step: float, bounds=None):
    """Minimise ``f`` (a GCV score of log10 alpha) by a downhill walk and one parabola.

    Scores ``x0`` and ``x0 + step``, walks downhill by ``step`` (at most ``SEARCH_STEPS``
    past the start, within ``bounds``) until the score rises or falls by less than
    ``PLATEAU`` of itself (a plateau, where GCV cannot choose: 120 s chirps at SNR 12.5
    scored within 1e-4 from alpha 30 to 3e4, and an open walk went to 1e4), then scores
    the vertex of the parabola through the best point and its two neighbours in ``log f``
    (it lies within half a step of the best), unless it is within a quarter step of it: GCV is
    unimodal in log alpha on these problems and flat at its minimum under noise (0.1 %
    over a decade on the README's 440 s records), sharper noise-free (7-33 % over a half
    decade). A best point at an end of ``bounds`` is refined by its neighbours half a
    step either side instead. Returns the best ``x`` scored.
    """
    lo, hi = (-np.inf, np.inf) if bounds is None else bounds
    seen = {}

    def at(x):
        x = round(float(x), 9)  # one score for each point, however it was reached
        if x not in seen:
            seen[x] = f(x)
        return seen[x]

    direction = step if at(x0 + step) < at(x0) else -step
    x = x0
    for _ in range(SEARCH_STEPS):
        nxt = x + direction
        if not lo <= nxt <= hi or at(nxt) >= at(x) * (1 - PLATEAU):
            break
        x = nxt
    best = min(seen, key=seen.get)
    left, right = round(best - step, 9), round(best + step, 9)
    if left in seen or lo <= left:
        at(left)
    if right in seen or right <= hi:
        at(right)
    if left in seen and right in seen:
        # only a bracketed minimum has its vertex within half a step; where the walk's steps
        # ran out still going down (a noise-free record fits better as alpha falls), the
        # neighbour found beyond it stands
        if seen[best] <= min(seen[left], seen[right]):
            fm, fl, fr = (np.log(seen[k]) if 0 < seen[k] < np.inf else np.inf
                          for k in (best, left, right))
            curve = fl - 2 * fm + fr
            if np.isfinite(curve) and curve > 0:
                vertex = best - step / 2 * (fr - fl) / curve
                if abs(vertex - best) > step / 4:
                    at(vertex)
    else:  # at an end of the bounds: half a step either side
        for x in (best - step / 2, best + step / 2):
            at(x)
    return min(seen, key=seen.get)


def relative_weight(prob: HTFProblem, theta, floor: float = 1e-3) -> np.ndarray:
    """Curvature weight ``1 / |Gt_k|^2`` from a pilot ``theta``, smoothed over 1 Hz.

    Penalising relative curvature smooths a harmonic more where it is small
    (low frequencies, high harmonics), where noise would dominate it; the
    weight is capped at ``1 / floor^2`` of the largest harmonic and scaled to
    a median of 1 over the unknowns.
    """
    Gt = prob.unknowns(theta)
    n_s = max(1, int(round(1.0 / prob.node_df_hz)))
    # a harmonic at a time, in place: one grid-sized array (36 MB at n_h 81 on a 423 s
    # record), made beside the factor of the last alpha tried
    w = np.zeros(prob.node_active.shape)
    for i, on in enumerate(prob.node_active):
        w[i, on] = np.abs(Gt[prob.index[i, on]]) ** 2
        w[i] = moving_average(w[i], n_s)
    np.maximum(w, floor ** 2 * w.max(), out=w)
    np.divide(1.0, w, out=w)
    w /= np.median(w[prob.node_active])
    return w


@dataclass
class Regularised:
    """A regularised estimate: its ``alpha`` (Hz^4), the reduced unknowns ``theta`` and
    free-response coefficients ``cr``, and the GCV scores ``cv_scores`` of the candidates
    ``cv_alphas`` tried (empty for a given alpha)."""

    alpha: float
    theta: np.ndarray
    cr: np.ndarray
    cv_alphas: list
    cv_scores: list


def regularised_solve(prob: HTFProblem, alpha, alphas, smoothness, seed) -> Regularised:
    """The estimate with ``alpha`` (chosen by GCV if "auto"); with relative smoothness a
    second pass with the penalty weighted by the first estimate."""
    cv_alphas, cv_scores = [], []
    auto = alpha == "auto"
    if auto:
        alpha, cv_alphas, cv_scores = choose_alpha(prob, alphas, seed=seed)
    alpha = float(alpha)
    theta, cr = prob.solve(alpha)
    if smoothness == "relative":
        prob.set_penalty_weight(relative_weight(prob, theta))
        if auto:
            # the weight's median is 1 but its scale is the pilot's: the second pass's
            # alpha lay 0.5-2.5 decades above the first's on the README's records
            alpha, a2, s2 = choose_alpha(prob, None, seed=seed, start=alpha * 10 ** 0.5)
            cv_alphas, cv_scores = cv_alphas + a2, cv_scores + s2
        theta, cr = prob.solve(alpha)
    return Regularised(alpha, theta, cr, cv_alphas, [float(s) for s in cv_scores])
