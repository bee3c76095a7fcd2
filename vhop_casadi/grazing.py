"""How far a periodic orbit of a hybrid model is from grazing.

An orbit grazes when one of its events stops being transversal (the guard
reaches zero with zero rate), when an arc between two events shrinks to
nothing, or when a guard touches zero inside an arc without crossing it (an
event about to appear: the bouncing ball brushing the table, the VHOP's toe
dipping to the ground in flight). Past a grazing the orbit of the same mode
sequence either does not exist or is virtual (a guard crossed without its
event).

Arcs are taken around the cycle: arc ``j`` runs from event ``j`` to event
``j + 1`` (the last one through ``t = P T``, where the orbit's cut at phase 0
is not an event). An orbit that keeps its own time is cut at an event: its cycle's events
(:attr:`~vhop_casadi.limit_cycle.LimitCycle.cycle_events`) end with that one, at ``T``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .limit_cycle import LimitCycle
from .linearize import guard_rate
from .simulate import ZenoError


@dataclass(frozen=True)
class EventMargins:
    """An orbit's distances from grazing.

    Attributes
    ----------
    kinds : tuple of str
        The orbit's event kinds, in order.
    crossing_rates : ndarray, shape (K,)
        ``dg/dt`` of each event's guard just before it (negative when transversal).
    durations : ndarray, shape (K,)
        Length of each arc (s), arc ``j`` from event ``j`` to the next.
    interior_minima : ndarray, shape (K,)
        Per arc, the smallest interior local minimum of a guard leaving its
        mode, over that guard's range on the arc (+inf where none has one);
        zero when a guard touches zero inside the arc, -1 for a virtual orbit.
    """

    kinds: tuple
    crossing_rates: np.ndarray
    durations: np.ndarray
    interior_minima: np.ndarray

    def _aligned(self, reference: "EventMargins") -> int:
        """The shift ``r`` with ``reference``'s event ``j - r`` this orbit's event ``j``: an
        event that moved through the cut at phase 0 rotates the sequence."""
        K = len(self.kinds)
        shifts = [r for r in range(K) if tuple(np.roll(reference.kinds, r)) == self.kinds]
        if len(reference.kinds) != K or not shifts:
            raise ValueError(f"events {self.kinds} are not a rotation of {reference.kinds}")
        return min(shifts, key=lambda r: np.max(np.abs(np.log(
            np.abs(self.durations / np.roll(reference.durations, r))))))

    def relative(self, reference: "EventMargins") -> dict:
        """Each margin relative to ``reference`` (an orbit of the same cycle of events): 1 at
        the reference, 0 at a grazing, negative past one."""
        r = self._aligned(reference)
        return {"crossing": self.crossing_rates / np.roll(reference.crossing_rates, r),
                "duration": self.durations / np.roll(reference.durations, r),
                "interior": self.interior_minima}

    def margin(self, reference: "EventMargins") -> float:
        """The smallest of :meth:`relative` (+inf for an orbit without events)."""
        rel = self.relative(reference)
        return float(min((np.min(r) for r in rel.values() if len(r)), default=np.inf))

    def nearest(self, reference: "EventMargins", lc: LimitCycle) -> str:
        """In words, the grazing :meth:`margin` is nearest to on ``lc``."""
        rel = self.relative(reference)
        what = min(rel, key=lambda k: np.min(rel[k]))
        j = int(np.argmin(rel[what]))
        kind, t = lc.cycle_events[j]
        if what == "crossing":
            return f"the {kind} at t = {t:.6g} s has zero crossing speed"
        mode = lc.modes[(j + 1) % len(lc.modes)]
        if what == "duration":
            return f"the {mode} phase after the {kind} shrinks to nothing"
        return f"a guard touches zero inside the {mode} phase after the {kind}"


def same_cycle(a: LimitCycle, b: LimitCycle) -> bool:
    """Whether orbits ``a`` and ``b`` have the same cycle of events, up to where phase 0 cuts
    it."""
    ka, kb = [k for k, _ in a.events], [k for k, _ in b.events]
    return len(ka) == len(kb) and any(ka[r:] + ka[:r] == kb for r in range(max(len(ka), 1)))


def event_margins(lc: LimitCycle, samples_per_period: int = 400) -> EventMargins:
    """:class:`EventMargins` of ``lc``; the guards inside arcs are sampled at
    ``samples_per_period`` points per clock period."""
    model = lc.model
    events = lc.cycle_events
    K = len(events)
    times = np.array([t for _, t in events])
    kinds = tuple(k for k, _ in events)
    n_modes = len(lc.modes)
    rates = np.array([guard_rate(model, model.transition_between(lc.modes[j], lc.modes[(j + 1) % n_modes]),
                                 t, xm)
                      for j, (t, xm) in enumerate(zip(times, lc.pre_event_states))])
    durations = np.diff(np.concatenate([times, times[:1] + lc.period]))
    interior = np.full(K, np.inf)
    try:
        traj = lc.trajectory(samples_per_period / model.period)
    except ZenoError:
        traj = None
    inner = (kinds[:-1] if model.autonomous else kinds)  # the closing event is at the grid's end
    if traj is None or tuple(e.kind for e in traj.events if e.time < lc.period * (1 - 1e-9)) != inner:
        # the simulation fires an event the orbit crosses without: a virtual orbit
        return EventMargins(kinds, rates, durations, np.full(K, -1.0))
    # arc of each sample: the last event before it (samples before the first event close
    # the last arc)
    arc = (np.searchsorted(times, traj.t, side="right") - 1) % max(K, 1)
    for j in range(K):
        inside = (arc == j) & ~np.isin(traj.t, times) & (traj.t < lc.period)
        # samples of the last arc after the cut come first: put them in time order
        order = np.argsort(np.where(traj.t[inside] < times[j], traj.t[inside] + lc.period,
                                    traj.t[inside]), kind="stable")
        X, t = traj.x[inside][order], traj.t[inside][order]
        if len(t) < 3:
            continue
        for tr in model.transitions_from(lc.modes[(j + 1) % n_modes]):
            g = np.asarray(tr.guard.map(len(t))(X.T, 0.0, model.clock(t)), dtype=float).ravel()
            minima = (g[1:-1] < g[:-2]) & (g[1:-1] <= g[2:])
            if minima.any() and np.ptp(g) > 0:
                interior[j] = min(interior[j], float(np.min(g[1:-1][minima]) / np.ptp(g)))
    return EventMargins(kinds, rates, durations, interior)
