"""Bifurcation curves in two parameters: a bifurcation located in one, continued in the other.

For each value of the second parameter ``b`` the first, ``a``, is solved so
that the orbit of ``family(a, b)`` sits on the bifurcation:

- ``"period-doubling"``: a Floquet multiplier is -1, the root of
  ``g(a) = det(I + M)`` (``M`` the monodromy with saltation matrices; a
  complex pair gives ``|1 + mu|^2 > 0``, so ``g`` changes sign only where a
  real multiplier crosses -1) by the secant method, each ``g`` from the
  orbit solved to the shooting tolerance at that ``a``, warm-started from
  the last;
- ``"fold"``: the orbit stops existing (a real multiplier reaches +1 as
  the square root of the distance): bisection on whether the orbit of the
  branch is found, to ``1e-9`` of ``|a|``.

The curve is followed from the start outwards in both directions over
``values``, each point predicted from the last two (secant in ``b``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .continuation import REAL_TOL
from .grazing import same_cycle
from .hybrid import HybridModel
from .limit_cycle import NO_ORBIT, LimitCycle, LimitCycleError, find_limit_cycle
from .stability import stability

CURVE_KINDS = ("period-doubling", "fold")


@dataclass
class CurvePoint:
    """One point of a bifurcation curve: ``value2`` (the second parameter), ``value`` (the
    first, solved), the critical ``multiplier``, the orbit's shooting ``residual`` and its
    ``periods``; ``test`` is the test function there (``det(I + M)`` for a period-doubling,
    ``mu - 1`` for a fold)."""

    value2: float
    value: float
    multiplier: complex
    residual: float
    periods: int
    test: float

    def to_dict(self) -> dict:
        return {"value2": self.value2, "value": self.value,
                "multiplier": [float(self.multiplier.real), float(self.multiplier.imag)],
                "residual": self.residual, "periods": self.periods, "test": self.test}


@dataclass
class BifurcationCurve:
    """A bifurcation ``kind`` followed over the second parameter: ``points`` in order of
    ``value2``; ``failed`` lists the values where no point was found."""

    kind: str
    points: list = field(default_factory=list)
    failed: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"kind": self.kind, "points": [p.to_dict() for p in self.points],
                "failed": list(self.failed)}


def _orbit(family, a, b, guess: LimitCycle | None, periods: int) -> LimitCycle | None:
    model = family(a, b)
    if not isinstance(model, HybridModel):
        raise TypeError(f"family({a!r}, {b!r}) returned {type(model).__name__}; it must return "
                        "a HybridModel")
    if guess is not None and guess.model.period != model.period:
        # another clock period: the same orbit, its event times scaled with the period
        r = model.period / guess.model.period
        guess = LimitCycle(model, guess.state0, guess.modes, [(k, t * r) for k, t in guess.events],
                           guess.segment_states, guess.residual, None, guess.periods)
    try:
        lc = (find_limit_cycle(model, guess=guess) if guess is not None
              else find_limit_cycle(model, periods=periods))
    except NO_ORBIT:
        return None
    if guess is not None and not same_cycle(lc, guess):
        return None
    return lc if lc.events else None


def _pd_test(lc: LimitCycle):
    """``(det(I + M), mu)``: the test function, real and zero exactly where a multiplier is
    -1 (a complex pair contributes ``|1 + mu|^2 > 0``), and the multiplier nearest -1."""
    mu = stability(lc).nontrivial_multipliers
    return float(np.prod(1.0 + mu).real), complex(mu[np.argmin(np.abs(mu + 1))])


def _period_doubling(family, a0, b, guess, periods, da):
    """The PD point at ``b`` by the secant method on ``mu_min(a) + 1`` from ``a0``."""
    pts = []
    for a in (a0, a0 + da):
        lc = _orbit(family, a, b, guess, periods)
        if lc is None:
            return None
        t = _pd_test(lc)
        pts.append((a, t[0], lc, t[1]))
        guess = lc
    for _ in range(30):
        (a_p, g_p, _, _), (a_c, g_c, lc, mu) = pts[-2], pts[-1]
        if abs(g_c) < 1e-10 or abs(a_c - a_p) < 1e-12 * max(1.0, abs(a_c)):
            return a_c, lc, mu, g_c, lc
        if g_c == g_p:
            return None
        a_n = a_c - g_c * (a_c - a_p) / (g_c - g_p)
        lc_n = _orbit(family, a_n, b, lc, periods)
        if lc_n is None:
            return None
        t = _pd_test(lc_n)
        pts.append((a_n, t[0], lc_n, t[1]))
    return None


def _fold(family, a0, b, guess, periods, da):
    """The fold at ``b``: bisection between an ``a`` with the orbit and one without."""
    lc0 = None
    for k in range(10):  # a prediction past the fold: back away from it until the orbit is
        a0_k = a0 - (2 ** k - 1) * da
        lc0 = _orbit(family, a0_k, b, guess, periods)
        if lc0 is not None:
            a0 = a0_k
            break
    if lc0 is None:
        return None
    a_in, lc_in, step = a0, lc0, da
    for _ in range(40):  # walk towards the fold (the side where the multiplier nears +1)
        a_try = a_in + step
        lc = _orbit(family, a_try, b, lc_in, periods)
        if lc is None:
            a_out = a_try
            break
        a_in, lc_in = a_try, lc
    else:
        return None
    while abs(a_out - a_in) > 1e-9 * abs(a_in):
        a_m = 0.5 * (a_in + a_out)
        lc = _orbit(family, a_m, b, lc_in, periods)
        if lc is None:
            a_out = a_m
        else:
            a_in, lc_in = a_m, lc
    mu = stability(lc_in).nontrivial_multipliers
    real = mu[(np.abs(mu.imag) < REAL_TOL) & (np.abs(mu) > 1e-9)].real
    m = complex(real[np.argmin(np.abs(real - 1))]) if real.size else complex(np.nan)
    # the next value of b starts from the orbit well inside: at the fold the branch beyond
    # is as near, and Newton could take it
    return 0.5 * (a_in + a_out), lc_in, m, float(m.real - 1), lc0


def continue_bifurcation(family: Callable[[float, float], HybridModel], kind: str, start,
                         values, *, periods: int = 1, direction: float | None = None
                         ) -> BifurcationCurve:
    """Follow bifurcation ``kind`` of ``family(a, b)`` over ``b`` in ``values``.

    Parameters
    ----------
    family : callable
        ``(a, b) -> HybridModel``.
    kind : {"period-doubling", "fold"}
    start : (float, float)
        ``(a, b)`` near the bifurcation (e.g. where a sweep in ``a`` located it);
        it is located there first, then followed.
    values : sequence of float
        The values of ``b``; the curve is followed from ``start``'s ``b``
        outwards, up and down.
    periods : int
        Clock periods of the orbit that bifurcates.
    direction : float, optional
        For a fold: the sign of the step in ``a`` towards it from ``start``
        (default: towards smaller ``a``, as the VHOP's fold down in pumping).

    Returns
    -------
    BifurcationCurve
        Its ``points`` (:class:`CurvePoint`) in order of ``b``; ``failed``
        the values of ``b`` where none was found (the curve is not followed
        beyond a failure in that direction).
    """
    if kind not in CURVE_KINDS:
        raise ValueError(f"kind={kind!r} must be one of {CURVE_KINDS}")
    a0, b0 = (float(v) for v in start)
    values = sorted(round(float(v), 12) for v in values)
    if not values:
        raise ValueError("values must hold at least one value of the second parameter")
    scale = abs(a0) if a0 else 1.0
    locate = _period_doubling if kind == "period-doubling" else _fold
    step = 1e-3 * scale if kind == "period-doubling" else (
        (np.sign(direction) if direction is not None else -1.0) * 1e-2 * scale)
    first = locate(family, a0, b0, None, periods, step)
    if first is None:
        raise LimitCycleError(f"no {kind} found near a={a0:g} at b={b0:g}")
    points, failed = {}, []
    for side in ([v for v in values if v >= b0], [v for v in values if v < b0][::-1]):
        track = [(b0, first[0], first[4])]
        for b in side:
            if b == b0:
                points[b] = CurvePoint(b, first[0], first[2], first[1].residual, periods, first[3])
                continue
            if len(track) >= 2:
                (b1, a1, _), (b2, a2, _) = track[-2], track[-1]
                a_pred = a2 + (a2 - a1) * (b - b2) / (b2 - b1)
            else:
                a_pred = track[-1][1]
            if kind == "fold":  # start inside the branch, on the existing side
                a_pred -= np.sign(step) * 5e-3 * scale
            found = locate(family, a_pred, b, track[-1][2], periods, step)
            if found is None:
                failed += [v for v in side if v not in points and v != b0]
                break
            a, lc, mu, g, inside = found
            points[b] = CurvePoint(b, a, mu, lc.residual, periods, g)
            track.append((b, a, inside))
    return BifurcationCurve(kind, [points[b] for b in sorted(points)], sorted(set(failed)))
