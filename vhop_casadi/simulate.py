"""Event-accurate simulation of a :class:`~vhop_casadi.hybrid.HybridModel`.

The input ``uc`` is given on the output grid ``t_n = t0 + n / fs`` and is
linearly interpolated between samples (first-order hold); a callable is
sampled on that grid first. Events are located inside a sample interval to
better than 1e-12 s and applied there; the trajectory is reported on the grid.

Modes whose flow is affine in ``(x, uc, c)`` (the VHOP's are) are propagated
exactly: the state, the clock and the interpolated input form one linear
system whose matrix exponential gives each step, and a chunk of steps runs as
one compiled CasADi ``mapaccum``. Other modes fall back to a CasADi CVODES
integrator, one call per sample interval (slower, same interface).

When every mode, guard and reset is affine, the whole event loop runs in C
(:mod:`vhop_casadi.compiled`, built once per machine; the Python loop where
no C compiler is found, with a warning).
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Callable, Literal, Union, get_args

import casadi as ca
import numpy as np
import scipy.linalg
import scipy.optimize

from .compiled import NA_MAX, ZENO, CompiledLoop, event_loop
from .hybrid import HybridModel, affine_guard, affine_mode, affine_reset
from .integrators import segment_integrator

Method = Literal["auto", "exact", "integrator"]
METHODS = get_args(Method)
Loop = Literal["auto", "compiled", "python"]
LOOPS = get_args(Loop)

InputLike = Union[None, Callable, np.ndarray]


@dataclass(frozen=True)
class Event:
    """A transition that fired: its kind, time (s) and the state around it."""

    kind: str
    time: float
    state_before: np.ndarray
    state_after: np.ndarray


@dataclass
class Trajectory:
    """A simulated trajectory on a uniform grid.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Sample times (s).
    x : ndarray, shape (n, n_x)
        States at the samples.
    mode : ndarray of int, shape (n,)
        Index into ``mode_names`` of the mode active at each sample.
    uc : ndarray, shape (n,)
        The input samples used.
    events : list of Event
    mode_names : list of str
    state_names : tuple of str
    """

    t: np.ndarray
    x: np.ndarray
    mode: np.ndarray
    uc: np.ndarray
    events: list
    mode_names: list
    state_names: tuple
    final_mode: str = ""

    @property
    def fs(self) -> float:
        return 1.0 / (self.t[1] - self.t[0]) if len(self.t) > 1 else float("nan")

    def state(self, name: str) -> np.ndarray:
        return self.x[:, list(self.state_names).index(name)]

    def event_times(self, kind: str | None = None) -> np.ndarray:
        return np.array([e.time for e in self.events if kind is None or e.kind == kind])

    def __repr__(self):
        return (f"Trajectory(n={len(self.t)}, t=[{self.t[0]:.4g}, {self.t[-1]:.4g}] s, "
                f"events={len(self.events)}, final_mode={self.final_mode!r})")


class ZenoError(RuntimeError):
    """Too many events in one period; ``partial`` holds the trajectory so far."""

    def __init__(self, message, partial=None):
        super().__init__(message)
        self.partial = partial

    @classmethod
    def after(cls, n_recent: int, te: float, max_events_per_period: int, t_done: float, partial):
        """The error for ``n_recent`` events within the period ending at ``te`` (s), the
        trajectory ``partial`` valid up to ``t_done`` (s)."""
        return cls(f"{n_recent} events within one period ending at t={te:.6f} s "
                   f"(max_events_per_period={max_events_per_period}): chattering "
                   f"or Zeno behaviour; the trajectory up to t={t_done:.6f} s is in .partial",
                   partial)


class _AffinePropagator:
    """Exact propagation of one affine mode on a grid of step ``h``."""

    def __init__(self, model: HybridModel, mode_name: str, h: float, chunk: int):
        aff = affine_mode(model.mode(mode_name), model.n_x)
        n = model.n_x
        self.n = n
        # zeta = [x, c, s, 1, v, sigma]: v is the interpolated input, sigma its slope.
        Ab = aff.clock_input_matrix(model.omega_p)
        self.Abar = Ab
        E = scipy.linalg.expm(Ab * h)
        self.h = h
        self.E = E
        Ezz = E[:n + 3, :n + 3]
        self.E_v = E[:n + 3, n + 3]
        self.E_s = E[:n + 3, n + 4]
        z = ca.SX.sym("z", n + 3)
        w = ca.SX.sym("w", n + 3)
        step = ca.Function("step", [z, w], [ca.mtimes(ca.sparsify(ca.DM(Ezz)), z) + w])
        self.chunk = chunk
        self._run = step.mapaccum("chunk", chunk).expand()
        self.guards = {}
        for tr in model.transitions_from(mode_name):
            ag = affine_guard(tr, n)
            if ag is None:
                raise ValueError(f"guard of {tr.kind!r} is not affine although its mode is")
            L = np.concatenate([ag.g_x, ag.g_c, [ag.g0, ag.g_u, 0.0]])
            self.guards[tr.kind] = L
        # rows L Abar^j / j!, j < 32: a guard's Taylor coefficients at zeta are one product
        self._guard_series = {}
        for kind, L in self.guards.items():
            rows = [L]
            for j in range(1, 32):
                rows.append(rows[-1] @ Ab / j)
            self._guard_series[kind] = np.array(rows)
        self.guard_kinds = tuple(self.guards)
        self.model = model

    def _zeta(self, x, t, u_a, sigma):
        c, s = self.model.clock(t)
        return np.concatenate([x, [c, s, 1.0, u_a, sigma]])

    def run(self, x, t, u):
        """States at ``t + h, ..., t + m h`` for input samples ``u[0..m]``."""
        m = len(u) - 1
        sigma = np.diff(u) / self.h
        c, s = self.model.clock(t)
        z = np.concatenate([x, [c, s, 1.0]])
        W = np.zeros((self.n + 3, self.chunk))
        W[:, :m] = self.E_v[:, None] * u[:-1] + self.E_s[:, None] * sigma
        Z = self._run(z, W).full()
        return Z[:self.n, :m].T

    def guard_values(self, kind, X, t, u):
        L = self.guards[kind]
        c, s = self.model.clock(t)
        n = self.n
        return X @ L[:n] + c * L[n] + s * L[n + 1] + L[n + 2] + u * L[n + 3]

    def partial(self, x, t, u_a, sigma, dt):
        zeta = self._zeta(x, t, u_a, sigma)
        return (scipy.linalg.expm(self.Abar * dt) @ zeta)[:self.n]

    def locate(self, kind, x, t, u_a, sigma, dt, lo=0.0):
        """Time ``tau`` in ``(lo, dt]`` where the guard reaches zero."""
        L = self.guards[kind]
        zeta = self._zeta(x, t, u_a, sigma)
        # Taylor coefficients of g(tau) = L expm(Abar tau) zeta.
        coef = self._guard_series[kind] @ zeta
        poly = np.polynomial.Polynomial(coef)
        if poly(dt) > 0:  # Taylor series not accurate enough here: use the exact map
            return scipy.optimize.brentq(
                lambda tau: L @ (scipy.linalg.expm(self.Abar * tau) @ zeta), lo, dt,
                xtol=1e-15, rtol=1e-15)
        tau = scipy.optimize.brentq(poly, lo, dt, xtol=1e-15, rtol=1e-15)
        # one Newton step on the exact map removes any truncation error of the series
        ze = scipy.linalg.expm(self.Abar * tau) @ zeta
        slope = L @ (self.Abar @ ze)
        if slope != 0.0:
            tau = min(max(tau - (L @ ze) / slope, lo), dt)
        return tau


class _IntegratorPropagator:
    """Propagation of a general mode with CVODES, one call per interval."""

    def __init__(self, model: HybridModel, mode_name: str, h: float, tol: float = 1e-11,
                 options: dict | None = None):
        n = model.n_x
        self._F = segment_integrator(model, mode_name, tol=tol, options=options)
        self.n = n
        self.h = h
        self.model = model
        self.guard_fns = {tr.kind: tr.guard for tr in model.transitions_from(mode_name)}
        self.guard_kinds = tuple(self.guard_fns)

    def partial(self, x, t, u_a, sigma, dt):
        if dt <= 0:
            return np.array(x, dtype=float)
        return self._F(x0=x, p=[t, dt, u_a, sigma])["xf"].full().ravel()

    def run(self, x, t, u):
        m = len(u) - 1
        out = np.empty((m, self.n))
        for i in range(m):
            x = self.partial(x, t + i * self.h, u[i], (u[i + 1] - u[i]) / self.h, self.h)
            out[i] = x
        return out

    def guard_values(self, kind, X, t, u):
        c = self.model.clock(t)
        g = self.guard_fns[kind].map(len(t))(X.T, u[None, :], c)
        return np.asarray(g).ravel()

    def _guard_after(self, kind, x, t, u_a, sigma, tau):
        xe = self.partial(x, t, u_a, sigma, tau)
        return self.guard_values(kind, xe[None, :], np.array([t + tau]),
                                 np.array([u_a + sigma * tau]))[0]

    def locate(self, kind, x, t, u_a, sigma, dt, lo=0.0):
        return scipy.optimize.brentq(
            lambda tau: self._guard_after(kind, x, t, u_a, sigma, tau), lo, dt,
            xtol=1e-13, rtol=1e-15)


def _sample_input(uc: InputLike, t: np.ndarray) -> np.ndarray:
    if uc is None:
        return np.zeros_like(t)
    if callable(uc):
        u = np.asarray(uc(t), dtype=float)
        if u.shape != t.shape:
            raise ValueError(f"uc(t) returned shape {u.shape}, expected {t.shape}")
    else:
        u = np.asarray(uc, dtype=float)
        if u.shape != t.shape:
            raise ValueError(f"uc has {u.shape} samples, the grid has {t.shape}")
    if not np.all(np.isfinite(u)):
        raise ValueError("uc contains NaN or inf")
    return u


class Simulator:
    """Event-accurate simulator of a hybrid model on a uniform output grid.

    Parameters
    ----------
    model : HybridModel
    fs : float
        Output (and input) sample rate (Hz).
    method : {"auto", "exact", "integrator"}
        ``"exact"`` needs every mode affine; ``"auto"`` uses it where possible.
    max_events_per_period : int
        More events than this within one clock period raise :class:`ZenoError`.
    integrator_options : dict, optional
        CVODES options for the modes that are integrated (``abstol``,
        ``reltol`` default 1e-11; see :func:`~vhop_casadi.integrators.segment_integrator`).
    loop : {"auto", "compiled", "python"}
        The event loop: ``"compiled"`` needs every mode, guard and reset
        affine and a C compiler; ``"auto"`` uses it where it can, else the
        Python loop (the reference it is tested against).
    """

    def __init__(self, model: HybridModel, fs: float = 1000.0, *, method: Method = "auto",
                 max_events_per_period: int = 8, chunk: int | None = None,
                 integrator_options: dict | None = None, loop: Loop = "auto"):
        if not (np.isfinite(fs) and fs > 0):
            raise ValueError(f"fs={fs} must be > 0 (Hz)")
        if method not in METHODS:
            raise ValueError(f"method={method!r} must be one of {METHODS}")
        if loop not in LOOPS:
            raise ValueError(f"loop={loop!r} must be one of {LOOPS}")
        if max_events_per_period < 1:
            raise ValueError(f"max_events_per_period={max_events_per_period} must be >= 1")
        self.model = model
        self.fs = float(fs)
        self.h = 1.0 / self.fs
        self.max_events_per_period = int(max_events_per_period)
        chunk = chunk or max(16, int(np.ceil(0.5 * model.period * self.fs)))
        self.props = {}
        for m in model.modes:
            affine = affine_mode(m, model.n_x) is not None
            if method == "exact" and not affine:
                raise ValueError(f"mode {m.name!r} is not affine; use method='auto'")
            if affine and method != "integrator":
                self.props[m.name] = _AffinePropagator(model, m.name, self.h, chunk)
            else:
                self.props[m.name] = _IntegratorPropagator(model, m.name, self.h,
                                                            options=integrator_options)
        self.chunk = chunk
        self.loop = loop
        self._compiled = None  # built at the first simulate (many simulators never run)
        if loop == "compiled":
            self.compiled_loop()

    def compiled_loop(self):
        """The C event loop for this model, or None where the Python loop runs (refused
        with the reason when ``loop="compiled"``)."""
        if self.loop == "python":
            return None
        if self._compiled is not None:
            return self._compiled or None
        why = None
        resets = {tr.kind: affine_reset(tr, self.model.n_x) for tr in self.model.transitions}
        if not all(isinstance(p, _AffinePropagator) for p in self.props.values()):
            why = "a mode is not affine (or method='integrator')"
        elif any(r is None for r in resets.values()):
            why = "a reset is not affine"
        elif self.model.n_x + 5 > NA_MAX:
            why = f"n_x={self.model.n_x} is above the C loop's {NA_MAX - 5}"
        elif event_loop() is None:
            why = "no C compiler could build it"
        if why is not None:
            if self.loop == "compiled":
                raise ValueError(f"loop='compiled' is not available: {why}")
            self._compiled = False
            return None
        self._compiled = CompiledLoop(self.model, self.props, resets)
        return self._compiled

    @staticmethod
    def _probe(prop, kind, x, ta, ua, sigma, dt, n_probe: int = 16):
        """Start of the first sub-interval on which the guard is positive, or None."""
        taus = dt * np.arange(1, n_probe + 1) / n_probe
        X = np.array([prop.partial(x, ta, ua, sigma, tau) for tau in taus])
        g = prop.guard_values(kind, X, ta + taus, ua + sigma * taus)
        pos = np.nonzero(g > 0)[0]
        if pos.size == 0 or not np.any(g[pos[0]:] <= 0):
            return None
        return float(taus[pos[0]])

    @staticmethod
    def _first_crossing(prop, x, Xc, t, u):
        """Index (1-based, in ``Xc``) of the first sample past a guard crossing, or None."""
        first = None
        for kind in prop.guard_kinds:
            g = prop.guard_values(kind, np.vstack([x, Xc]), t, u)
            hits = np.nonzero((g[:-1] > 0) & (g[1:] <= 0))[0]
            if hits.size and (first is None or hits[0] + 1 < first):
                first = int(hits[0]) + 1
        return first

    def _resolve_interval(self, mode, x, ta, ua, sigma, events, recent, partial_traj):
        """Events within one sample interval from ``(x, ta)``: the mode and state at its end.

        Appends each event to ``events``; raises ZenoError when more than
        ``max_events_per_period`` fall within one clock period.
        """
        model = self.model
        dt = self.h
        t_start = ta
        while True:
            prop = self.props[mode]
            x_end = prop.partial(x, ta, ua, sigma, dt)
            best = None
            for tr in model.transitions_from(mode):
                g = prop.guard_values(tr.kind, np.vstack([x, x_end]),
                                      np.array([ta, ta + dt]), np.array([ua, ua + sigma * dt]))
                lo = 0.0
                if g[0] <= 0 and g[1] <= 0:
                    # Just reset onto this guard (g = 0): a crossing can
                    # still follow within the interval (a short bounce).
                    lo = self._probe(prop, tr.kind, x, ta, ua, sigma, dt)
                    if lo is None:
                        continue
                elif not (g[0] > 0 and g[1] <= 0):
                    continue
                tau = prop.locate(tr.kind, x, ta, ua, sigma, dt, lo)
                if best is None or tau < best[0]:
                    best = (tau, tr)
            if best is None:
                return mode, x_end
            tau, tr = best
            x_minus = prop.partial(x, ta, ua, sigma, tau)
            x_plus = tr.reset(x_minus).full().ravel()
            te = ta + tau
            events.append(Event(tr.kind, te, x_minus, x_plus))
            recent.append(te)
            while recent and recent[0] < te - model.period:
                recent.popleft()
            if len(recent) > self.max_events_per_period:
                raise ZenoError.after(len(recent), te, self.max_events_per_period, t_start,
                                      partial_traj())
            mode = tr.target
            x = x_plus
            ua = ua + sigma * tau
            ta = te
            dt = dt - tau

    def simulate(self, x0, mode: str, n_samples: int, uc: InputLike = None, *,
                 t0: float = 0.0) -> Trajectory:
        """Simulate ``n_samples`` samples from state ``x0`` in ``mode`` at time ``t0`` (s).

        Parameters
        ----------
        x0 : array_like, shape (n_x,)
        mode : str
            Mode active at ``t0``.
        n_samples : int
            Number of output samples, the first at ``t0``.
        uc : None, callable or ndarray
            Identification input (N): zero, a function of time (sampled on the
            grid) or samples on the grid; linearly interpolated between samples.
        """
        model = self.model
        x = np.asarray(x0, dtype=float).copy()
        if x.shape != (model.n_x,):
            raise ValueError(f"x0 has shape {x.shape}, expected ({model.n_x},)")
        model.mode(mode)
        n_samples = int(n_samples)
        if n_samples < 1:
            raise ValueError(f"n_samples={n_samples} must be >= 1")
        t = t0 + np.arange(n_samples) * self.h
        u = _sample_input(uc, t)
        if self.compiled_loop() is not None:
            return self._simulate_compiled(x, mode, t, u)
        X = np.empty((n_samples, model.n_x))
        modes = np.empty(n_samples, dtype=np.int8)
        X[0] = x
        modes[0] = model.mode_index(mode)
        events: list = []
        recent = deque()
        k = 0

        def partial_traj():
            return Trajectory(t[:k + 1], X[:k + 1], modes[:k + 1], u[:k + 1], events,
                              model.mode_names, model.state_names, mode)

        while k < n_samples - 1:
            prop = self.props[mode]
            m = min(self.chunk, n_samples - 1 - k)
            Xc = prop.run(x, t[k], u[k:k + m + 1])
            first = self._first_crossing(prop, x, Xc, t[k:k + m + 1], u[k:k + m + 1])
            if first is None:
                X[k + 1:k + m + 1] = Xc
                modes[k + 1:k + m + 1] = model.mode_index(mode)
                x = Xc[-1]
                k += m
                continue
            X[k + 1:k + first] = Xc[:first - 1]
            modes[k + 1:k + first] = model.mode_index(mode)
            k += first - 1
            x = Xc[first - 2] if first >= 2 else x
            mode, x = self._resolve_interval(mode, x, t[k], u[k], (u[k + 1] - u[k]) / self.h,
                                             events, recent, partial_traj)
            k += 1
            X[k] = x
            modes[k] = model.mode_index(mode)
        return Trajectory(t, X, modes, u, events, model.mode_names, model.state_names, mode)

    def _simulate_compiled(self, x, mode, t, u):
        model = self.model
        status, X, modes, evs, k = self._compiled.run(x, model.mode_index(mode), u, self.h,
                                                     float(t[0]), self.max_events_per_period)
        events = [Event(kind, te, xm, xp) for kind, te, xm, xp in evs]
        final = model.mode_names[modes[k]]
        if status == ZENO:
            te = events[-1].time
            recent = sum(e.time >= te - model.period for e in events)
            raise ZenoError.after(recent, te, self.max_events_per_period, t[k],
                                  Trajectory(t[:k + 1], X[:k + 1], modes[:k + 1], u[:k + 1],
                                             events, model.mode_names, model.state_names, final))
        return Trajectory(t, X, modes, u, events, model.mode_names, model.state_names, final)
