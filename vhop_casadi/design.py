"""Limit-cycle design for the VHOP: one orbit with its stability, and sweeps.

These are the functions behind ``vhop limit-cycle``; they return typed
results whose ``to_dict()`` gives plain JSON, so results can be printed,
saved or sent between processes.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from .continuation import Continuation, continue_orbit, multiplier_pairs
from .limit_cycle import LimitCycle, find_limit_cycle
from .stability import Stability, stability
from .simulate import Simulator
from .vhop import VhopParams, drop_state, vhop_model, with_touchdown_phase

PARAM_NAMES = tuple(f.name for f in dataclasses.fields(VhopParams)
                    if f.name not in ("liftoff_guard", "clock"))


@dataclass
class SettledMotion:
    """What a simulation settles on (:func:`settled_motion`).

    Attributes
    ----------
    orbit : str
        ``"hopping"`` or ``"<mode>-only"`` (at rest in that mode).
    periods : int or None
        The smallest number of clock periods after which the apexes repeat
        (1 .. ``max_periods``); None for a longer period or chaos.
    apex_heights : list of float
        The apexes (m) of the last periods (one per period of the motion).
    clearances : list of float
        The drop clearances (m) that settle on it (:func:`coexisting_attractors`).
    """

    orbit: str
    periods: int | None
    apex_heights: list
    clearances: list = field(default_factory=list)

    def to_dict(self) -> dict:
        out = {"orbit": self.orbit, "periods": self.periods, "apex_heights": list(self.apex_heights)}
        if self.clearances:
            out["clearances"] = list(self.clearances)
        return out


@dataclass
class OrbitReport:
    """An orbit with its Floquet multipliers, as ``vhop limit-cycle`` reports it.

    Attributes
    ----------
    period : float
        Clock period T (s).
    periods : int
        Clock periods after which the orbit closes.
    state0 : numpy.ndarray
        State at phase 0.
    mode0 : str
        Mode at phase 0.
    events : list of dict
        ``{"kind", "time" (s), "phase" (clock periods, in [0, periods))}`` per event.
    orbit : str
        ``"hopping"`` or ``"<mode>-only"``.
    residual : float
        Shooting residual.
    apex_heights : list of float
        Body apex height (m) in each clock period.
    floquet_multipliers : numpy.ndarray
        Complex Floquet multipliers.
    spectral_radius : float
        Largest ``|multiplier|`` leaving out the trivial one.
    stable : bool
        Whether the spectral radius is below 1.
    attractors : list of SettledMotion
        The motions drops from several heights settle on, when asked for.
    trivial_multiplier : complex or None
        Of a hopper that keeps its own time, the trivial multiplier 1 (a shift along the
        orbit), as computed; it is not among ``floquet_multipliers`` nor in the verdict.
    lyapunov : float or None
        The largest Lyapunov exponent (1/s) of the motion a drop settles on,
        when asked for.
    """

    period: float
    periods: int
    state0: np.ndarray
    mode0: str
    events: list
    orbit: str
    residual: float
    apex_heights: list
    floquet_multipliers: np.ndarray
    spectral_radius: float
    stable: bool
    attractors: list = field(default_factory=list)
    lyapunov: float | None = None
    trivial_multiplier: complex | None = None

    @property
    def apex_height(self) -> float:
        """The highest apex (m)."""
        return max(self.apex_heights)

    def to_dict(self) -> dict:
        out = {"period": self.period, "periods": self.periods, "state0": np.asarray(self.state0).tolist(),
               "mode0": self.mode0, "events": self.events, "orbit": self.orbit,
               "residual": self.residual, "apex_heights": list(self.apex_heights),
               "apex_height": self.apex_height,
               "floquet_multipliers": multiplier_pairs(self.floquet_multipliers),
               "spectral_radius": self.spectral_radius, "stable": self.stable}
        if self.attractors:
            out["attractors"] = [a.to_dict() for a in self.attractors]
        if self.lyapunov is not None:
            out["lyapunov"] = self.lyapunov
        if self.trivial_multiplier is not None:
            out["trivial_multiplier"] = multiplier_pairs([self.trivial_multiplier])[0]
        return out


def orbit_report(lc: LimitCycle, st: Stability | None = None) -> OrbitReport:
    """An orbit with its Floquet multipliers (``st``, computed if not given)."""
    st = stability(lc) if st is None else st
    s = lc.summary()
    return OrbitReport(s["period"], s["periods"], np.asarray(s["state0"]), s["mode0"], s["events"],
                       s["orbit"], s["residual"], lc.apex_heights(),
                       np.asarray(st.nontrivial_multipliers), st.spectral_radius, bool(st.stable),
                       trivial_multiplier=st.trivial_multiplier)


def design(params: VhopParams, periods: int = 1) -> tuple:
    """Find the orbit of ``params`` (closing after ``periods`` clock periods) from the default
    drop; ``(LimitCycle, OrbitReport)``."""
    lc = find_limit_cycle(vhop_model(params), periods=periods)
    return lc, orbit_report(lc)


def sweep(base: VhopParams, name: str, values, periods: int = 1) -> Continuation:
    """Continue the VHOP's hopping orbit along parameter ``name`` over ``values``.

    :func:`~vhop_casadi.continuation.continue_orbit` on the family
    ``value -> vhop_model(base with name = value)``, starting on the orbit of
    ``periods`` clock periods; past a period-doubling it follows the doubled one, and
    round a fold (pseudo-arclength) it follows the branch beyond back over the values.
    Each hopping row's ``report`` is its :class:`OrbitReport`.
    """
    return continue_orbit(vhop_family(base, name), values, periods=periods, report=orbit_report,
                          method="arclength")


def vhop_family(base: VhopParams, name: str):
    """``value -> vhop_model(base with name = value)``: the VHOP's one-parameter family (a
    hopper that keeps its own time keeps its base's touchdown phase)."""
    base = with_touchdown_phase(base)

    def family(v):
        return vhop_model(dataclasses.replace(base, **{name: float(v)}))
    return family


