"""Continuation of a periodic orbit over a one-parameter family of hybrid models.

Past a period-doubling the continuation switches to the doubled branch
(``periods`` doubled). Each value's orbit is solved from a predictor along the branch (the secant
through the last two solutions: states, and event times scaled to the
period) and falls back to the last solution, then to a fresh start from a
drop. Bifurcations are read off the Floquet multipliers between consecutive
points and located by bisection on the parameter:

- ``"period-doubling"``: a real multiplier crosses -1;
- ``"fold"``: a real multiplier crosses +1;
- ``"neimark-sacker"``: a complex pair crosses ``|mu| = 1``;
- ``"loss-of-hopping"``: the orbit's events disappear (no flight phase).
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from .hybrid import HybridModel
from .limit_cycle import LimitCycle, LimitCycleError, find_limit_cycle
from .stability import Stability, stability

REAL_TOL = 1e-6  # |Im mu| below this counts as a real multiplier


def _test_functions(mu) -> dict:
    """Signed distances of the multipliers from each bifurcation (negative: inside)."""
    mu = np.asarray(mu, complex)
    mu = mu[np.abs(mu) > 1e-9]
    real = mu[np.abs(mu.imag) < REAL_TOL].real
    pair = mu[mu.imag > REAL_TOL]
    return {"period-doubling": float(np.max(-1 - real)) if real.size else -np.inf,
            "fold": float(np.max(real - 1)) if real.size else -np.inf,
            "neimark-sacker": float(np.max(np.abs(pair) - 1)) if pair.size else -np.inf}


def _predict(prev: list, model: HybridModel, value: float) -> LimitCycle | None:
    """A guess for ``value``: the secant through the last two orbits (same modes), or the last."""
    if not prev:
        return None
    (v1, lc1) = prev[-1]
    if len(prev) >= 2 and prev[-2][1].modes == lc1.modes and prev[-2][0] != v1:
        v0, lc0 = prev[-2]
        s = (value - v1) / (v1 - v0)
        states = lc1.segment_states + s * (lc1.segment_states - lc0.segment_states)
        ph1 = np.array([t for _, t in lc1.events]) / lc1.period
        ph0 = np.array([t for _, t in lc0.events]) / lc0.period
        phases = ph1 + s * (ph1 - ph0)
    else:
        states = lc1.segment_states
        phases = np.array([t for _, t in lc1.events]) / lc1.period
    T = lc1.periods * model.period
    return LimitCycle(model, states[0], lc1.modes, [(k, p * T) for (k, _), p in zip(lc1.events, phases)],
                      states, lc1.residual, lc1.pre_event_states, lc1.periods)


def _solve(family, value, prev, periods):
    model = family(value)
    guesses = [_predict(prev, model, value)] + ([_predict(prev[-1:], model, value)]
                                                if len(prev) >= 2 else [])
    for guess in guesses:
        if guess is None:
            continue
        try:
            return find_limit_cycle(model, guess=guess)
        except (LimitCycleError, ValueError):
            pass
    try:
        return find_limit_cycle(model, periods=periods)
    except (LimitCycleError, ValueError):
        return None


def continue_orbit(family: Callable[[float], HybridModel], values, *, guess: LimitCycle | None = None,
                   periods: int = 1, scale: float | None = None,
                   report: Callable[[LimitCycle, Stability], dict] | None = None,
                   switch_branches: bool = True) -> dict:
    """Follow the orbit of ``family(value)`` over ``values`` and locate its bifurcations.

    Parameters
    ----------
    family : callable
        ``value -> HybridModel``.
    values : sequence of float
        The parameter values, in the order of continuation.
    guess : LimitCycle, optional
        The orbit at ``values[0]`` to start from (default: from a drop).
    periods : int
        Clock periods of the orbit followed.
    scale : float, optional
        Bisection stops at ``1e-3 scale`` (default: the range of ``values``).
    report : callable, optional
        ``(LimitCycle, Stability) -> dict`` of further keys for each hopping row.
    switch_branches : bool
        Past a period-doubling, go on along the doubled branch (``periods``
        doubled), seeded from the orbit pushed along the critical eigenvector;
        with False, stay on the (now unstable) branch.

    Returns
    -------
    dict
        ``{"rows": [...], "bifurcations": [...]}``. A row: ``value``,
        ``hopping``, ``periods``, ``orbit``, ``residual``, ``floquet_multipliers``
        (``[re, im]``), ``spectral_radius``, ``stable``. A bifurcation:
        ``kind``, ``value``, ``multiplier`` (``[re, im]``), ``periods``.
    """
    values = [float(v) for v in values]
    if not values:
        raise ValueError("values must hold at least one parameter value")
    scale = float(np.ptp(values)) if scale is None else float(scale)
    rows, found, prev = [], [], []
    if guess is not None:
        prev = [(values[0], guess)]
    last = None  # (value, lc, test functions)
    pending = False  # a period-doubling passed, the doubled branch not reached yet
    for v in values:
        lc = _solve(family, v, prev, periods)
        if lc is None or lc.orbit != "hopping":
            row = {"value": v, "periods": periods, "hopping": False,
                   "orbit": "not found" if lc is None else lc.orbit,
                   "residual": float("nan") if lc is None else lc.residual}
            if last is not None:
                found.append({"kind": "loss-of-hopping", "value": v, "multiplier": [float("nan")] * 2,
                              "periods": periods})
            rows.append(row)
            prev, last = [], None
            continue
        st = stability(lc)
        tf = _test_functions(st.multipliers)
        if last is not None:
            for kind, g in tf.items():
                g0 = last[2][kind]
                # -inf (no multiplier of that kind) counts as inside
                if (g0 < 0) != (g < 0):
                    found.append(_bisect(family, kind, last[0], last[1], g0, v, st.multipliers,
                                         scale, periods))
            if last[2]["period-doubling"] < 0 <= tf["period-doubling"]:
                pending = switch_branches
        # just past the bifurcation the doubled orbit hardly differs from the branch and a
        # simulation creeps towards it (a multiplier near 1): try again at each next value
        if pending and tf["period-doubling"] >= 0:
            doubled = _doubled_orbit(lc, st)
            if doubled is not None:
                lc, periods, prev, pending = doubled, doubled.periods, [], False
                st = stability(lc)
                tf = _test_functions(st.multipliers)
        row = {"value": v, "periods": periods, "hopping": True, "orbit": lc.orbit,
               "residual": lc.residual,
               "floquet_multipliers": [[float(m.real), float(m.imag)] for m in st.multipliers],
               "spectral_radius": st.spectral_radius, "stable": bool(st.stable)}
        if report is not None:
            row.update(report(lc, st))
        rows.append(row)
        prev = (prev + [(v, lc)])[-2:]
        last = (v, lc, tf)
    return {"rows": rows, "bifurcations": found}


def _doubled_orbit(lc: LimitCycle, st: Stability) -> LimitCycle | None:
    """The orbit of twice the period born at a period-doubling of ``lc``, or None.

    The simulation that guesses it starts from the orbit pushed by 1 mm along
    the eigenvector of the multiplier nearest -1; the solve must give two
    different apexes (not ``lc`` traversed twice).
    """
    w, V = np.linalg.eig(st.monodromy)
    v = np.real(V[:, np.argmin(np.abs(w + 1))])
    x0 = lc.state0 + 1e-3 * v / np.linalg.norm(v)
    try:
        lc2 = find_limit_cycle(lc.model, x0, lc.modes[0], periods=2 * lc.periods)
    except (LimitCycleError, ValueError):
        return None
    h = lc2.apex_heights(fs=2e4)
    return lc2 if lc2.orbit == "hopping" and max(h) - min(h) > 1e-6 else None


def _bisect(family, kind, va, lca, ga, vb, mu_b, scale, periods) -> dict:
    """Locate the sign change of test function ``kind`` between ``va`` (orbit ``lca``, test
    value ``ga``) and ``vb`` (multipliers ``mu_b``)."""
    while abs(vb - va) > 1e-3 * scale:
        vm = 0.5 * (va + vb)
        lc = _solve(family, vm, [(va, lca)], periods)
        if lc is None:
            break
        mu = stability(lc).multipliers
        gm = _test_functions(mu)[kind]
        if (gm < 0) == (ga < 0):
            va, lca, ga = vm, lc, gm
        else:
            vb, mu_b = vm, mu
    crit = {"period-doubling": -1.0, "fold": 1.0}.get(kind)
    if crit is None:
        m = mu_b[np.argmin(np.abs(np.abs(mu_b) - 1))]
    else:
        m = mu_b[np.argmin(np.abs(mu_b - crit))]
    return {"kind": kind, "value": 0.5 * (va + vb), "multiplier": [float(m.real), float(abs(m.imag))],
            "periods": periods}
