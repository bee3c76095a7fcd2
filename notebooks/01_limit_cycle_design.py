# %% [markdown]
# # Limit-cycle design for the vertical hopper
#
# Find the VHOP's hopping orbit by multiple shooting, check its stability from
# the monodromy (Floquet multipliers with saltation matrices), and see how the
# orbit changes with the pumping magnitude `a`.

# %%
import os

import matplotlib.pyplot as plt
import numpy as np

from validation import design_map, orbit_title, plot_curve, plot_map, plot_orbit, plot_sweep
from vhop_casadi import (VhopParams, continue_bifurcation, find_limit_cycle, orbit_report, sweep,
                         vhop_model)

QUICK = os.environ.get("VHOP_QUICK") == "1"

# %%
lc = find_limit_cycle(vhop_model(VhopParams()))
report = orbit_report(lc)
print(report.orbit, "residual", report.residual)
for e in report.events:
    print(f"{e['kind']:>10s} at t = {e['time']:.6f} s (phase {e['phase']:.4f})")
print("Floquet multipliers:", np.round(report.floquet_multipliers, 5))

# %%
plot_orbit(lc.trajectory(2e4), title=orbit_title(lc))
plt.show()

# %% [markdown]
# Continuing the orbit down in `a` (`sweep` is `continue_orbit` on the VHOP
# family): the hopping orbit goes on down to 34.2 N, where its slow multiplier
# pair turns real and one multiplier reaches +1. It meets an unstable orbit
# and both vanish: a fold, past which the hopper comes to rest in stance. A
# drop finds the rest state already from 50 N down, so between 34.2 and 50 N
# rest and hopping coexist (`vhop limit-cycle` warns about such attractors).
# Upwards the orbit period-doubles at 189.95 N (`vhop limit-cycle --sweep
# a=30:300:28`), and `vhop limit-cycle --map` draws the regions over two
# parameters.

# %%
values = np.linspace(90, 60, 3) if QUICK else np.linspace(70, 30, 9)
result = sweep(VhopParams(), "a", values)
rows = result.rows
for r in rows:
    rho = float("nan") if r.spectral_radius is None else r.spectral_radius
    print(f"a = {r.value:5.1f} N: {r.orbit:<12s} spectral radius {rho:.4f}")
for b in result.bifurcations:
    print(f"{b.kind} at a = {b.value:.3f} N, multiplier {b.multiplier:.4f}; "
          f"beyond it: {b.beyond or '-'}")
plot_sweep(rows, "a (N)", bifurcations=result.bifurcations)
plt.show()

# %% [markdown]
# Beyond the fold the sweep goes round it (pseudo-arclength) and follows the
# unstable orbit back up in `a`: those rows carry `branch` 1 and a real
# multiplier above 1.
#
# Over two parameters, the design map shows what a drop settles on at each
# point (the non-periodic motions split by their largest Lyapunov exponent
# into chaotic and longer period), and the period-doubling curve, followed
# from the doubling at 189.96 N along the period, lies on the boundary of the
# stable period-1 region (`vhop limit-cycle --map a=150:250:11
# period=0.30:0.36:7 --curve period-doubling --at a=190 --plot map.png`).

# %%
for r in rows:
    if r.branch:
        print(f"beyond the fold: a = {r.value:5.1f} N, spectral radius {r.spectral_radius:.4f}")
a_values = [170.0, 230.0] if QUICK else np.linspace(150, 250, 11)
periods = [0.32, 0.34] if QUICK else np.linspace(0.30, 0.36, 7)
design = design_map(VhopParams(), "a", a_values, "period", periods)
curve = continue_bifurcation(lambda a, T: vhop_model(VhopParams(a=a, period=T)),
                             "period-doubling", (190.0, 0.33), periods)
for p in curve.points:
    print(f"period-doubling at T = {p.value2:.3f} s: a = {p.value:.4f} N, multiplier "
          f"{p.multiplier.real:.10f}")
ax = plot_map(design)
plot_curve(curve, "a", "period", ax=ax, on_map=True)
plt.show()