def settled_motion(model, x0, mode: str, *, n_periods: int = 80, samples_per_period: int = 200,
                   max_periods: int = 4, tol: float = 2e-3) -> SettledMotion:
    """What a simulation from ``(x0, mode)`` settles on after ``n_periods`` clock periods.

    ``periods`` is the smallest of 1, 2, .., ``max_periods`` with which the apexes of
    the last ``2 max_periods`` periods repeat to ``tol`` (m); None when none does
    (a longer period, or no orbit at all yet). A model that keeps its own time counts its
    periods from one restart of its drive to the next.
    """
    sim = Simulator(model, samples_per_period / model.period)
    traj = sim.simulate(x0, mode, n_periods * samples_per_period + 1)
    t_last = (n_periods - 2 * max_periods) * model.period
    if not [e for e in traj.events if e.time >= t_last]:
        return SettledMotion(f"{traj.final_mode}-only", 1, [float(traj.x[-1] @ model.output_row)])
    y = traj.x @ model.output_row
    if model.autonomous:  # its cycles run from one restart of its drive to the next
        restarts = traj.event_times(model.clock_reset)
        cycle = np.searchsorted(restarts, traj.t, side="right") - 1
        last = int(cycle[-1])  # the cycle still running at the end is left out
        if last < 2 * max_periods:
            return SettledMotion("hopping", None, [float(y.max())])
        first = last - 2 * max_periods
    else:
        cycle = (traj.t // model.period).astype(int)
        first, last = n_periods - 2 * max_periods, n_periods
    apex = np.array([y[cycle == c].max() for c in range(first, last)])
    for P in range(1, max_periods + 1):
        if np.all(np.abs(apex[P:] - apex[:-P]) < tol):
            return SettledMotion("hopping", P, apex[-P:].tolist())
    return SettledMotion("hopping", None, apex.tolist())


CHAOS_EXPONENT = 0.05  # 1/s: a motion with no period up to 4 and an exponent above this is chaotic


def motion_label(motion: SettledMotion, exponent: float | None = None) -> str:
    """``"rest"``, ``"period P"``, ``"chaotic"`` or ``"longer period"`` for a settled motion
    (``exponent``: its largest Lyapunov exponent, 1/s, where it has no period up to 4)."""
    if motion.orbit != "hopping":
        return "rest"
    if motion.periods is not None:
        return f"period {motion.periods}"
    return "chaotic" if exponent is not None and exponent > CHAOS_EXPONENT else "longer period"


def coexisting_attractors(params: VhopParams, clearances=(0.02, 0.1, 0.3)) -> list:
    """The distinct motions drops from toe ``clearances`` (m) settle on.

    Returns a list of :class:`SettledMotion`, one per distinct motion (apexes
    compared to 1 mm; motions with no period up to 4, chaotic or longer, count
    as one), each with the ``clearances`` that reach it; more than one entry
    means coexisting attractors.
    """
    model = vhop_model(params)
    found = []
    for c in clearances:
        m = settled_motion(model, drop_state(params, c), "flight")
        for f in found:
            same_kind = (f.orbit, f.periods) == (m.orbit, m.periods)
            if same_kind and (m.periods is None or np.allclose(
                    sorted(f.apex_heights), sorted(m.apex_heights), atol=1e-3)):
                f.clearances.append(c)
                break
        else:
            m.clearances.append(c)
            found.append(m)
    return found


