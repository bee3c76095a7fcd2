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
- ``"grazing"``: an event stops being transversal, a segment shrinks to
  nothing or a guard touches zero inside a segment
  (:func:`~vhop_casadi.grazing.event_margins`, relative to the branch's first
  orbit).

Where the branch's orbit stops existing between two values, the end is located
by bisection on whether the warm-started orbit of the same mode sequence is
found, and named from the last orbit: ``"grazing"`` (its margin below
``GRAZING_MARGIN``), ``"fold"`` (a real multiplier within ``FOLD_DISTANCE`` of
+1), ``"loss-of-hopping"`` (no orbit with events beyond) or
``"end-of-branch"`` (none of these).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from .arclength import round_fold
from .hybrid import HybridModel
from .limit_cycle import NO_ORBIT, LimitCycle, find_limit_cycle
from .own_time import with_period
from .grazing import EventMargins, event_margins, same_cycle
from .simulate import ZenoError
from .stability import Stability, stability

REAL_TOL = 1e-6  # |Im mu| below this counts as a real multiplier
GRAZING_MARGIN = 0.2  # a branch ending with its margin below this ends in a grazing
FOLD_DISTANCE = 0.2  # ... with a real multiplier this close to +1, in a fold
METHODS = ("natural", "arclength")


def multiplier_pairs(mu) -> list:
    """Multipliers as JSON pairs ``[[re, im], ...]``."""
    return [[float(m.real), float(m.imag)] for m in np.atleast_1d(mu)]


@dataclass
class OrbitRow:
    """One parameter value of a continuation.

    Attributes
    ----------
    value : float
        The parameter value.
    periods : int
        Clock periods of the orbit followed there.
    hopping : bool
        Whether an orbit with events was found; the fields below are None where not.
    orbit : str
        ``"hopping"``, ``"<mode>-only"`` or ``"not found"``.
    residual : float
        Shooting residual of the orbit (NaN where none was found).
    floquet_multipliers : numpy.ndarray or None
        Complex Floquet multipliers.
    spectral_radius : float or None
        Largest ``|multiplier|`` leaving out the trivial one.
    stable : bool or None
        Whether the spectral radius is below 1.
    continued : str or None
        ``"backwards"`` when found by continuing a branch back over values a
        drop missed.
    report : Any
        What ``continue_orbit``'s ``report`` gave for the orbit (e.g. an
        :class:`~vhop_casadi.design.OrbitReport`), or None.
    branch : int
        0 on the branch followed from the start; 1, 2, .. beyond each fold
        gone round (``method="arclength"``).
    """

    value: float
    periods: int
    hopping: bool
    orbit: str
    residual: float
    floquet_multipliers: np.ndarray | None = None
    spectral_radius: float | None = None
    stable: bool | None = None
    continued: str | None = None
    report: Any = None
    branch: int = 0

    def to_dict(self) -> dict:
        """Plain JSON types; the report's keys merged in."""
        out = {"value": self.value, "periods": self.periods, "hopping": self.hopping,
               "orbit": self.orbit, "residual": self.residual}
        if self.hopping:
            out.update(floquet_multipliers=multiplier_pairs(self.floquet_multipliers),
                       spectral_radius=self.spectral_radius, stable=self.stable)
        if self.report is not None:
            out.update(self.report.to_dict() if hasattr(self.report, "to_dict") else self.report)
        if self.continued:
            out["continued"] = self.continued
        if self.branch:
            out["branch"] = self.branch
        return out


