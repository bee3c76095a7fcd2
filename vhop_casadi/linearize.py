"""First-order (saltation-aware) linearisation of a hybrid model.

Between events ``d(dx)/dt = A(t) dx + B(t) uc`` with ``A = df/dx``,
``B = df/duc`` along the orbit. At an event with guard ``g``, reset ``R``,
flows ``f-`` before and ``f+`` after::

    dx+ = S dx- + J uc(t_e),
    S = R_x + (f+ - R_x f-) g_x / (g_x f- + g_t),
    J = (f+ - R_x f-) g_u / (g_x f- + g_t),

where ``g_t`` is the guard's rate through the clock (``R_t = 0``).
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .hybrid import HybridModel, Transition, symbols
from .integrators import segment_integrator


def flow_jacobians(model: HybridModel, mode_name: str) -> ca.Function:
    """``(x, uc, c) -> (f, A, B)`` of a mode, derived by AD."""
    x, uc, c = symbols(model.n_x)
    f = model.mode(mode_name).flow(x, uc, c)
    return ca.Function("lin_" + mode_name, [x, uc, c],
                       [f, ca.jacobian(f, x), ca.jacobian(f, uc)],
                       ["x", "uc", "c"], ["f", "A", "B"])


@dataclass(frozen=True)
class EventJump:
    """Linearised effect of one event at time ``time`` (s): ``dx+ = S dx- + J uc``."""

    kind: str
    time: float
    S: np.ndarray
    J: np.ndarray


def guard_rate(model: HybridModel, tr: Transition, time: float, x_minus) -> float:
    """``dg/dt = g_x f- + g_t`` of transition ``tr``'s guard at ``(time, x_minus)``, ``uc = 0``.

    Negative at a transversal event (the guard crosses zero downward); zero at a
    grazing one, where the saltation matrix is undefined.
    """
    x, uc, c = symbols(model.n_x)
    g = tr.guard(x, uc, c)
    jac = ca.Function("guard_rate", [x, c], [ca.jacobian(g, x), ca.jacobian(g, c)])
    cval = model.clock(time)
    xm = np.asarray(x_minus, dtype=float)
    gx, gc = (np.asarray(v, dtype=float).ravel() for v in jac(xm, cval))
    f_minus = np.asarray(model.mode(tr.source).flow(xm, 0.0, cval), dtype=float).ravel()
    return float(gx @ f_minus + gc @ model.clock_rate(time))


def event_jump(model: HybridModel, tr: Transition, time: float, x_minus) -> EventJump:
    """Saltation matrix and input jump of transition ``tr`` at ``(time, x_minus)``."""
    x, uc, c = symbols(model.n_x)
    g = tr.guard(x, uc, c)
    R = tr.reset(x)
    jac = ca.Function("jump", [x, uc, c],
                      [ca.jacobian(g, x), ca.jacobian(g, uc), ca.jacobian(g, c), ca.jacobian(R, x), R])
    cval = model.clock(time)
    xm = np.asarray(x_minus, dtype=float)
    gx, gu, gc, Rx, xp = (np.asarray(v, dtype=float) for v in jac(xm, 0.0, cval))
    gx = gx.ravel()
    gc = gc.ravel()
    Rx = np.atleast_2d(Rx)
    f_minus = np.asarray(model.mode(tr.source).flow(xm, 0.0, cval), dtype=float).ravel()
    f_plus = np.asarray(model.mode(tr.target).flow(xp.ravel(), 0.0, cval), dtype=float).ravel()
    g_t = float(gc @ model.clock_rate(time))
    gdot = float(gx @ f_minus) + g_t
    if abs(gdot) < 1e-12:
        raise ValueError(f"grazing {tr.kind} at t={time:.6f} s: the guard's rate is {gdot:.3g}; "
                         "the saltation matrix is undefined")
    jump = f_plus - Rx @ f_minus
    S = Rx + np.outer(jump, gx) / gdot
    J = jump * float(gu.ravel()[0]) / gdot
    return EventJump(tr.kind, float(time), S, J)


@dataclass
class SegmentLinearization:
    """``A``, ``B`` of one segment on a uniform grid of nodes.

    Attributes
    ----------
    mode : str
    t : ndarray, shape (M + 1,)
        Node times (s), from the segment's start to its end.
    E : ndarray, shape (M, n_x, n_x)
        ``Phi(t[m+1], t[m])`` of each step.
    B : ndarray, shape (M + 1, n_x)
        ``df/duc`` at the nodes (left limit at the segment's end).
    """

    mode: str
    t: np.ndarray
    E: np.ndarray
    B: np.ndarray


@dataclass
class OrbitLinearization:
    """The saltation-aware linearisation of a limit cycle over one period.

    ``d(dx)/dt = A(t) dx + B(t) uc`` on each segment, ``dx+ = S dx- + J uc``
    at each event, output ``dy = C dx``. An orbit that keeps its own time has ``closing``,
    the jump of its restarting event at ``T`` (:func:`closing_jump`).
    """

    period: float
    segments: list
    jumps: list
    C: np.ndarray
    closing: EventJump | None = None

    @property
    def n_x(self) -> int:
        return len(self.C)


def orbit_linearization(lc, max_step: float = 1e-4) -> OrbitLinearization:
    """Linearise ``lc`` along the orbit on grids of step at most ``max_step`` (s).

    Affine modes have constant ``A`` and ``B`` and exact step matrices
    ``expm(A h)``. Other modes take ``A`` at each step's midpoint on the
    orbit (a second-order Magnus step, error ~h^3 |A'| per step).
    """
    import scipy.linalg

    from .hybrid import affine_mode

    if not max_step > 0:
        raise ValueError(f"max_step={max_step} must be > 0 (s)")
    model = lc.model
    n = model.n_x
    segments = []
    for j, mode in enumerate(lc.modes):
        ta, tb = lc.segment_bounds[j]
        M = max(2, int(np.ceil((tb - ta) / max_step)))
        t = np.linspace(ta, tb, M + 1)
        h = (tb - ta) / M
        jac = flow_jacobians(model, mode)
        aff = affine_mode(model.mode(mode), n)
        if aff is not None:
            E1 = scipy.linalg.expm(aff.A * h)
            E = np.broadcast_to(E1, (M, n, n)).copy()
            B = np.broadcast_to(aff.b_u, (M + 1, n)).copy()
        else:
            x_half = _orbit_states(lc, j, np.linspace(ta, tb, 2 * M + 1))
            c = np.array([model.clock(tt) for tt in np.linspace(ta, tb, 2 * M + 1)]).T
            fj = jac.map(2 * M + 1)
            _, A_all, B_all = fj(x_half.T, np.zeros((1, 2 * M + 1)), c)
            A_all = np.asarray(A_all).reshape(n, 2 * M + 1, n).transpose(1, 0, 2)
            B_all = np.asarray(B_all).reshape(n, 2 * M + 1).T
            E = np.array([scipy.linalg.expm(A_all[2 * m + 1] * h) for m in range(M)])
            B = B_all[0::2]
        segments.append(SegmentLinearization(mode, t, E, B))
    return OrbitLinearization(lc.period, segments, orbit_event_jumps(lc), model.output_row.copy(),
                              closing_jump(lc))


def orbit_event_jumps(lc) -> list:
    """The :class:`EventJump` of each event of the orbit ``lc``, in order."""
    model = lc.model
    return [event_jump(model, model.transition_between(lc.modes[j], lc.modes[j + 1]), t_e,
                       lc.pre_event_states[j]) for j, (_, t_e) in enumerate(lc.events)]


def closing_jump(lc) -> EventJump | None:
    """Of an orbit that keeps its own time, the :class:`EventJump` of the restarting event at
    ``T`` that closes its period (its cut); None for a clock-driven orbit."""
    model = lc.model
    if not model.autonomous:
        return None
    return event_jump(model, model.transition(model.clock_reset), lc.period, lc.pre_event_states[-1])


def _orbit_states(lc, j, times):
    """States of segment ``j`` of the orbit at ``times`` (s), by CVODES."""
    ta, tb = lc.segment_bounds[j]
    grid = (np.asarray(times) - ta) / (tb - ta)
    F = segment_integrator(lc.model, lc.modes[j], tol=1e-12, grid=grid[1:])
    xs = np.asarray(F(x0=lc.segment_states[j], p=[ta, tb - ta, 0.0, 0.0])["xf"]).T
    return np.vstack([lc.segment_states[j], xs])
