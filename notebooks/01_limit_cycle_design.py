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

from validation import orbit_title, plot_orbit, plot_sweep
from vhop_casadi import VhopParams, find_limit_cycle, orbit_report, sweep, vhop_model

QUICK = os.environ.get("VHOP_QUICK") == "1"

# %%
lc = find_limit_cycle(vhop_model(VhopParams()))
report = orbit_report(lc)
print(report["orbit"], "residual", report["residual"])
for e in report["events"]:
    print(f"{e['kind']:>10s} at t = {e['time']:.6f} s (phase {e['phase']:.4f})")
print("Floquet multipliers:", np.round([complex(*m) for m in report["floquet_multipliers"]], 5))

# %%
plot_orbit(lc.trajectory(2e4), title=orbit_title(lc))
plt.show()

# %% [markdown]
# Continuing the orbit along `a`: below some pumping magnitude the drop no
# longer reaches a hopping orbit and only the stance-only orbit is left.

# %%
values = np.linspace(60, 90, 3 if QUICK else 7)
result = sweep(VhopParams(), "a", values)
rows = result["rows"]
for r in rows:
    print(f"a = {r['value']:5.1f} N: {r['orbit']:<12s} spectral radius {r.get('spectral_radius', float('nan')):.4f}")
print("bifurcations:", result["bifurcations"])
plot_sweep(rows, "a (N)", bifurcations=result["bifurcations"])
plt.show()
