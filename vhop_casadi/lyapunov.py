"""The largest Lyapunov exponent of the motion a simulation settles on, saltation at events.

A tangent vector is carried along the simulated trajectory: through each
segment by the state-transition matrix of its mode (CVODES sensitivities,
as for the monodromy), across each event by its saltation matrix
(:func:`~vhop_casadi.linearize.event_jump`), with the mode's pinned states
projected out (the ground holds the VHOP's toe in stance). Renormalised at
every step, the growth rate of its length is the exponent (1/s): the slope
of a least-squares line through the accumulated ``log |v|`` at the clock
periods, which averages out the swing of a vector rotating in the plane of
a complex pair (an end-to-end quotient keeps it). Negative on a stable
orbit, where it equals ``ln(spectral radius) / (P T)``; positive on a
chaotic motion.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .hybrid import HybridModel
from .integrators import segment_flow
from .linearize import event_jump
from .simulate import Simulator


@dataclass
class LyapunovExponent:
    """The largest Lyapunov exponent of a motion.

    Attributes
    ----------
    exponent : float
        The mean growth rate (1/s) of a tangent vector.
    duration_s : float
        The time it was averaged over (after ``settle_s``).
    settle_s : float
        The time simulated first, for the motion to settle (s).
    n_events : int
        Events in the averaging time.
    """

    exponent: float
    duration_s: float
    settle_s: float
    n_events: int

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def lyapunov_exponent(model: HybridModel, x0, mode: str, *, n_settle: int = 100,
                      n_periods: int = 300, samples_per_period: int = 200,
                      seed: int = 0) -> LyapunovExponent:
    """The largest Lyapunov exponent of the motion from ``(x0, mode)`` (see the module docstring).

    Simulates ``n_settle`` clock periods to settle, then averages over
    ``n_periods`` more; the tangent vector starts random (``seed``). The
    error on a stable orbit is about ``log(condition) / (n_periods T)``.
    """
    for name, value in (("n_settle", n_settle), ("n_periods", n_periods)):
        if int(value) != value or value < 1:
            raise ValueError(f"{name}={value!r} must be an integer >= 1")
    T = model.period
    sim = Simulator(model, samples_per_period / T)
    n_total = (n_settle + n_periods) * samples_per_period + 1
    traj = sim.simulate(x0, mode, n_total)
    i0 = n_settle * samples_per_period
    t0, t1 = float(traj.t[i0]), float(traj.t[-1])
    events = [e for e in traj.events if t0 < e.time < t1]
    # the state and mode at t0: the last event before it, or the start
    before = [e for e in traj.events if e.time <= t0]
    x = traj.x[i0].copy()
    mode = traj.mode_names[traj.mode[i0]]
    if before and before[-1].time == t0:
        x = before[-1].state_after.copy()
    phi = {}
    xs, ps = ca.MX.sym("x", model.n_x), ca.MX.sym("p", 4)

    def step(mode_name, x_a, ta, tb):
        """``(x(tb), Phi)``: the state and the transition matrix over ``[ta, tb]`` (at most a
        clock period), one call of an affine mode's closed-form flow or of CVODES (the
        Function is built once per mode)."""
        if mode_name not in phi:
            xf = segment_flow(model, mode_name, T, tol=1e-11)(x0=xs, p=ps)["xf"]
            phi[mode_name] = ca.Function("phi", [xs, ps], [xf, ca.jacobian(xf, xs)])
        xb, P = phi[mode_name](x_a, [ta, tb - ta, 0.0, 0.0])
        return np.asarray(xb, dtype=float).ravel(), np.asarray(P, dtype=float)

    rng = np.random.default_rng(seed)
    v = rng.standard_normal(model.n_x)
    log_growth = 0.0
    marks = [(t0, 0.0)]  # (time, accumulated log |v|) at clock periods
    bounds = [t0] + [e.time for e in events] + [t1]
    for j, (ta, tb) in enumerate(zip(bounds[:-1], bounds[1:])):
        if j > 0:
            e = events[j - 1]
            tr = next(tr for tr in model.transitions_from(mode) if tr.kind == e.kind)
            v = event_jump(model, tr, e.time, e.state_before).S @ v
            mode, x = tr.target, e.state_after
        pinned = model.mode(mode).pinned
        # steps end at the clock periods inside the segment (the regression's marks; a long
        # rest segment must not overflow either)
        k = np.arange(np.floor(ta / T) + 1, np.ceil(tb / T))
        cuts = np.concatenate([[ta], k[(k * T > ta) & (k * T < tb)] * T, [tb]])
        for a, b in zip(cuts[:-1], cuts[1:]):
            if b - a <= 0:
                continue
            v[list(pinned)] = 0.0
            x, P = step(mode, x, a, b)
            v = P @ v
            norm = np.linalg.norm(v)
            if norm == 0:
                return LyapunovExponent(-np.inf, t1 - t0, t0, len(events))
            log_growth += np.log(norm)
            v /= norm
            if abs(b / T - round(b / T)) < 1e-9:
                marks.append((b, log_growth))
    tm, lg = np.array(marks).T
    slope = np.polyfit(tm - t0, lg, 1)[0] if len(tm) > 2 else log_growth / (t1 - t0)
    return LyapunovExponent(float(slope), t1 - t0, t0, len(events))
