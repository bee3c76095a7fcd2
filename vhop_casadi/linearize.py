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

from .hybrid import HybridModel, Transition


def flow_jacobians(model: HybridModel, mode_name: str) -> ca.Function:
    """``(x, uc, c) -> (f, A, B)`` of a mode, derived by AD."""
    x = ca.SX.sym("x", model.n_x)
    uc = ca.SX.sym("uc")
    c = ca.SX.sym("c", 2)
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
    time_shift_gain: np.ndarray  # d(t_e) = -(time_shift_gain . [dx-, uc])


def event_jump(model: HybridModel, tr: Transition, time: float, x_minus) -> EventJump:
    """Saltation matrix and input jump of transition ``tr`` at ``(time, x_minus)``."""
    n = model.n_x
    x = ca.SX.sym("x", n)
    uc = ca.SX.sym("uc")
    c = ca.SX.sym("c", 2)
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
    return EventJump(tr.kind, float(time), S, J, np.concatenate([gx, gu.ravel()]) / gdot)
