"""Periodic orbits of a hybrid model by multiple shooting.

For a clock-driven model the period is the clock period ``T`` (no phase condition). A model
that keeps its own time (``HybridModel.clock_reset``) has the period as one more unknown, and
its cycle is cut at the restarting transition: the last segment ends on that transition's
guard and the first starts at its reset (that cut is the phase condition). For a mode
sequence ``m_0 -e_1-> m_1 ... -e_K-> m_K`` over ``[0, T]`` the unknowns are
the segment start states ``X_0..X_K`` and the event times ``t_1..t_K``; the
equations are ``g_j(x(t_j-)) = 0``, ``X_j = R_j(x(t_j-))`` and periodicity
``X_0 = x(T-)``, with the flows integrated by CasADi CVODES and the Jacobian
from AD. Solved by CasADi's ``newton`` rootfinder; the residual is re-checked.
"""
from __future__ import annotations

import dataclasses
import os
from contextlib import contextmanager
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .hybrid import HybridModel, ParameterError, symbols
from .integrators import segment_flow, segment_integrator
from .simulate import Simulator, ZenoError

# the tolerances Shooting.solve sets for each CasADi rootfinder plugin that takes them
# (nlpsol takes its own solver's options: pass them in rootfinder_options)
ROOTFINDER_OPTIONS = {"newton": ("abstol", "abstolStep", "max_iter"),
                      "fast_newton": ("abstol", "abstolStep", "max_iter"),
                      "kinsol": ("abstol", "max_iter")}


@contextmanager
def casadi_dumps_silenced():
    """Send the process's C-level stderr to /dev/null for the block.

    When CVODES fails inside a Newton iterate (a trial step with a negative
    segment), CasADi prints every input of every enclosing Function to
    stderr before it raises. The error itself still reaches Python (and
    :class:`LimitCycleError` carries its last line); only the dump is dropped.
    """
    try:
        saved = os.dup(2)
    except OSError:  # no file descriptor 2 (an embedded interpreter): leave it be
        yield
        return
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


class LimitCycleError(RuntimeError):
    """The shooting solve failed; ``residual`` is the last residual norm."""

    def __init__(self, message, residual=float("nan")):
        super().__init__(message)
        self.residual = residual


# what a search may meet where there is no orbit, as against a defect: the shooting fails, the
# guessing simulation chatters, or the family's parameter leaves its model's domain
NO_ORBIT = (LimitCycleError, ZenoError, ParameterError)