@dataclass
class Bifurcation:
    """A bifurcation located along a continuation.

    Attributes
    ----------
    kind : str
        ``"period-doubling"``, ``"fold"``, ``"neimark-sacker"``, ``"grazing"``,
        ``"loss-of-hopping"`` or ``"end-of-branch"``.
    value : float
        The parameter value, located by bisection.
    multiplier : complex
        The critical multiplier (imaginary part >= 0; NaN where none is).
    periods : int
        Clock periods of the branch's orbit.
    detail : str or None
        For a grazing, which event or segment (in words); for a doubled branch that
        chatters, the simulation's report.
    beyond : str or None
        At a branch's end: the orbit found past it, ``"not found"``, ``"chattering"``
        (the period-doubled branch's simulation met accumulating events) or e.g.
        ``"stance-only"``.
    """

    kind: str
    value: float
    multiplier: complex
    periods: int
    detail: str | None = None
    beyond: str | None = None

    def to_dict(self) -> dict:
        out = {"kind": self.kind, "value": self.value,
               "multiplier": [float(self.multiplier.real), float(self.multiplier.imag)],
               "periods": self.periods}
        out.update({k: v for k, v in (("detail", self.detail), ("beyond", self.beyond)) if v})
        return out


@dataclass
class Continuation:
    """What :func:`continue_orbit` found: ``rows`` (one per value) and ``bifurcations``."""

    rows: list = field(default_factory=list)
    bifurcations: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"rows": [r.to_dict() for r in self.rows],
                "bifurcations": [b.to_dict() for b in self.bifurcations]}


def _test_functions(mu, margin: float) -> dict:
    """Signed distances of the orbit from each bifurcation (negative: inside); ``margin`` is
    :meth:`~vhop_casadi.grazing.EventMargins.margin` of the orbit."""
    mu = np.asarray(mu, complex)
    mu = mu[np.abs(mu) > 1e-9]
    real = mu[np.abs(mu.imag) < REAL_TOL].real
    pair = mu[mu.imag > REAL_TOL]
    return {"period-doubling": float(np.max(-1 - real)) if real.size else -np.inf,
            "fold": float(np.max(real - 1)) if real.size else -np.inf,
            "neimark-sacker": float(np.max(np.abs(pair) - 1)) if pair.size else -np.inf,
            "grazing": -margin}


def _model(family, value) -> HybridModel:
    model = family(value)
    if not isinstance(model, HybridModel):
        raise TypeError(f"family({value!r}) returned {type(model).__name__}; it must return a "
                        "HybridModel")
    return model


def _hopping(lc) -> bool:
    return lc is not None and lc.orbit == "hopping"


def _predict(prev: list, model: HybridModel, value: float, through_cut: bool = False
             ) -> LimitCycle | None:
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
    modes, kinds, P = list(lc1.modes), [k for k, _ in lc1.events], lc1.periods
    if model.autonomous:  # cut at its restarting event: no event moves through the cut
        if through_cut:
            return None
        T = lc1.period
        if len(prev) >= 2 and prev[-2][1].modes == lc1.modes and prev[-2][0] != v1:
            T += s * (lc1.period - lc0.period)
        return LimitCycle(with_period(model, T / P), states[0], modes,
                          [(k, p * T) for k, p in zip(kinds, phases)], states, lc1.residual, None, P)
    if through_cut and len(phases):
        # an event within 5 % of the orbit's period of the cut is carried round it
        if phases[0] < 0.05:
            phases = np.concatenate([[0.0], phases[1:]])
        elif phases[-1] > 0.95:
            phases = np.concatenate([phases[:-1], [1.0]])
        else:
            return None
    if len(phases) and phases[0] <= 0:  # the first event moves back through phase 0
        modes = modes[1:] + [modes[1]]
        kinds, phases = kinds[1:] + kinds[:1], np.concatenate([phases[1:], phases[:1] + 1])
        states = np.vstack([states[1:], states[1:2]])
    elif len(phases) and phases[-1] >= 1:  # the last event moves on through phase 1
        modes = [modes[-2]] + modes[:-1]
        kinds, phases = kinds[-1:] + kinds[:-1], np.concatenate([phases[-1:] - 1, phases[:-1]])
        states = np.vstack([lc1.pre_event_states[-2:-1], states[-1:], states[1:-1]])
    T = P * model.period
    return LimitCycle(model, states[0], modes, [(k, p * T) for k, p in zip(kinds, phases)],
                      states, lc1.residual, None, P)


