"""Hybrid models that keep their own time (SPEC 14): the drive's clock restarted at an event.

A clock-driven model's flows, guards and resets read the clock ``c = [cos(wp t), sin(wp t)]``.
:func:`own_time` makes the clock two states ``(cos theta, sin theta)`` with ``theta' = wp``
and sets ``theta`` to ``phase`` at one transition (the VHOP's drive ``a cos(wp (t - t_td) +
phi_td)``, restarted at every touchdown). The model is then autonomous: a shift along its
orbit persists (one Floquet multiplier is 1) and the phase response curve
(:func:`phase_response`) says how inputs move the phase for good.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.linalg

from .hybrid import HybridModel, Mode, Transition, affine_mode, symbols
from .integrators import segment_integrator
from .limit_cycle import LimitCycle
from .linearize import flow_jacobians
from .stability import Stability, stability

DRIVE_STATES = ("drive_cos", "drive_sin")


def own_time(model: HybridModel, transition: str, phase: float) -> HybridModel:
    """``model`` whose drive's phase is restarted at ``phase`` (rad) by every ``transition``.

    Parameters
    ----------
    model : HybridModel
        Clock-driven (its functions read the clock ``c``).
    transition : str
        The kind of the transition that restarts the drive (``"touchdown"`` for the VHOP).
    phase : float
        The drive's phase ``theta`` just after it (rad): the clock's ``wp t_e`` at that
        event of the clock-driven orbit keeps that orbit.

    Returns
    -------
    HybridModel
        States ``model``'s and ``(cos theta, sin theta)`` (``DRIVE_STATES``); functions of
        ``(x, uc, c)`` that ignore ``c``; ``clock_reset = transition``; its
        ``initial_state`` (if any) with ``theta = 0``, the clock's phase at ``t = 0``.
    """
    if model.autonomous:
        raise ValueError(f"model {model.name!r} already keeps its own time "
                         f"(clock_reset={model.clock_reset!r})")
    kinds = [tr.kind for tr in model.transitions]
    if transition not in kinds:
        raise ValueError(f"transition={transition!r} must be one of the model's {kinds}")
    if not np.isfinite(phase):
        raise ValueError(f"phase={phase} must be a finite number (rad)")
    n, wp = model.n_x, model.omega_p
    x, uc, c = symbols(n + 2)
    inner, drive = x[:n], x[n:]
    names, args = ["x", "uc", "c"], [x, uc, c]
    rotation = ca.vertcat(-wp * drive[1], wp * drive[0])
    modes = tuple(Mode(m.name, ca.Function("f_" + m.name, args,
                                           [ca.vertcat(m.flow(inner, uc, drive), rotation)],
                                           names, ["xdot"]), m.pinned)
                  for m in model.modes)
    restart = ca.DM([np.cos(phase), np.sin(phase)])
    transitions = tuple(
        Transition(tr.kind, tr.source, tr.target,
                   ca.Function("g_" + tr.kind, args, [tr.guard(inner, uc, drive)], names, ["g"]),
                   ca.Function("r_" + tr.kind, [x],
                               [ca.vertcat(tr.reset(inner), restart if tr.kind == transition else drive)],
                               ["x"], ["x_plus"]))
        for tr in model.transitions)
    output = ca.Function("y", [x], [model.output(inner)], ["x"], ["y"])
    initial = None
    if model.initial_state is not None:
        x0, mode0 = model.initial_state
        initial = (np.concatenate([x0, [1.0, 0.0]]), mode0)
    return HybridModel(name=model.name, state_names=tuple(model.state_names) + DRIVE_STATES,
                       modes=modes, transitions=transitions, output=output, period=model.period,
                       initial_state=initial,
                       metadata={**model.metadata, "clock_reset": transition, "reset_phase": phase,
                                 "drive_omega": wp},
                       clock_reset=transition)


def reset_phase(lc: LimitCycle, transition: str) -> float:
    """The clock's phase ``wp t_e`` (rad, in [0, 2 pi)) at the first ``transition`` of the
    clock-driven orbit ``lc``: the restart phase that keeps that orbit."""
    if lc.model.autonomous:
        raise ValueError("reset_phase takes a clock-driven orbit")
    times = [t for kind, t in lc.events if kind == transition]
    if not times:
        raise ValueError(f"the orbit has no {transition!r} event (events: {lc.events})")
    return float(np.mod(lc.model.omega_p * times[0], 2 * np.pi))


def with_period(model: HybridModel, period: float) -> HybridModel:
    """The autonomous ``model`` with ``period`` (s), its orbit's, in place of the guess."""
    return dataclasses.replace(model, period=float(period))