@dataclass
class LimitCycle:
    """A periodic orbit over ``periods`` clock periods (1: the clock's own period).

    Attributes
    ----------
    model : HybridModel
    state0 : ndarray, shape (n_x,)
        Periodic state at ``t = 0`` (phase 0 of the clock).
    modes : list of str
        Mode of each segment, ``len(events) + 1`` entries.
    events : list of (kind, time)
        Event kinds and times (s) in ``(0, P T)``.
    segment_states : ndarray, shape (K + 1, n_x)
        State at the start of each segment (after the event's reset).
    residual : float
        Infinity norm of the shooting equations at the solution.
    periods : int
        ``P``: the orbit repeats after ``P`` clock periods (2 past a period-doubling).
    """

    model: HybridModel
    state0: np.ndarray
    modes: list
    events: list
    segment_states: np.ndarray
    residual: float
    pre_event_states: np.ndarray = field(default=None)
    periods: int = 1

    @property
    def period(self) -> float:
        """The orbit's period ``P T`` (s)."""
        return self.periods * self.model.period

    @property
    def cycle_events(self) -> list:
        """The events of one cycle, ``(kind, time)``: :attr:`events`, and for an orbit that
        keeps its own time the restarting event at ``T`` that closes it."""
        if not self.model.autonomous:
            return list(self.events)
        return list(self.events) + [(self.model.clock_reset, self.period)]

    @property
    def segment_bounds(self) -> np.ndarray:
        """Start and end times (s) of each segment, shape (K + 1, 2)."""
        times = [0.0] + [t for _, t in self.events] + [self.period]
        return np.array([times[:-1], times[1:]]).T

    @property
    def orbit(self) -> str:
        """``"hopping"`` when the orbit has events, else ``"<mode>-only"``."""
        return "hopping" if self.events else f"{self.modes[0]}-only"

    def mode_at(self, t) -> np.ndarray:
        """Index of the segment containing each time ``t`` (s), taken modulo T."""
        tt = np.mod(np.asarray(t, dtype=float), self.period)
        return np.searchsorted([t for _, t in self.events], tt, side="right")

    def trajectory(self, fs: float, n_periods: int = 1, t0: float = 0.0):
        """Simulate the orbit on a grid of rate ``fs`` (Hz) from ``t0`` (s)."""
        sim = Simulator(self.model, fs)
        x, mode = self.state_at(t0)
        return sim.simulate(x, mode, int(round(n_periods * self.period * fs)) + 1, t0=t0)

    def state_at(self, t: float):
        """State and mode on the orbit at time ``t`` (s)."""
        tau = float(np.mod(t, self.period))
        j = int(self.mode_at(tau))
        start = self.segment_bounds[j, 0]
        if tau - start <= 0:
            return self.segment_states[j].copy(), self.modes[j]
        # a partial step does not depend on the grid: a coarse one keeps the propagator small
        # (a grid of the step itself made one of 1e12 Hz just past an event)
        prop = Simulator(self.model, 2.0 / self.period).props[self.modes[j]]
        return prop.partial(self.segment_states[j], start, 0.0, 0.0, tau - start), self.modes[j]

    def apex_height(self, fs: float = 2e3) -> float:
        """Largest body output ``y = C x`` over the orbit (m for the VHOP)."""
        return max(self.apex_heights(fs))

    def apex_heights(self, fs: float = 2e3) -> list:
        """Largest output ``y = C x`` within each clock period of the orbit, in order (m).

        The largest sample of a grid of rate ``fs`` (Hz) is refined by the
        quadratic through its ``y``, ``dy/dt`` and ``d2y/dt2`` (from the flow)
        when the vertex lies within one step: the error is about
        ``|d3y/dt3| / (6 fs^3)`` (1e-8 m for the VHOP at 2 kHz).
        """
        traj = self.trajectory(fs)
        y = traj.x @ self.model.output_row
        which = np.minimum((traj.t // self.model.period).astype(int), self.periods - 1)
        out = []
        for i in range(self.periods):
            k = np.flatnonzero(which == i)[np.argmax(y[which == i])]
            yd, ydd = _output_rates(self.model, traj.mode_names[traj.mode[k]], traj.x[k], traj.t[k])
            tau = -yd / ydd if ydd < 0 else np.inf
            out.append(float(y[k] + yd * tau + ydd * tau ** 2 / 2 if abs(tau) <= 1 / fs else y[k]))
        return out

    def output_reference(self, t: np.ndarray) -> np.ndarray:
        """Output of the orbit, ``y_lc(t) = C x_lc(t)``, at uniform times ``t`` (s)."""
        t = np.asarray(t, dtype=float)
        if len(t) < 2:
            return np.array([self.state_at(tt)[0] @ self.model.output_row for tt in t])
        h = t[1] - t[0]
        per = self.period / h
        C = self.model.output_row
        if abs(per - round(per)) < 1e-9 * per:
            one = self.trajectory(1.0 / h, 1, t0=t[0]).x @ C
            reps = int(np.ceil(len(t) / (len(one) - 1)))
            return np.tile(one[:-1], reps)[:len(t)]
        x, mode = self.state_at(t[0])
        return Simulator(self.model, 1.0 / h).simulate(x, mode, len(t), t0=t[0]).x @ C

    def summary(self) -> dict:
        T = self.model.period
        return {
            "period": T,
            "periods": self.periods,
            "state0": self.state0.tolist(),
            "mode0": self.modes[0],
            # phase in clock periods: in [0, P)
            "events": [{"kind": k, "time": t, "phase": t / T} for k, t in self.events],
            "orbit": self.orbit,
            "residual": self.residual,
        }


def _output_rates(model: HybridModel, mode: str, x, t: float) -> tuple:
    """``(dy/dt, d2y/dt2)`` of the output at state ``x``, time ``t`` (s), ``uc = 0``."""
    xs, uc, c = symbols(model.n_x)
    f = model.mode(mode).flow(xs, uc, c)
    rates = ca.Function("rates", [xs, uc, c], [ca.jacobian(f, xs) @ f, ca.jacobian(f, c)])
    cval = model.clock(t)
    Jf, Jc = (np.asarray(v, dtype=float) for v in rates(x, 0.0, cval))
    C = model.output_row
    f_val = np.asarray(model.mode(mode).flow(x, 0.0, cval), dtype=float).ravel()
    return float(C @ f_val), float(C @ (Jf.ravel() + Jc @ model.clock_rate(t)))


class Shooting:
    """Multiple-shooting equations for a fixed mode sequence.

    Parameters
    ----------
    model : HybridModel
    modes : list of str
        Segment modes; consecutive modes must be joined by a transition.
    tol : float
        CVODES absolute and relative tolerance.
    integrator_options : dict, optional
        Further CVODES options (see :func:`~vhop_casadi.integrators.segment_integrator`).
        Without them an affine mode's segments are its closed-form flow
        (:func:`~vhop_casadi.integrators.affine_segment_flow`: to 1e-13 of scipy's
        ``expm`` where CVODES at 1e-14 is 1e-12-6e-11 off, and 8-100 times faster a call).
    periods : int
        ``P``: the orbit closes after ``P`` clock periods.
    start : float
        Absolute time (s) where the cycle is cut: the unknowns are the states
        from ``start`` and the event times in ``(start, start + P T)``. Only
        ``start = 0`` gives a :class:`LimitCycle` (:meth:`solve`); another cut
        serves continuation past an event crossing phase 0.
    """

    def __init__(self, model: HybridModel, modes: list, tol: float = 1e-13,
                 integrator_options: dict | None = None, periods: int = 1, start: float = 0.0):
        self.model = model
        self.start = float(start)
        self.periods = int(periods)
        self.modes = list(modes)
        self.transitions = [model.transition_between(a, b)
                            for a, b in zip(self.modes[:-1], self.modes[1:])]
        n, K = model.n_x, len(self.modes) - 1
        self.closing = None
        if model.autonomous:
            self.closing = model.transition(model.clock_reset)
            if (self.modes[-1], self.modes[0]) != (self.closing.source, self.closing.target) \
                    or self.start != 0:
                raise ValueError(f"an autonomous orbit is cut at its {model.clock_reset!r}: the modes "
                                 f"must run from {self.closing.target!r} to {self.closing.source!r} "
                                 f"from start 0, not {self.modes} from {self.start:g}")
        self.n_unknowns = n * (K + 1) + K + (self.closing is not None)
        self.integrators = {m: segment_flow(model, m, 2 * self.periods * model.period, tol=tol,
                                            options=integrator_options)
                            for m in set(self.modes)}
        w = ca.MX.sym("w", self.n_unknowns)
        X = [w[j * n:(j + 1) * n] for j in range(K + 1)]
        end = (w[-1] if self.closing is not None
               else ca.MX(self.start + self.periods * model.period))
        times = [ca.MX(self.start)] + [w[n * (K + 1) + j] for j in range(K)] + [end]
        wp = model.omega_p
        res = []
        ends = []
        for j, m in enumerate(self.modes):
            p = ca.vertcat(times[j], times[j + 1] - times[j], 0.0, 0.0)
            xe = self.integrators[m](x0=X[j], p=p)["xf"]
            ends.append(xe)
        for j, tr in enumerate(self.transitions):
            c = ca.vertcat(ca.cos(wp * times[j + 1]), ca.sin(wp * times[j + 1]))
            res.append(tr.guard(ends[j], 0.0, c))
            res.append(X[j + 1] - tr.reset(ends[j]))
        if self.closing is None:
            res.append(X[0] - ends[-1])
        else:  # the restarting event closes the period
            c = ca.vertcat(ca.cos(wp * end), ca.sin(wp * end))
            res.append(self.closing.guard(ends[-1], 0.0, c))
            res.append(X[0] - self.closing.reset(ends[-1]))
        self.residual = ca.Function("shooting", [w], [ca.vertcat(*res)])
        self.ends = ca.Function("ends", [w], [ca.horzcat(*ends)])

    def pack(self, states, times, period: float | None = None) -> np.ndarray:
        """The unknowns: segment states, event times and (autonomous) the orbit's period
        (default ``periods`` times the model's)."""
        tail = []
        if self.closing is not None:
            tail = [self.periods * self.model.period if period is None else float(period)]
        return np.concatenate([np.asarray(states, dtype=float).ravel(), np.asarray(times, float),
                               tail])

    def unpack(self, w):
        """``(states, times)`` of the unknowns ``w`` (the period: :meth:`period_of`)."""
        n, K = self.model.n_x, len(self.modes) - 1
        return w[:n * (K + 1)].reshape(K + 1, n), w[n * (K + 1):n * (K + 1) + K]

    def period_of(self, w) -> float:
        """The orbit's period (s) in the unknowns ``w``: the clock's ``P T``, or the unknown."""
        return float(w[-1]) if self.closing is not None else self.periods * self.model.period

    def solve(self, states, times, *, tol: float = 1e-10, max_iter: int = 50,
              rootfinder: str = "newton", rootfinder_options: dict | None = None,
              period: float | None = None) -> LimitCycle:
        """Newton on the shooting equations from ``(states, times)`` (and, autonomous, the
        ``period`` guess, default the model's); ``tol`` is the largest residual accepted. ``rootfinder`` is a CasADi rootfinder plugin, ``rootfinder_options``
        its options (merged over ``abstol`` 1e-13, ``abstolStep`` 1e-15 and ``max_iter``
        where the plugin takes them, see ``ROOTFINDER_OPTIONS``)."""
        T = self.periods * self.model.period if period is None else float(period)
        if len(times) and np.any(np.diff(np.concatenate([[0.0], np.asarray(times, float), [T]])) < 0):
            # CVODES would be asked to integrate backwards (and print its inputs on failure)
            raise LimitCycleError(f"the guess's event times {np.asarray(times).tolist()} are not "
                                  f"in order inside [0, T={T:g}]")
        if self.start != 0:
            raise ValueError(f"a shooting cut at start={self.start:g} s gives unknowns, not a "
                             "LimitCycle: re-cut it at 0 (recut) and solve that")
        w0 = self.pack(states, times, period)
        z = ca.MX.sym("z", self.n_unknowns)
        G = ca.Function("G", [z], [self.residual(z)])
        accepted = ROOTFINDER_OPTIONS.get(rootfinder, ())
        opts = {"error_on_fail": False,
                **{k: v for k, v in (("abstol", 1e-13), ("abstolStep", 1e-15), ("max_iter", max_iter))
                   if k in accepted}}
        rf = ca.rootfinder("lc", rootfinder, G, {**opts, **(rootfinder_options or {})})
        try:
            with casadi_dumps_silenced():
                w = np.asarray(rf(w0), dtype=float).ravel()
        except RuntimeError as err:  # the integrator gave up on a Newton iterate
            first = str(err).strip().splitlines()[-1][:200]
            raise LimitCycleError(f"shooting failed inside CasADi: {first}") from None
        r = float(np.max(np.abs(np.asarray(self.residual(w)))))
        states, times = self.unpack(w)
        T = self.period_of(w)
        if not np.isfinite(r) or r > tol:
            raise LimitCycleError(f"shooting did not converge: residual {r:.3g} > {tol:g}", r)
        if len(times) and (np.any(np.diff(np.concatenate([[0.0], times, [T]])) <= 0)):
            raise LimitCycleError(f"event times {times} are not increasing inside (0, T={T})", r)
        kinds = [tr.kind for tr in self.transitions]
        pre = np.asarray(self.ends(w), dtype=float).T
        model = self.model
        if self.closing is not None:
            if not (np.isfinite(T) and T > 0):
                raise LimitCycleError(f"the orbit's period {T:g} s is not > 0", r)
            model = dataclasses.replace(model, period=T / self.periods)
        return LimitCycle(model, states[0].copy(), self.modes, list(zip(kinds, times.tolist())),
                          states, r, pre, self.periods)


def recut(model: HybridModel, modes, states, times, start: float, new_start: float,
          periods: int = 1) -> tuple:
    """The same periodic orbit cut at ``new_start`` instead of ``start`` (s).

    ``modes``, ``states`` (at each segment's start) and event ``times`` (in
    ``(start, start + P T)``) describe the orbit from ``start``; returns
    ``(modes, states, times)`` from ``new_start``, times in
    ``(new_start, new_start + P T)``. The segment holding the new cut is
    split there (its state by CVODES); the two at the old cut, one mode, join.
    """
    PT = periods * model.period
    bounds = np.concatenate([[start], np.asarray(times, float), [start + PT]])
    c = start + np.mod(new_start - start, PT)
    j = int(np.clip(np.searchsorted(bounds, c, side="right") - 1, 0, len(modes) - 1))
    x = np.asarray(states[j], dtype=float)
    if c > bounds[j]:
        F = segment_integrator(model, modes[j], tol=1e-13)
        x = np.asarray(F(x0=x, p=[bounds[j], c - bounds[j], 0.0, 0.0])["xf"], dtype=float).ravel()
    times = list(np.asarray(times, float))
    new_modes = list(modes[j:]) + list(modes[1:j + 1])
    new_times = np.array(times[j:] + [t + PT for t in times[:j]]) + (new_start - c)
    new_states = np.array([x] + [states[i] for i in range(j + 1, len(modes))]
                          + [states[i] for i in range(1, j + 1)])
    return new_modes, new_states, new_times


def guess_from_simulation(model: HybridModel, x0, mode: str, *, n_periods: int = 100,
                          samples_per_period: int = 400, periods: int = 1):
    """Mode sequence and shooting guess from the last ``periods`` periods of a simulation.

    Returns
    -------
    modes : list of str
    states : ndarray, shape (K + 1, n_x)
    times : ndarray, shape (K,)
    """
    fs = samples_per_period / model.period
    sim = Simulator(model, fs)
    traj = sim.simulate(x0, mode, n_periods * samples_per_period + 1)
    if not 1 <= periods < n_periods:
        raise ValueError(f"periods={periods} must be an integer in [1, n_periods={n_periods})")
    t_start = (n_periods - periods) * model.period
    i_start = (n_periods - periods) * samples_per_period
    mode0 = traj.mode_names[traj.mode[i_start]]
    last = [e for e in traj.events if e.time >= t_start]
    modes = [mode0]
    states = [traj.x[i_start]]
    for e in last:
        modes.append(model.transition(e.kind).target)
        states.append(e.state_after)
    return modes, np.array(states), np.array([e.time - t_start for e in last])


def own_time_guess(model: HybridModel, x0, mode: str, *, n_periods: int = 100,
                   samples_per_period: int = 400, periods: int = 1):
    """Mode sequence, shooting guess and period of an autonomous model's orbit from a
    simulation: the segments between the last ``periods + 1`` restarting events.

    Returns
    -------
    modes, states, times, period
        As :func:`guess_from_simulation`, cut at the restarting transition, and the
        orbit's period (s).
    """
    if not 1 <= periods < n_periods:
        raise ValueError(f"periods={periods} must be an integer in [1, n_periods={n_periods})")
    sim = Simulator(model, samples_per_period / model.period)
    traj = sim.simulate(x0, mode, n_periods * samples_per_period + 1)
    restarts = [i for i, e in enumerate(traj.events) if e.kind == model.clock_reset]
    if len(restarts) < periods + 1:
        raise LimitCycleError(f"a simulation of {n_periods} periods has {len(restarts)} "
                              f"{model.clock_reset!r} events: no orbit cut at one to start from")
    a, b = restarts[-periods - 1], restarts[-1]
    first = traj.events[a]
    modes = [model.transition(first.kind).target]
    states = [first.state_after]
    for e in traj.events[a + 1:b]:
        modes.append(model.transition(e.kind).target)
        states.append(e.state_after)
    times = np.array([e.time - first.time for e in traj.events[a + 1:b]])
    return modes, np.array(states), times, traj.events[b].time - first.time


def find_limit_cycle(model: HybridModel, x0=None, mode: str | None = None, *,
                     guess: LimitCycle | None = None, n_periods: int = 100,
                     tol: float = 1e-10, integrator_options: dict | None = None,
                     rootfinder: str = "newton", rootfinder_options: dict | None = None,
                     periods: int = 1) -> LimitCycle:
    """Periodic orbit from a warm start or from a simulation started at ``(x0, mode)``.

    With neither, the model's ``initial_state`` is used: for the VHOP a drop
    from 0.1 m, which reaches the hopping orbit. ``tol`` is the largest
    shooting residual accepted; ``integrator_options`` go to CVODES,
    ``rootfinder`` (a CasADi plugin name) and ``rootfinder_options`` to the
    Newton solve (see :meth:`Shooting.solve`). ``periods = P`` looks for an
    orbit that closes after ``P`` clock periods (mode sequence and guess from
    the last ``P`` periods of the simulation; a ``guess`` brings its own).
    """
    if not (isinstance(periods, (int, np.integer)) and periods >= 1):
        raise ValueError(f"periods={periods!r} must be an integer >= 1")
    period = None  # an autonomous orbit's period guess
    if guess is not None:
        modes, states = guess.modes, guess.segment_states
        times = np.array([t for _, t in guess.events])
        periods = guess.periods
        period = guess.period if model.autonomous else None
    else:
        if x0 is None:
            if model.initial_state is None:
                raise ValueError(f"model {model.name!r} has no initial_state: give x0 and mode")
            x0, mode = model.initial_state
        if model.autonomous:
            modes, states, times, period = own_time_guess(model, x0, mode, n_periods=n_periods,
                                                          periods=int(periods))
        else:
            modes, states, times = guess_from_simulation(model, x0, mode, n_periods=n_periods,
                                                         periods=int(periods))
    return Shooting(model, modes, integrator_options=integrator_options, periods=periods).solve(
        states, times, tol=tol, rootfinder=rootfinder, rootfinder_options=rootfinder_options,
        period=period)


def output_deviation(lc: LimitCycle, traj) -> np.ndarray:
    """``y(t) = C x(t) - C x_lc(t)`` of a trajectory on a uniform grid (m for the VHOP)."""
    return traj.x @ lc.model.output_row - lc.output_reference(traj.t)