def _warm_solve(model: HybridModel, value, prev) -> LimitCycle | None:
    """The orbit of ``model`` (the family at ``value``) from the predictors along ``prev`` (its
    mode sequence), or None."""
    guesses = ([_predict(prev, model, value)]
               + ([_predict(prev[-1:], model, value)] if len(prev) >= 2 else [])
               + [_predict(prev[-1:], model, value, through_cut=True)])
    for guess in guesses:
        if guess is None:
            continue
        try:
            return find_limit_cycle(model, guess=guess)
        except NO_ORBIT:
            pass
    return None


def _solve(family, value, prev, periods):
    """``(orbit, warm)``: the orbit at ``value`` warm-started along ``prev`` (``warm`` True),
    else from the model's drop (or None)."""
    model = _model(family, value)
    lc = _warm_solve(model, value, prev)
    if lc is not None:
        return lc, True
    try:
        return find_limit_cycle(model, periods=periods), False
    except NO_ORBIT:  # a drop that chatters finds no orbit
        return None, False


def continue_orbit(family: Callable[[float], HybridModel], values, *, guess: LimitCycle | None = None,
                   periods: int = 1, scale: float | None = None,
                   report: Callable[[LimitCycle, Stability], Any] | None = None,
                   switch_branches: bool = True, locate: bool = True,
                   both_ways: bool = True, method: str = "natural") -> Continuation:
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
        Bisection stops at ``1e-4 scale`` (default: the range of ``values``).
    report : callable, optional
        ``(LimitCycle, Stability) -> report`` kept as ``OrbitRow.report`` of each hopping row.
    switch_branches : bool
        Past a period-doubling, go on along the doubled branch (``periods``
        doubled), seeded from the orbit pushed along the critical eigenvector;
        with False, stay on the (now unstable) branch.
    locate : bool
        Locate and name the bifurcations; with False only the rows are computed
        (``bifurcations`` is empty), as a design map needs.
    both_ways : bool
        When a branch is first found after values where none was, continue it
        backwards over those values too: a drop may miss an orbit that exists
        (the VHOP's hopping coexists with rest below 50 N). Rows found so carry
        ``continued="backwards"``.
    method : {"natural", "arclength"}
        ``"arclength"``: where a branch ends in a fold, go round it by
        pseudo-arclength continuation (:func:`~vhop_casadi.arclength.round_fold`)
        and follow the branch beyond it back over the values already visited;
        its rows (``branch`` 1, 2, ..) follow the others.

    Returns
    -------
    Continuation
        ``rows`` (:class:`OrbitRow`, one per value) and ``bifurcations``
        (:class:`Bifurcation`); ``to_dict()`` gives plain JSON.

    Raises
    ------
    TypeError
        When ``family`` returns something other than a :class:`HybridModel`.
    """
    values = [float(v) for v in values]
    if not values:
        raise ValueError("values must hold at least one parameter value")
    if method not in METHODS:
        raise ValueError(f"method={method!r} must be one of {METHODS}")
    beyond_folds = []
    scale = float(np.ptp(values)) if scale is None else float(scale)
    rows, found, prev = [], [], []
    if guess is not None:
        prev = [(values[0], guess)]
    last = None  # (value, lc, test functions) of the branch's last orbit
    ref = None  # EventMargins of the branch's first orbit
    pending = False  # a period-doubling passed, the doubled branch not reached yet
    for i, v in enumerate(values):
        lc, warm = _solve(family, v, prev, periods)
        st, started = None, False
        # an orbit a drop found after the branch's warm starts failed is another branch's,
        # whatever its events
        if last is not None and warm and _hopping(lc) and same_cycle(lc, last[1]):
            st = stability(lc)
            tf = _test_functions(st.nontrivial_multipliers, event_margins(lc).margin(ref))
            for kind, g in tf.items():
                g0 = last[2][kind]
                # -inf (no multiplier of that kind) counts as inside
                if locate and (g0 < 0) != (g < 0):
                    found.append(_bisect(family, kind, last[0], last[1], g0, v,
                                         st.nontrivial_multipliers,
                                         scale, periods, ref))
            if last[2]["period-doubling"] < 0 <= tf["period-doubling"]:
                pending = switch_branches
            if tf["grazing"] >= 0:  # a virtual orbit past a grazing: start afresh
                lc, st, last = _solve(family, v, [], periods)[0], None, None
        elif last is not None:
            if locate:
                found.append(_branch_end(family, last[0], last[1], v, lc, scale, periods, ref))
                if method == "arclength" and found[-1].kind == "fold" and len(prev) == 2:
                    beyond_folds += _beyond_fold(family, prev, values[i - 1::-1], scale, report,
                                                 branch=1 + len({r.branch for r in beyond_folds}))
            last = None
        if st is None and _hopping(lc):  # a branch starts here
            started = True
            st = stability(lc)
            ref = event_margins(lc)
            if ref.margin(ref) < 0:
                lc = None
            tf = _test_functions(st.nontrivial_multipliers, 1.0)
        if not _hopping(lc):
            rows.append(OrbitRow(v, periods, False, "not found" if lc is None else lc.orbit,
                                 float("nan") if lc is None else lc.residual))
            prev, last = [], None
            continue
        # just past the bifurcation the doubled orbit hardly differs from the branch and a
        # simulation creeps towards it (a multiplier near 1): try again at each next value
        if pending and tf["period-doubling"] >= 0:
            doubled = _doubled_orbit(lc, st)
            if isinstance(doubled, Chattering):
                # the doubled branch ends where it is born: no orbit to follow, the rows so far
                # and the branch through the bifurcation kept
                found.append(Bifurcation("end-of-branch", v, complex(np.nan, np.nan),
                                         2 * periods, detail=f"chattering: {doubled.error}",
                                         beyond="chattering"))
                doubled, pending = None, False
            if doubled is not None:
                lc, periods, prev, pending = doubled, doubled.periods, [], False
                st, ref = stability(lc), event_margins(lc)
                tf = _test_functions(st.nontrivial_multipliers, 1.0)
        rows.append(OrbitRow(v, periods, True, lc.orbit, lc.residual, st.nontrivial_multipliers,
                             st.spectral_radius, bool(st.stable),
                             report=None if report is None else report(lc, st)))
        if both_ways and started and i > 0 and not rows[-2].hopping:
            j0 = i - 1
            while j0 > 0 and not rows[j0 - 1].hopping:
                j0 -= 1
            back = continue_orbit(family, values[j0:i + 1][::-1], guess=lc, periods=periods,
                                  scale=scale, report=report, switch_branches=False,
                                  locate=locate, both_ways=False)
            for k, r in enumerate(back.rows[1:], 1):
                if r.hopping:
                    r.continued = "backwards"
                    rows[i - k] = r
            found.extend(back.bifurcations)
        prev = (prev + [(v, lc)])[-2:]
        last = (v, lc, tf)
    return Continuation(rows + beyond_folds, found)


def _beyond_fold(family, prev, values, scale, report, branch) -> list:
    """Rows of the branch beyond the fold past ``prev`` (its last two ``(value, orbit)``),
    at ``values`` (those visited, nearest the fold first)."""
    (va, lca), (vb, lcb) = prev
    rows = []
    for v, lc in round_fold(family, lca, lcb, va, vb, values, scale=scale)[0]:
        st = stability(lc)
        rows.append(OrbitRow(v, lc.periods, _hopping(lc), lc.orbit, lc.residual,
                             st.nontrivial_multipliers,
                             st.spectral_radius, bool(st.stable),
                             report=None if report is None else report(lc, st), branch=branch))
    return rows


class Chattering:
    """The doubled orbit's search ran into chattering: its simulation's :class:`ZenoError`."""

    def __init__(self, error: ZenoError):
        self.error = error


def _doubled_orbit(lc: LimitCycle, st: Stability) -> LimitCycle | Chattering | None:
    """The orbit of twice the period born at a period-doubling of ``lc``; a
    :class:`Chattering` where the simulation that guesses it chatters (a ball whose
    impacts accumulate), or None where it is not found.

    The simulation that guesses it starts from the orbit pushed by 1 mm along
    the eigenvector of the multiplier nearest -1; the solve must give two
    different apexes (not ``lc`` traversed twice).
    """
    w, V = np.linalg.eig(st.monodromy)
    v = np.real(V[:, np.argmin(np.abs(w + 1))])
    x0 = lc.state0 + 1e-3 * v / np.linalg.norm(v)
    try:
        lc2 = find_limit_cycle(lc.model, x0, lc.modes[0], periods=2 * lc.periods)
    except ZenoError as err:
        return Chattering(err)
    except NO_ORBIT:
        return None
    h = lc2.apex_heights(fs=2e4)
    return lc2 if lc2.orbit == "hopping" and max(h) - min(h) > 1e-6 else None


def _bisect(family, kind, va, lca, ga, vb, mu_b, scale, periods, ref: EventMargins) -> Bifurcation:
    """Locate the sign change of test function ``kind`` between ``va`` (orbit ``lca``, test
    value ``ga``) and ``vb`` (multipliers ``mu_b``)."""
    while abs(vb - va) > 1e-4 * scale:
        vm = 0.5 * (va + vb)
        lc = _warm_solve(_model(family, vm), vm, [(va, lca)])
        if not _hopping(lc) or not same_cycle(lc, lca):
            vb = vm
            continue
        mu = stability(lc).nontrivial_multipliers
        gm = _test_functions(mu, event_margins(lc).margin(ref))[kind]
        if (gm < 0) == (ga < 0):
            va, lca, ga = vm, lc, gm
        else:
            vb, mu_b = vm, mu
    crit = {"period-doubling": -1.0, "fold": 1.0}.get(kind)
    if kind == "grazing":
        m = mu_b[np.argmax(np.abs(mu_b))]
    elif crit is None:
        m = mu_b[np.argmin(np.abs(np.abs(mu_b) - 1))]
    else:
        m = mu_b[np.argmin(np.abs(mu_b - crit))]
    return Bifurcation(kind, 0.5 * (va + vb), complex(m.real, abs(m.imag)), periods,
                       detail=event_margins(lca).nearest(ref, lca) if kind == "grazing" else None)


def _branch_end(family, va, lca, vb, beyond, scale, periods, ref: EventMargins) -> Bifurcation:
    """Locate and name where the branch through ``(va, lca)`` stops before ``vb`` (where the
    orbit found is ``beyond``, or None).

    Bisects to ``1e-5 scale``: at a fold the multiplier approaches +1 only as the
    square root of the distance, and the last orbit must show it."""
    while abs(vb - va) > 1e-5 * scale:
        vm = 0.5 * (va + vb)
        lc = _warm_solve(_model(family, vm), vm, [(va, lca)])
        if _hopping(lc) and same_cycle(lc, lca) and event_margins(lc).margin(ref) > 0:
            va, lca = vm, lc
        else:
            vb = vm
    mu = stability(lca).nontrivial_multipliers
    margins = event_margins(lca)
    real = mu[np.abs(mu.imag) < REAL_TOL].real
    grazing = margins.margin(ref) < GRAZING_MARGIN
    detail = None
    if real.size and np.min(np.abs(real - 1)) < FOLD_DISTANCE:
        m, kind = complex(real[np.argmin(np.abs(real - 1))]), "fold"
        if grazing:
            detail = "with a grazing: " + margins.nearest(ref, lca)
    elif grazing:
        m, kind, detail = mu[np.argmax(np.abs(mu))], "grazing", margins.nearest(ref, lca)
    else:
        m = complex(np.nan, np.nan)
        kind = "loss-of-hopping" if not _hopping(beyond) else "end-of-branch"
    return Bifurcation(kind, 0.5 * (va + vb), complex(m.real, abs(m.imag)), periods, detail=detail,
                       beyond=None if kind == "loss-of-hopping"
                       else ("not found" if beyond is None else beyond.orbit))
