# %% [markdown]
# # A hopper that keeps its own time
#
# The paper's hopper is driven by a clock: `a cos(wp t)`. Many robots restart their
# controller's phase at every touchdown instead, `a cos(wp (t - t_td) + phi_td)`. Their
# orbit is autonomous (SPEC 14): a shift along it persists, one Floquet multiplier is 1,
# and an input moves the phase for good. This notebook builds that hopper, finds its orbit
# with the period unknown, computes its phase response curve (checked against simulated
# impulses), and the model-based HTF with the marginal mode as poles on the imaginary axis,
# whose sinusoid predictions it checks against the simulator.

# %%
import os

import matplotlib.pyplot as plt
import numpy as np

from estimation import e_rms, periodic_part_removed
from validation import sinusoid_test, theory_htf
from validation.prc_plot import plot_prc
from vhop_casadi import Simulator, VhopParams, find_limit_cycle, phase_response, stability, vhop_model

QUICK = os.environ.get("VHOP_QUICK") == "1"

# %% [markdown]
# ## The orbit and its multipliers
#
# `phi_td` defaults to the touchdown phase of the clock-driven orbit, so the orbit is that
# one; its cycle is cut at touchdown (`t = 0` just after it) and its period is one more
# unknown of the shooting.

# %%
params = VhopParams(clock="touchdown")
own = find_limit_cycle(vhop_model(params))
clocked = find_limit_cycle(vhop_model())
st = stability(own)
print(f"period {own.period:.12f} s (the clock's {clocked.period:g} s), events {own.events}")
print("multipliers:", ", ".join(f"{m:.6f}" for m in st.nontrivial_multipliers))
print(f"trivial multiplier {st.trivial_multiplier:.10f}; clock-driven: "
      + ", ".join(f"{m:.6f}" for m in stability(clocked).multipliers))

# %% [markdown]
# ## The phase response curve
#
# `Z(t)`, the left eigenvector of the multiplier 1 carried back by the adjoint with the
# saltation matrices, normalised `Z^T f = 1`; times the input's direction it is the
# asymptotic time advance per N s of force impulse. The check: impulses of +-1e-3 N s given
# to the simulator, the advance of the 15th touchdown after them.

# %%
prc = phase_response(own, 400)
sim = Simulator(own.model, 4000.0)
B = np.asarray(own.model.mode("flight").flow(np.zeros(6), 1.0, [1, 0]), dtype=float).ravel() \
    - np.asarray(own.model.mode("flight").flow(np.zeros(6), 0.0, [1, 0]), dtype=float).ravel()
worst = 0.0
for i in range(10, 400, 40 if QUICK else 20):
    tau = prc.time_since_reset_s[i]
    x, mode = own.state_at(tau)
    b = B.copy() if mode == "flight" else B * np.array([0, 0, 1, 0, 0, 0])
    last = []
    for sign in (1, -1):
        tr = sim.simulate(x + sign * 1e-3 * b, mode, int(16 * own.period * 4000), t0=tau)
        last.append(tr.event_times("touchdown")[14])
    fd = (last[1] - last[0]) / 2e-3
    worst = max(worst, abs(fd - prc.phase_shift_s_per_Ns[i]))
scale = np.max(np.abs(prc.phase_shift_s_per_Ns))
print(f"phase response: largest {scale:.5f} s per N s; simulated impulses within "
      f"{100 * worst / scale:.2e} % of it")
ax = plot_prc(prc, own)
plt.show()

# %% [markdown]
# An impulse in mid-flight moves nothing: the leg's force acts between body and toe and
# leaves their common flight, and the drive restarts at the next touchdown anyway. One in
# stance, or in the last 40 ms before touchdown (the toe's ringing), does.
#
# ## The model-based HTF, with its marginal mode
#
# The phase's part of `G_k` is `sum_l c_(k-l) b_l / (j w - j (k - l) wp)`: poles at every
# `w = m wp`, kept exactly (`htf.marginal`); the grid holds the rest. A sinusoid's steady
# state holds a constant phase offset set by how the test started: the `T`-periodic part
# that both outputs lose before they are compared.

# %%
htf = theory_htf(own, 21 if QUICK else 31, band_hz=5.0, df_hz=0.005)
print(f"b_0 = {htf.marginal.b[len(htf.marginal.b) // 2].real:.2e} s per N s: a constant force "
      "leaves the period as it is")
