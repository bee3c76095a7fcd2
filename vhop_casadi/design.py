"""Limit-cycle design for the VHOP: one orbit with its stability, and sweeps.

These are the functions behind ``vhop limit-cycle``; they return plain data
(dicts of floats and lists) so results can be printed, saved as JSON or sent
between processes.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .continuation import continue_orbit
from .limit_cycle import LimitCycle, find_limit_cycle
from .stability import Stability, stability
from .simulate import Simulator
from .vhop import VhopParams, drop_state, vhop_model

PARAM_NAMES = tuple(f.name for f in dataclasses.fields(VhopParams) if f.name != "liftoff_guard")


def orbit_report(lc: LimitCycle, st: Stability | None = None) -> dict:
    """Summary of an orbit with its Floquet multipliers (``st``, computed if not given), as
    plain JSON types."""
    st = stability(lc) if st is None else st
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


def sweep(base: VhopParams, name: str, values, periods: int = 1) -> dict:
    """Continue the VHOP's hopping orbit along parameter ``name`` over ``values``.

    :func:`~vhop_casadi.continuation.continue_orbit` on the family
    ``value -> vhop_model(base with name = value)``, starting on the orbit of
    ``periods`` clock periods; past a period-doubling it follows the doubled one. Returns ``{"rows",
    "bifurcations"}``: a row has ``value``, ``hopping``, ``periods``,
    ``orbit``, ``residual`` and, where an orbit is found, the
    :func:`orbit_report` keys; a bifurcation has ``kind``, ``value``,
    ``multiplier`` and ``periods``.
    """
    return continue_orbit(vhop_family(base, name), values, periods=periods, report=orbit_report)


def vhop_family(base: VhopParams, name: str):
    """``value -> vhop_model(base with name = value)``: the VHOP's one-parameter family."""
    def family(v):
        return vhop_model(dataclasses.replace(base, **{name: float(v)}))
    return family


def settled_motion(model, x0, mode: str, *, n_periods: int = 80, samples_per_period: int = 200,
                   max_periods: int = 4, tol: float = 2e-3) -> dict:
    """What a simulation from ``(x0, mode)`` settles on after ``n_periods`` clock periods.

    Returns ``{"orbit": "hopping" | "<mode>-only", "periods": P, "apex_heights": [...]}``:
    ``P`` is the smallest of 1, 2, .., ``max_periods`` with which the apexes of the
    last ``2 max_periods`` periods repeat to ``tol`` (m); None when none does
    (a longer period, or no orbit at all yet).
    """
    sim = Simulator(model, samples_per_period / model.period)
    traj = sim.simulate(x0, mode, n_periods * samples_per_period + 1)
    t_last = (n_periods - 2 * max_periods) * model.period
    if not [e for e in traj.events if e.time >= t_last]:
        return {"orbit": f"{traj.final_mode}-only", "periods": 1,
                "apex_heights": [float(traj.x[-1] @ model.output_row)]}
    y = traj.x @ model.output_row
    cycle = (traj.t // model.period).astype(int)
    apex = np.array([y[cycle == c].max() for c in range(n_periods - 2 * max_periods, n_periods)])
    for P in range(1, max_periods + 1):
        if np.all(np.abs(apex[P:] - apex[:-P]) < tol):
            return {"orbit": "hopping", "periods": P, "apex_heights": apex[-P:].tolist()}
    return {"orbit": "hopping", "periods": None, "apex_heights": apex.tolist()}


def coexisting_attractors(params: VhopParams, clearances=(0.02, 0.1, 0.3)) -> list:
    """The distinct motions drops from toe ``clearances`` (m) settle on.

    Returns a list of ``{"orbit", "periods", "apex_heights", "clearances"}``,
    one per distinct motion (apexes compared to 1 mm; motions with no period
    up to 4, chaotic or longer, count as one); more than one entry means
    coexisting attractors.
    """
    model = vhop_model(params)
    found = []
    for c in clearances:
        m = settled_motion(model, drop_state(params, c), "flight")
        for f in found:
            same_kind = (f["orbit"], f["periods"]) == (m["orbit"], m["periods"])
            if same_kind and (m["periods"] is None or np.allclose(
                    sorted(f["apex_heights"]), sorted(m["apex_heights"]), atol=1e-3)):
                f["clearances"].append(c)
                break
        else:
            found.append({**m, "clearances": [c]})
    return found



def map_line(task: dict) -> list:
    """One line of a design map (:func:`validation.sweeps.design_map`): ``name`` over
    ``values`` at fixed ``name2 = value2`` (``task`` holds these and ``base``, a
    :class:`VhopParams` as a dict). For each value, what a drop from 0.1 m settles on and the
    period-1 orbit continued along the line; module level, so a process pool can run it."""
    base = dataclasses.replace(VhopParams(**task["base"]), **{task["name2"]: task["value2"]})
    name, values = task["name"], task["values"]
    models = {}

    def family(v):  # each value's model built once, for the continuation and the drop
        if v not in models:
            models[v] = vhop_family(base, name)(v)
        return models[v]

    line = continue_orbit(family, values, report=orbit_report, switch_branches=False,
                          locate=False)["rows"]
    points = []
    for v, row in zip(values, line):
        settled = settled_motion(family(v), drop_state(dataclasses.replace(base, **{name: v})),
                                 "flight")
        points.append({name: v, task["name2"]: task["value2"], "orbit": settled["orbit"],
                       "periods": settled["periods"], "apex_height": max(settled["apex_heights"]),
                       "stable": row.get("stable"), "spectral_radius": row.get("spectral_radius"),
                       "period1_orbit": row.get("orbit"), "period1_apex_height": row.get("apex_height")})
    return points
