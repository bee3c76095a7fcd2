"""Figures of limit-cycle design: a one-parameter sweep and a two-parameter design map."""
from __future__ import annotations

import numpy as np

from vhop_casadi.design import CHAOS_EXPONENT


def plot_sweep(rows, name: str, ax=None, bifurcations=()):
    """Spectral radius against the swept parameter; hopping points filled, bifurcations marked.

    ``rows``, ``bifurcations``: those of a :class:`~vhop_casadi.continuation.Continuation`.
    """
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(6, 4))
    v = np.array([r.value for r in rows])
    rho = np.array([np.nan if r.spectral_radius is None else r.spectral_radius for r in rows])
    hop = np.array([r.hopping for r in rows])
    ax.plot(v, rho, "-", color="0.6")
    ax.plot(v[hop], rho[hop], "o", color="tab:blue", label="hopping orbit")
    ax.plot(v[~hop], np.where(np.isfinite(rho[~hop]), rho[~hop], 1.0), "x", color="tab:red",
            label="no hopping orbit")
    ax.axhline(1.0, color="k", lw=0.8)
    for b in bifurcations:
        ax.axvline(b.value, color="tab:orange", ls="--", lw=1)
        ax.annotate(b.kind, (b.value, 1.0), rotation=90, fontsize=8, va="bottom",
                    ha="right", color="tab:orange")
    ax.set_xlabel(name)
    ax.set_ylabel("spectral radius of the monodromy")
    ax.legend()
    return ax


REGIONS = ("no hopping", "stable period 1", "stable period 1, a drop rests", "period 2",
           "longer period", "chaotic")
UNITS = {"M": "kg", "m": "kg", "k": "N/m", "d": "N s/m", "a": "N", "period": "s", "g": "m/s^2",
         "l0": "m"}


def map_region(point) -> int:
    """Index into ``REGIONS`` of a :class:`~validation.sweeps.MapPoint`: what a drop settles
    on, and where it comes to rest, whether a stable period-1 hop exists beside the rest state."""
    if point.orbit != "hopping":
        return 2 if point.stable and point.period1_orbit == "hopping" else 0
    if point.periods is None:
        return 5 if point.lyapunov is not None and point.lyapunov > CHAOS_EXPONENT else 4
    return {1: 1, 2: 3}.get(point.periods, 4)


def plot_map(result, ax=None):
    """Regions of a design map (:func:`validation.sweeps.design_map`) with apex-height
    contours (m): which pumping and period give a stable hop of which height."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import BoundaryNorm, ListedColormap

    if ax is None:
        _, ax = plt.subplots(figsize=(7, 5))
    n1, n2 = result.parameters
    v1 = sorted({p.value for p in result.points})
    v2 = sorted({p.value2 for p in result.points})
    region = np.zeros((len(v2), len(v1)))
    apex = np.full((len(v2), len(v1)), np.nan)
    for p in result.points:
        i, j = v2.index(p.value2), v1.index(p.value)
        region[i, j] = map_region(p)
        if region[i, j] in (1, 2) and p.period1_apex_height is not None:
            apex[i, j] = p.period1_apex_height
    colours = ["0.85", "tab:green", "yellowgreen", "tab:orange", "tab:blue", "tab:red"]
    ax.pcolormesh(v1, v2, region, cmap=ListedColormap(colours),
                  norm=BoundaryNorm(np.arange(-0.5, len(REGIONS)), len(REGIONS)), shading="nearest")
    if np.isfinite(apex).sum() >= 4:
        cs = ax.contour(v1, v2, apex, colors="k", linewidths=0.8)
        ax.clabel(cs, fmt="%.2f m", fontsize=7)
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in colours]
    ax.legend(handles, REGIONS, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1))
    ax.set_xlabel(f"{n1} ({UNITS.get(n1, '-')})")
    ax.set_ylabel(f"{n2} ({UNITS.get(n2, '-')})")
    ax.set_title("what a drop settles on; contours: apex height of the stable period-1 hop")
    return ax


def plot_basins(result, ax=None):
    """What each initial state of a basin map (:func:`validation.sweeps.basin_map`) settles
    on, one colour per label, over toe clearance (m) and velocity (m/s)."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import BoundaryNorm, ListedColormap

    if ax is None:
        _, ax = plt.subplots(figsize=(7, 5))
    toe = sorted({p.toe for p in result.points})
    vel = sorted({p.velocity for p in result.points})
    labels = sorted({p.label for p in result.points}, key=_label_order)
    grid = np.zeros((len(vel), len(toe)))
    for p in result.points:
        grid[vel.index(p.velocity), toe.index(p.toe)] = labels.index(p.label)
    palette = {"rest": "0.85", "period 1": "tab:green", "period 2": "tab:orange",
               "period 3": "tab:purple", "period 4": "tab:brown", "longer period": "tab:blue",
               "chaotic": "tab:red"}
    colours = [palette.get(lab, "k") for lab in labels]
    ax.pcolormesh(toe, vel, grid, cmap=ListedColormap(colours),
                  norm=BoundaryNorm(np.arange(-0.5, len(labels)), len(labels)), shading="nearest")
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in colours]
    ax.legend(handles, labels, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1))
    ax.set_xlabel("toe clearance of the drop (m)")
    ax.set_ylabel("initial velocity (m/s)")
    ax.set_title("what each initial state settles on")
    return ax


def _label_order(label: str):
    order = ["rest", "period 1", "period 2", "period 3", "period 4", "longer period", "chaotic"]
    return order.index(label) if label in order else len(order)


def plot_curve(curve, name: str, name2: str, ax=None, on_map: bool = False):
    """A bifurcation curve (:func:`vhop_casadi.bifurcation_curve.continue_bifurcation`):
    the located parameter ``name`` against ``name2``; ``on_map`` draws it over a design map
    (:func:`plot_map`: ``name`` across, ``name2`` up)."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(6, 4))
    x, y = [p.value for p in curve.points], [p.value2 for p in curve.points]
    if on_map:
        ax.plot(x, y, "w-", lw=2.5)
        ax.plot(x, y, "k--", lw=1.2)
        ax.annotate(f"{curve.kind} curve", (x[-1], y[-1]), fontsize=8, xytext=(4, 4),
                    textcoords="offset points")
        return ax
    ax.plot(y, x, "o-", label=curve.kind)
    ax.set_xlabel(f"{name2} ({UNITS.get(name2, '-')})")
    ax.set_ylabel(f"{name} ({UNITS.get(name, '-')})")
    ax.legend()
    return ax