for f in (0.2, 0.5, 1.0):
    r = sinusoid_test(htf, f, params=params)
    print(f"{f:g} Hz sinusoid: E_rms = {r.e_rms_percent:.3f} % (the T-periodic part left out)")

# %% [markdown]
# The same record predicted in time: `HTF.predict` integrates the phase from the start
# (on the orbit), so it also predicts the phase offset the start leaves.

# %%
test = sinusoid_test(htf, 1.0, params=params)  # the simulated record and its window
t, u, y, (a, b) = test.t, test.u, test.y, test.window
yhat = htf.predict(np.asarray(u), fs=1000.0)
ia, n = int(round(a * 1000)), int(round((b - a) * 1000))
print(f"1 Hz record predicted in time: E_rms = {e_rms(y[ia:ia + n], yhat[ia:ia + n]):.3f} % "
      f"with the offset, {e_rms(periodic_part_removed(y[ia:ia + n], 330), periodic_part_removed(yhat[ia:ia + n], 330)):.3f} % without")
fig, ax = plt.subplots(figsize=(8, 3))
ax.plot(t[ia:ia + 2000], 1e3 * y[ia:ia + 2000], label="simulated")
ax.plot(t[ia:ia + 2000], 1e3 * yhat[ia:ia + 2000], "--", label="HTF with its marginal mode")
ax.set_xlabel("t (s)")
ax.set_ylabel("h - h_lc (mm)")
ax.legend()
plt.show()

# %% [markdown]
# ## Identified through the phase
#
# A robot's log of this hopper: the 440 s multisine of `vhop excite`, the raw height (the
# orbit in it) and a `contact` column, here with an unmeasured force disturbance (process
# noise: 1 mN rms, low-passed at 5 Hz) that moves the phase as a random walk.
# `estimate_through_phase` (what `vhop identify --data rec.csv --clock touchdown` runs)
# reads the phase from the touchdowns, refines it cycle by cycle, re-times the record by it
# and estimates the transverse deviation and the phase rate; their sum is the
# linearisation's HTF, its `b_l` the phase response from the data.

# %%
import scipy.signal  # noqa: E402

from estimation import Record  # noqa: E402
from estimation.excitation import make_excitation  # noqa: E402
from estimation.own_phase import (estimate_through_phase, phase_statement,  # noqa: E402
                                  touchdowns_from_contact)
from validation.vhop_data import hopping_orbit, vhop_response  # noqa: E402

ex = make_excitation("multisine", period=params.period, fs=1000.0, duration_s=440.0)
b_lp, a_lp = scipy.signal.butter(2, 5.0, fs=1000.0)
w = scipy.signal.lfilter(b_lp, a_lp, np.random.default_rng(7).normal(size=len(ex.u)))
model, _ = hopping_orbit(params)
for level in (0.0, 1e-3):
    _, traj = vhop_response(ex.u + level / np.std(w) * w, fs=1000.0, params=params)
    contact = (traj.mode == traj.mode_names.index("stance")).astype(int)
    rec = Record(traj.t, ex.u, traj.x @ model.output_row, params.period)  # u as measured
    ident, info = estimate_through_phase(rec, 21, touchdowns=touchdowns_from_contact(traj.t, contact))
    b1 = ident.marginal.b[len(ident.marginal.b) // 2 + 1]
    b1_model = htf.marginal.b[len(htf.marginal.b) // 2 + 1]
    errs = [sinusoid_test(ident, f, params=params).e_rms_percent for f in (0.2, 0.5, 1.0)]
    print(phase_statement(info))
    print(f"process noise {1e3 * level:g} mN rms: phase moved {1e3 * info.phase_range_s:.2f} ms; "
          f"b_1 = {b1:.4f}, {100 * abs(b1 / b1_model - 1):.1f} % from the model's; identified "
          "E_rms " + " / ".join(f"{e:.2f}" for e in errs) + " % at 0.2 / 0.5 / 1 Hz")

# %% [markdown]
# The disturbance's random walk of the phase has its power at low frequencies (it grows as
# `1 / f^2`), where the phase's own response to the input is smallest: it costs the 0.2 Hz
# prediction most. The same disturbance on the clock-driven hopper (no random walk, but its
# lightly damped mode near 0.67 Hz) costs 4.2 / 20 / 3.8 %.
