"""Limit-cycle design for the VHOP: one orbit with its stability, and sweeps.

These are the functions behind ``vhop limit-cycle``; they return plain data
(dicts of floats and lists) so results can be printed, saved as JSON or sent
between processes.
"""
from __future__ import annotations

import dataclasses

from .continuation import continue_orbit
from .limit_cycle import LimitCycle, find_limit_cycle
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


def sweep(base: VhopParams, name: str, values) -> dict:
    """Continue the VHOP's hopping orbit along parameter ``name`` over ``values``.

    :func:`~vhop_casadi.continuation.continue_orbit` on the family
    ``value -> vhop_model(base with name = value)``. Returns ``{"rows",
    "bifurcations"}``: a row has ``value``, ``hopping``, ``periods``,
    ``orbit``, ``residual`` and, where an orbit is found, the
    :func:`orbit_report` keys; a bifurcation has ``kind``, ``value``,
    ``multiplier`` and ``periods``.
    """
    def family(v):
        return vhop_model(dataclasses.replace(base, **{name: float(v)}))

    return continue_orbit(family, values, report=orbit_report)
