# %% [markdown]
# # Your own hybrid model: a ball bouncing on a vibrating table
#
# Everything in `vhop_casadi`, `estimation` and `validation` works on any
# `HybridModel`, not only the hopper. This notebook builds a second model from
# `Mode` and `Transition` alone, then runs the whole chain on it: orbit,
# stability, continuation with bifurcations, the model-based HTF and an
# identification from simulated chirps.
#
# The table moves as `s(t) = A sin(wp t)`; the state is relative to it,
# `x = [z, zd]`. In flight `zdd = -g + A wp^2 sin(wp t) + uc / m`; at an impact
# (`z` crosses zero downward) `zd <- -e zd`. Every function takes
# `(x, uc, c)` with the clock `c = [cos(wp t), sin(wp t)]`.
# (`vhop_casadi.ball_model` is the same model, built in.)

# %%
import os

import casadi as ca
import matplotlib.pyplot as plt
import numpy as np

from estimation import Record, chirp_train, e_rms, estimate_htf, sinusoid
from validation import compare_htfs, theory_htf
from vhop_casadi import (HybridModel, Mode, Simulator, Transition, continue_orbit,
                         find_limit_cycle, impact_phase, BallParams, output_deviation, stability,
                         symbols)

QUICK = os.environ.get("VHOP_QUICK") == "1"


def ball(A=0.08, e=0.5, T=0.5, g=9.81, m=1.0):
    x, uc, c = symbols(2)
    wp = 2 * np.pi / T
    args, names = [x, uc, c], ["x", "uc", "c"]
    flow = ca.Function("f", args, [ca.vertcat(x[1], -g + A * wp ** 2 * c[1] + uc / m)], names, ["xdot"])
    impact = Transition("impact", "flight", "flight",
                        ca.Function("g", args, [x[0]], names, ["g"]),
                        ca.Function("r", [x], [ca.vertcat(x[0], -e * x[1])], ["x"], ["x_plus"]))
    return HybridModel("ball", ("z", "zd"), (Mode("flight", flow),), (impact,),
                       ca.Function("y", [x], [x[0]]), T, initial_state=([0.5, 0.0], "flight"))


model = ball()

# %% [markdown]
# ## The orbit and its stability
#
# A drop from 0.5 m settles on the period-1 orbit: one impact per table
# period. Its impact phase has a closed form,
# `cos(phi) = (1 - e) g T / (2 (1 + e) A wp)`.

# %%
lc = find_limit_cycle(model)
st = stability(lc)
(kind, t_i), = lc.events
phi = 2 * np.pi * t_i / model.period
print(f"impact at t = {t_i:.9f} s: phase {phi:.12f} rad, closed form {impact_phase(BallParams()):.12f} rad")
print("Floquet multipliers:", np.round(st.multipliers, 6), "(|mu|^2 = e^2 = 0.25)")

traj = lc.trajectory(2000, n_periods=2)
plt.plot(traj.t, traj.state("z"))
plt.xlabel("t (s)")
plt.ylabel("height above the table z (m)")
plt.show()

# %% [markdown]
# ## Continuation in the table amplitude
#
# `continue_orbit` follows the orbit of `family(A)` and names what happens:
# upwards a period-doubling cascade, downwards the orbit meets its unstable
# twin (impact phase `-phi`) in a fold at `cos(phi) = 1`, where the ball also
# just brushes the table in flight (a grazing).

# %%
def family(A):
    return ball(A=A)


up = continue_orbit(family, np.linspace(0.08, 0.105, 6 if QUICK else 11), guess=lc)
down = continue_orbit(family, np.linspace(0.08, 0.06, 3 if QUICK else 5), guess=lc)
for b in up.bifurcations + down.bifurcations:
    print(f"A = {b.value:.6f} m: {b.kind} on the {b.periods}-period orbit,"
          f" multiplier {b.multiplier:.4f} {b.detail or ''}")
p = BallParams()
print(f"closed-form fold: A = {(1 - p.e) * p.g * p.period / (2 * (1 + p.e) * p.omega_p):.6f} m")
rows = [r for r in up.rows + down.rows if r.hopping]
plt.plot([r.value for r in rows], [r.spectral_radius for r in rows], "o")
plt.axhline(1, color="k", lw=0.8)
plt.xlabel("table amplitude A (m)")
plt.ylabel("spectral radius")
plt.show()

# %% [markdown]
# ## The model-based HTF, and how slowly it converges in `n_h`
#
# The output `y = z` is continuous on the orbit, but a perturbation moves the
# impact time, and the perturbed output `dy` jumps at the impact (the
# saltation matrix sends `dz` to `-e dz`). A jump makes the Fourier
# coefficients of the response decay like `1/k`, so truncating the HTF at
# `n_h` harmonics converges slowly. Measured: E_rms of the model-based
# HTF's prediction of a 1 Hz sinusoid response against simulation, 30.2 /
# 20.4 / 14.4 / 10.0 / 7.2 % at `n_h` = 5 / 11 / 21 / 41 / 81: down by
# `1/sqrt(2)` per doubling, the `1/sqrt(n_h)` of a jump (the VHOP, whose
# output perturbation is continuous, is at 0.05 % by `n_h` = 81).

# %%
fs = 1000.0
t = np.arange(int(60 * fs)) / fs
u_test = sinusoid(t, 1.0, amplitude=0.05)
sim = Simulator(model, fs)
x0, mode0 = lc.state_at(0.0)
y_test = output_deviation(lc, sim.simulate(x0, mode0, len(t), u_test))
window = t >= 20.0
for n_h in ((5, 21) if QUICK else (5, 11, 21, 41, 81)):
    G = theory_htf(lc, n_h, band_hz=2.0, df_hz=0.01)
    yhat = G.predict(u_test, fs=fs)
    print(f"n_h = {n_h:3d}: 1 Hz sinusoid: E_rms = {e_rms(y_test[window], yhat[window]):.2f} %")

# %% [markdown]
# ## Identification from simulated chirps
#
# Phase-shifted chirps up to 1.5 Hz, the response simulated, and the HTF
# estimated with the free-response term from the model's slow multipliers.
# With `n_h` = 21 the identified `G_k` agree with the model-based ones to
# about 1 % and its 1 Hz prediction (14.5 %) is as good as the truncated
# model-based HTF's (14.4 %): here truncation, not estimation, sets the error.

# %%
n_h = 11 if QUICK else 21
train = chirp_train(period=model.period, f1_hz=1.5, fs=fs, amplitude=0.05,
                    duration_s=10.0 if QUICK else 20.0, n_copies=7 if QUICK else 21)
traj = sim.simulate(x0, mode0, len(train.u), train.u)
rec = Record(traj.t, traj.uc, output_deviation(lc, traj), model.period, {"source": "ball"})
htf, info = estimate_htf(rec, n_h, alpha=1e-7, band_hz=2.5, floquet_multipliers=st.multipliers)
G_ref = theory_htf(lc, n_h, band_hz=1.5, df_hz=0.01)
for row in compare_htfs(htf, G_ref, band_hz=1.5).per_harmonic:
    if abs(row.k) <= 2:
        print(f"k = {row.k:+d}: median relative error {100 * row.median_relative_error:.2f} %")
yhat = htf.predict(u_test, fs=fs)
print(f"identified HTF, 1 Hz sinusoid: E_rms = {e_rms(y_test[window], yhat[window]):.2f} %")
ax = G_ref.plot(harmonics=[0, 1], label="model-based")
htf.plot(harmonics=[0, 1], ax=ax, label="identified")
ax[0, 0].legend()
plt.show()
