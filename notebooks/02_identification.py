# %% [markdown]
# # Identifying the HTF from phase-shifted chirps
#
# Simulate the VHOP on its limit cycle under 21 concatenated chirps, estimate
# the harmonic transfer functions by the regularised quadratic program, and
# compare them with the model-based HTF of the linearised hybrid system.

# %%
import os

import matplotlib.pyplot as plt
import numpy as np

from estimation import chirp_train
from validation import (IdentConfig, compare_htfs, hopping_orbit, identify, plot_comparison,
                        sinusoid_test, theory_htf)
from vhop_casadi import VhopParams

QUICK = os.environ.get("VHOP_QUICK") == "1"
DURATION = 6.0 if QUICK else 20.0

# %%
train = chirp_train(period=0.33, f1_hz=5.0, layout="jump-free", duration_s=DURATION)
print(f"{train.duration_s:.1f} s, copies start at phases", np.round(train.phases[:5] * 21, 6), "/ 21 ...")
plt.plot(train.t[:3000], train.u[:3000])
plt.xlabel("time (s)")
plt.ylabel("uc (N)")
plt.show()

# %%
cfg = IdentConfig(layout="jump-free", duration_s=DURATION, n_harmonics=11 if QUICK else 21)
htf, info, record = identify(cfg)
print(htf, "\nalpha", info.alpha, "band", info.band_hz, "Hz, grid", round(info.df_hz, 5), "Hz")
htf.plot(harmonics=[-1, 0, 1, 2])
plt.show()

# %%
_, lc = hopping_orbit(VhopParams())
theory = theory_htf(lc, cfg.n_harmonics, band_hz=5.0, df_hz=0.02 if QUICK else 0.005)
cmp_ = compare_htfs(htf, theory, band_hz=5.0)
for row in cmp_.per_harmonic:
    if abs(row.k) <= 3:
        print(f"k = {row.k:+d}: median relative error {100 * row.median_relative_error:.2f} %")
plot_comparison(htf, theory, band_hz=5.0)
plt.show()

# %%
r = sinusoid_test(htf, 1.0)
print(f"1 Hz sinusoid: E_rms = {r.e_rms_percent:.2f} %")
r.plot()
plt.show()
