"""Limit-cycle design for the VHOP: one orbit with its stability, and sweeps.

These are the functions behind ``vhop limit-cycle``; they return plain data
(dicts of floats and lists) so results can be printed, saved as JSON or sent
between processes.
"""
from __future__ import annotations

import dataclasses

from .limit_cycle import LimitCycle, LimitCycleError, find_limit_cycle
from .stability import stability
from .vhop import VhopParams, vhop_model

PARAM_NAMES = tuple(f.name for f in dataclasses.fields(VhopParams) if f.name != "liftoff_guard")


def orbit_report(lc: LimitCycle) -> dict:
    """Summary of an orbit with its Floquet multipliers, as plain JSON types."""
    st = stability(lc)
    out = lc.summary()
    out["apex_heights"] = lc.apex_heights()
    out["apex_height"] = max(out["apex_heights"])
    out["floquet_multipliers"] = [[float(m.real), float(m.imag)] for m in st.multipliers]
    out["spectral_radius"] = st.spectral_radius
    out["stable"] = bool(st.stable)
    return out


def design(params: VhopParams, periods: int = 1) -> tuple:
    """Find the orbit of ``params`` (closing after ``periods`` clock periods) from the default
    drop; ``(LimitCycle, report)``."""
    lc = find_limit_cycle(vhop_model(params), periods=periods)
    return lc, orbit_report(lc)


def sweep(base: VhopParams, name: str, values) -> list:
    """Continue the hopping orbit along one parameter, warm-starting each solve.

    For each value: the multipliers and stability of the hopping orbit, or
    ``hopping = False`` where none is found (warm start failed, and a fresh
    start from a drop settles on an orbit without flight). Returns a list of
    dicts with keys ``value``, ``hopping``, ``orbit``, ``residual`` and, where
    found, the :func:`orbit_report` keys.
    """
    rows = []
    prev = None
    for v in values:
        params = dataclasses.replace(base, **{name: float(v)})
        model = vhop_model(params)
        row = {"value": float(v)}
        lc = None
        residual = float("nan")
        if prev is not None:
            try:
                lc = find_limit_cycle(model, guess=_rescaled(prev, model))
            except LimitCycleError as err:
                residual = err.residual
        if lc is None:
            try:
                lc = find_limit_cycle(model)
            except LimitCycleError as err:
                residual = err.residual
        if lc is None:
            row.update(hopping=False, orbit="not found", residual=residual)
            prev = None
        else:
            rep = orbit_report(lc)
            row.update(rep, hopping=rep["orbit"] == "hopping")
            prev = lc if row["hopping"] else None
        rows.append(row)
    return rows


def _rescaled(lc: LimitCycle, model) -> LimitCycle:
    """The orbit ``lc`` as a guess for ``model`` (event times scaled to its period)."""
    scale = model.period / lc.model.period
    return LimitCycle(model, lc.state0, lc.modes, [(k, t * scale) for k, t in lc.events],
                      lc.segment_states, lc.residual, lc.pre_event_states, lc.periods)
