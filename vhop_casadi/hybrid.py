"""Generic description of a clock-driven hybrid system in CasADi.

A hybrid model is a set of modes, each with a smooth flow, and a set of
transitions, each with a guard and a reset. Every function takes the state
``x``, the identification input ``uc`` and the clock ``c = [cos(wp t),
sin(wp t)]``: the system is driven by a clock of period ``T`` and has no other
explicit time dependence, so that it is time periodic with period ``T``.

Conventions
-----------
- ``flow(x, uc, c) -> xdot`` for each mode.
- ``guard(x, uc, c) -> scalar``: a transition fires when its guard crosses zero
  from positive to non-positive while its source mode is active.
- ``reset(x) -> x+``: the state just after the transition.
- ``output(x) -> y``: the measured scalar output, linear in ``x``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np



class ParameterError(ValueError):
    """A model parameter outside the model's domain (a negative mass, a table amplitude too
    small for an orbit). A continuation takes it as the end of its family, where any other
    error is a defect and is raised."""


@dataclass(frozen=True)
class Mode:
    """One smooth phase of a hybrid system.

    Parameters
    ----------
    name : str
        Mode name, e.g. ``"stance"``.
    flow : casadi.Function
        ``(x, uc, c) -> xdot``.
    pinned : tuple of int
        Indices of states held at zero by a constraint in this mode (the
        VHOP's toe in stance). Perturbations of them are removed by the
        constraint, so stability analysis projects them out.
    """

    name: str
    flow: ca.Function
    pinned: tuple = ()


@dataclass(frozen=True)
class Transition:
    """A discrete transition between two modes.

    Parameters
    ----------
    kind : str
        Event name reported by the simulator, e.g. ``"liftoff"``.
    source, target : str
        Mode names before and after the event.
    guard : casadi.Function
        ``(x, uc, c) -> g``; fires when ``g`` crosses zero from ``> 0`` to ``<= 0``.
    reset : casadi.Function
        ``x -> x+``.
    """

    kind: str
    source: str
    target: str
    guard: ca.Function
    reset: ca.Function


@dataclass(frozen=True)
class AffineMode:
    """Affine structure of a flow, ``xdot = A x + b_u uc + B_c c + f0``.

    All arrays are numeric (numpy). Obtained by :func:`affine_structure`.
    """

    A: np.ndarray
    b_u: np.ndarray
    B_c: np.ndarray
    f0: np.ndarray

    def clock_input_matrix(self, omega_p: float) -> np.ndarray:
        """``M`` with ``zeta' = M zeta`` for ``zeta = [x, cos(wp t), sin(wp t), 1, v, sigma]``:
        the flow with the clock (``wp = omega_p``, rad/s) and a linear input ``v`` of slope
        ``sigma`` as states, a linear time-invariant system (n_x + 5 square)."""
        n = len(self.f0)
        M = np.zeros((n + 5, n + 5))
        M[:n, :n] = self.A
        M[:n, n:n + 2] = self.B_c
        M[:n, n + 2] = self.f0
        M[:n, n + 3] = self.b_u
        M[n, n + 1], M[n + 1, n] = -omega_p, omega_p
        M[n + 3, n + 4] = 1.0
        return M


@dataclass(frozen=True)
class AffineGuard:
    """Affine structure of a guard, ``g = g_x . x + g_u uc + g_c . c + g0``."""

    g_x: np.ndarray
    g_u: float
    g_c: np.ndarray
    g0: float


@dataclass(frozen=True)
class HybridModel:
    """A clock-driven hybrid dynamical system.

    Parameters
    ----------
    name : str
        Model name.
    state_names : tuple of str
        Names of the state components; ``n_x`` is derived from it.
    modes : tuple of Mode
    transitions : tuple of Transition
    output : casadi.Function
        ``x -> y``, linear in ``x``.
    period : float
        Clock period ``T`` (s); ``omega_p = 2 pi / T`` (rad/s).
    initial_state : (array_like, str), optional
        ``(x0, mode)`` a search for the orbit starts from when none is given
        (for the VHOP, a drop from 0.1 m).
    metadata : dict
        Free-form description (parameters); nothing reads it.
    clock_reset : str or None
        None for a clock-driven model. Otherwise the kind of the transition that restarts
        the drive's phase (a model that keeps its own time, :func:`~vhop_casadi.own_time.own_time`):
        the model is autonomous, ``period`` is its orbit's period (a guess until the orbit is
        found), and its orbits are cut at that transition (``t = 0`` just after it).
    """

    name: str
    state_names: tuple
    modes: tuple
    transitions: tuple
    output: ca.Function
    period: float
    initial_state: tuple | None = None
    metadata: dict = field(default_factory=dict)
    clock_reset: str | None = None

    def __post_init__(self):
        names = [m.name for m in self.modes]
        if len(set(names)) != len(names):
            raise ValueError(f"mode names must be unique, got {names}")
        for tr in self.transitions:
            for end in (tr.source, tr.target):
                if end not in names:
                    raise ValueError(
                        f"transition {tr.kind!r} refers to unknown mode {end!r}; modes are {names}")
        if not self.period > 0:
            raise ValueError(f"period={self.period} must be > 0 (s)")
        kinds = [tr.kind for tr in self.transitions]
        if self.clock_reset is not None and self.clock_reset not in kinds:
            raise ValueError(f"clock_reset={self.clock_reset!r} must be a transition's kind, one of {kinds}")
        if self.initial_state is not None:
            x0, mode = self.initial_state
            x0 = np.asarray(x0, dtype=float)
            if x0.shape != (self.n_x,) or mode not in names:
                raise ValueError(f"initial_state must be (x0 of {self.n_x} values, a mode of {names}), "
                                 f"got x0 of shape {x0.shape} and mode {mode!r}")
            object.__setattr__(self, "initial_state", (x0, mode))

    @property
    def n_x(self) -> int:
        return len(self.state_names)

    @property
    def omega_p(self) -> float:
        """Clock angular frequency (rad/s)."""
        return 2.0 * np.pi / self.period

    @property
    def autonomous(self) -> bool:
        """Whether the model keeps its own time (``clock_reset`` is set)."""
        return self.clock_reset is not None

    @property
    def mode_names(self) -> list:
        return [m.name for m in self.modes]

    def mode(self, name: str) -> Mode:
        for m in self.modes:
            if m.name == name:
                return m
        raise KeyError(f"unknown mode {name!r}; modes are {self.mode_names}")

    def mode_index(self, name: str) -> int:
        return self.mode_names.index(self.mode(name).name)

    def transitions_from(self, mode_name: str) -> list:
        return [tr for tr in self.transitions if tr.source == mode_name]

    def transition_between(self, source: str, target: str) -> Transition:
        """The transition from mode ``source`` to mode ``target``."""
        for tr in self.transitions_from(source):
            if tr.target == target:
                return tr
        raise ValueError(f"no transition from mode {source!r} to {target!r}")

    def transition(self, kind: str) -> Transition:
        for tr in self.transitions:
            if tr.kind == kind:
                return tr
        raise KeyError(f"unknown transition {kind!r}")

    def clock(self, t):
        """Clock vector ``[cos(wp t), sin(wp t)]`` at time(s) ``t`` (s)."""
        if isinstance(t, (float, int, np.floating)):  # the simulator's many scalar calls
            wt = self.omega_p * float(t)
            return np.array([math.cos(wt), math.sin(wt)])
        wt = self.omega_p * np.asarray(t, dtype=float)
        return np.stack([np.cos(wt), np.sin(wt)])

    def clock_rate(self, t):
        """Time derivative of the clock vector at time ``t`` (1/s)."""
        wt = self.omega_p * float(t)
        return self.omega_p * np.array([-np.sin(wt), np.cos(wt)])

    @property
    def output_row(self) -> np.ndarray:
        """Row vector ``C`` with ``y = C x``."""
        x = ca.SX.sym("x", self.n_x)
        C = ca.jacobian(self.output(x), x)
        if ca.depends_on(C, x):
            raise ValueError("the output must be linear in the state")
        return np.asarray(ca.evalf(C), dtype=float).ravel()


def symbols(n_x):
    """CasADi symbols ``(x, uc, c)`` of a model with ``n_x`` states: the arguments of every
    flow and guard."""
    return ca.SX.sym("x", n_x), ca.SX.sym("uc"), ca.SX.sym("c", 2)


def _constant(expr, syms):
    return not any(ca.depends_on(expr, s) for s in syms)


def affine_structure(fn: ca.Function, n_x: int):
    """Split ``fn(x, uc, c)`` into its affine parts, or return None.

    Parameters
    ----------
    fn : casadi.Function
        A flow or guard of a :class:`HybridModel`.
    n_x : int
        State dimension.

    Returns
    -------
    tuple of numpy arrays ``(J_x, J_u, J_c, f0)`` or None
        None when ``fn`` is not affine in ``(x, uc, c)``.
    """
    x, uc, c = symbols(n_x)
    return _affine_parts(fn(x, uc, c), (x, uc, c))


def _affine_parts(expr, syms):
    """``(J_1, ..., J_n, f0)``, numeric, with ``expr = sum_i J_i s_i + f0``, or None when
    ``expr`` is not affine in the symbols ``syms``."""
    jacs = [ca.jacobian(expr, s) for s in syms]
    if not all(_constant(J, syms) for J in jacs):
        return None
    zero = ca.DM.zeros(sum(s.numel() for s in syms))
    f0 = ca.substitute(expr, ca.vertcat(*syms), zero)
    return (*(np.asarray(ca.evalf(J), dtype=float) for J in jacs),
            np.asarray(ca.evalf(f0), dtype=float).ravel())


def affine_mode(mode: Mode, n_x: int):
    """:class:`AffineMode` of a mode's flow, or None when it is not affine."""
    parts = affine_structure(mode.flow, n_x)
    if parts is None:
        return None
    J_x, J_u, J_c, f0 = parts
    return AffineMode(A=J_x, b_u=J_u.ravel(), B_c=J_c, f0=f0)


def affine_reset(tr: Transition, n_x: int):
    """``(R, r)`` with ``tr.reset(x) = R x + r``, or None when the reset is not affine."""
    x = ca.SX.sym("x", n_x)
    return _affine_parts(tr.reset(x), (x,))


def affine_guard(tr: Transition, n_x: int):
    """:class:`AffineGuard` of a transition's guard, or None when not affine."""
    parts = affine_structure(tr.guard, n_x)
    if parts is None:
        return None
    J_x, J_u, J_c, g0 = parts
    return AffineGuard(g_x=J_x.ravel(), g_u=float(J_u.ravel()[0]), g_c=J_c.ravel(), g0=float(g0[0]))
