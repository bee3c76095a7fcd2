"""Records from the simulated VHOP: the model side of an experiment.

The system sits on its limit cycle at ``t = 0`` (cycle phase 0), the input
``uc`` is applied from there, and the output is ``y = h - h_lc``, with
``h_lc`` recorded as the paper does: the same simulation with ``uc = 0``.
Against the shooting orbit instead, the simulator's own orbit differs by
~1e-11 m, which is 1e-8 of the response to an input of 1e-3 N.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from estimation.record import Record
from vhop_casadi import Simulator, VhopParams, vhop_model
from vhop_casadi.limit_cycle import find_limit_cycle


@lru_cache(maxsize=8)
def hopping_orbit(params: VhopParams):
    """``(model, limit cycle)`` of the VHOP with ``params``, from a drop (cached).

    Raises ValueError when the drop does not settle on a hopping orbit.
    """
    model = vhop_model(params)
    lc = find_limit_cycle(model)
    if lc.orbit != "hopping":
        raise ValueError(f"the VHOP with {params} has no hopping orbit (found {lc.orbit})")
    return model, lc


def vhop_response(u, *, fs: float, params: VhopParams | None = None):
    """Simulate the VHOP from its limit cycle under input samples ``u`` at ``fs`` (Hz).

    Returns ``(y, trajectory)`` with ``y = h - h_lc`` (m).
    """
    params = VhopParams() if params is None else params
    model, lc = hopping_orbit(params)
    x0, mode = lc.state_at(0.0)
    sim = Simulator(model, fs)
    traj = sim.simulate(x0, mode, len(u), np.asarray(u, dtype=float))
    h_lc = _reference(params, float(fs), len(u))
    return traj.x @ model.output_row - h_lc, traj


_REFERENCES: dict = {}


def _reference(params, fs, n):
    """``h_lc``, the first ``n`` samples of the simulation with ``uc = 0`` (read-only).

    One simulation per ``(params, fs)``, grown by doubling: a shorter one is
    a prefix of a longer (the simulator is deterministic; checked bit for bit),
    so the tests of a sweep, each of its own length, share it.
    """
    h = _REFERENCES.get((params, fs))
    if h is None or len(h) < n:
        model, lc = hopping_orbit(params)
        x0, mode = lc.state_at(0.0)
        m = n if h is None else max(n, 2 * len(h))
        h = Simulator(model, fs).simulate(x0, mode, m).x @ model.output_row
        h.setflags(write=False)
        if len(_REFERENCES) >= 4:
            _REFERENCES.pop(next(iter(_REFERENCES)))
        _REFERENCES[(params, fs)] = h
    return h[:n]


def vhop_record(u, *, fs: float, params: VhopParams | None = None, metadata=None) -> Record:
    """A :class:`~estimation.record.Record` of the VHOP's response to ``u``."""
    params = VhopParams() if params is None else params
    y, traj = vhop_response(u, fs=fs, params=params)
    meta = {"source": "vhop simulation", "params": params.to_dict(), "n_events": len(traj.events)}
    meta.update(metadata or {})
    return Record(traj.t, traj.uc, y, params.period, meta)