@dataclass(frozen=True)
class PhaseResponse:
    """The infinitesimal phase response curve of an autonomous orbit (SPEC 14).

    Attributes
    ----------
    time_since_reset_s : ndarray (n,)
        Time since the drive's restart (the VHOP's touchdown), in [0, T) (s).
    Z : ndarray (n, n_x)
        The iPRC: ``Z(t)^T dx`` is the asymptotic time advance (s) a state kick ``dx`` at
        ``t`` makes (``Z^T f = 1`` on the orbit); right limits at events.
    phase_shift_s_per_Ns : ndarray (n,)
        ``Z^T B``: the asymptotic advance (s) per N s of an impulse of the input ``uc``
        (positive: earlier events from then on).
    period : float
        The orbit's period (s).
    """

    time_since_reset_s: np.ndarray
    Z: np.ndarray
    phase_shift_s_per_Ns: np.ndarray
    period: float

    def to_dict(self) -> dict:
        return {"time_since_touchdown_s": self.time_since_reset_s.tolist(),
                "phase_shift_s_per_Ns": self.phase_shift_s_per_Ns.tolist(),
                "period_s": self.period}


def trivial_left_vector(lc: LimitCycle, st: Stability | None = None) -> np.ndarray:
    """``Z(0+)``: the left eigenvector of the monodromy for the trivial multiplier, scaled so
    that ``Z^T f(x_lc(0+)) = 1``."""
    st = stability(lc) if st is None else st
    if st.trivial_index is None:
        raise ValueError("the orbit has no trivial multiplier: the model is clock-driven")
    w, V = np.linalg.eig(st.monodromy.T)
    z = np.real(V[:, int(np.argmin(np.abs(w - 1)))])
    f0 = np.asarray(lc.model.mode(lc.modes[0]).flow(lc.state0, 0.0, lc.model.clock(0.0)),
                    dtype=float).ravel()
    return z / (z @ f0)


def phase_response(lc: LimitCycle, n: int = 400, st: Stability | None = None) -> PhaseResponse:
    """The iPRC of the autonomous orbit ``lc`` on ``n`` times over one period.

    ``Z`` is carried back from ``Z(0+)`` (:func:`trivial_left_vector`) by the adjoint of the
    linearisation: over a segment ``Z(t)^T = Z(t_b-)^T Phi(t_b, t)``, across an event
    ``Z(t_e-)^T = Z(t_e+)^T S_e`` (saltation, Shirasaka, Kurebayashi & Nakao 2017), and
    ``Z(T-)^T = Z(0+)^T S`` at the restarting event that closes the period.
    """
    if not (isinstance(n, (int, np.integer)) and n >= 2):
        raise ValueError(f"n={n!r} must be an integer >= 2")
    model = lc.model
    st = stability(lc) if st is None else st
    z0 = trivial_left_vector(lc, st)
    bounds = lc.segment_bounds
    T = lc.period
    # Z at each segment's end (left limit), from the last segment back
    ends = [None] * len(lc.modes)
    row = z0 @ st.saltations[-1]  # the closing event's saltation is the last
    for j in range(len(lc.modes) - 1, -1, -1):
        ends[j] = row
        row = row @ st.segment_transitions[j]
        if j:
            row = row @ st.saltations[j - 1]
    t = np.arange(n) * (T / n)
    seg = np.minimum(np.searchsorted(bounds[:, 1], t, side="right"), len(lc.modes) - 1)
    Z = np.empty((n, model.n_x))
    shift = np.empty(n)
    for j, mode in enumerate(lc.modes):
        on = np.flatnonzero(seg == j)
        if not len(on):
            continue
        aff = affine_mode(model.mode(mode), model.n_x)
        if aff is not None:  # exact: back from the segment's end, one grid step at a time
            row = ends[j] @ scipy.linalg.expm(aff.A * (bounds[j, 1] - t[on[-1]]))
            step = scipy.linalg.expm(aff.A * (T / n))
            for i in on[::-1]:
                Z[i] = row
                row = row @ step
            shift[on] = Z[on] @ aff.b_u  # B needs no state
            continue
        lin = flow_jacobians(model, mode)
        for i in on:
            x = lc.state_at(t[i])[0]
            Z[i] = ends[j] @ _transition_from(model, mode, x, t[i], bounds[j, 1] - t[i])
            shift[i] = Z[i] @ np.asarray(lin(x, 0.0, model.clock(t[i]))[2], dtype=float).ravel()
    return PhaseResponse(t, Z, shift, T)


def _transition_from(model, mode, x, t0, dt):
    """``Phi(t0 + dt, t0)`` of a mode's flow from ``x`` by CVODES sensitivities."""
    if dt <= 0:
        return np.eye(model.n_x)
    xs = ca.MX.sym("x", model.n_x)
    F = segment_integrator(model, mode, tol=1e-12)
    xf = F(x0=xs, p=ca.vertcat(t0, dt, 0.0, 0.0))["xf"]
    return np.asarray(ca.Function("phi", [xs], [ca.jacobian(xf, xs)])(x), dtype=float)
