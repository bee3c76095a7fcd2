# %% [markdown]
# # Close the loop: a feedback's stability and response from an identified HTF
#
# An identified HTF is the open loop. Here a height feedback `u[n] = -K y[n-1]` at 1 kHz
# (first-order hold) is designed from it: the gains where the gait loses stability, and
# the closed loop's response to a reference, both checked on the simulated hopper.
#
# The harmonic Nyquist criterion needs the open loop's lines far above the hopping
# frequency (the +1 gain from an HTF cut to inputs below 4.5 / 10 / 20 / 40 / 80 Hz is off
# by 177 / 19 / 0.9 / 0.26 / 0.14 %): identify with the wide design, `--f-max-hz 80`. Its
# 440 s record identifies in about a minute (2 GB); this notebook runs it whole even at
# quick settings (a 60 s wide design holds 27 lines: too few).

# %%
import json
import os
from pathlib import Path

import numpy as np

from vhop_cli import main as vhop

OUT = Path(os.environ.get("VHOP_OUT", "closed-loop"))
OUT.mkdir(parents=True, exist_ok=True)
PERIOD, FS = 0.33, 1000.0

# %% [markdown]
# ## 1. Identify the open loop with the wide design
# The README loop: design, play (here the simulated default hopper, noise-free), identify.

# %%
assert vhop(["excite", "--excitation", "multisine", "--period", str(PERIOD), "--fs", str(FS),
             "--duration-s", "440", "--f-max-hz", "80", "--out", str(OUT / "u.csv")]) == 0


def play(input_csv, record_csv):
    from validation.vhop_data import vhop_response

    t, u = np.loadtxt(input_csv, delimiter=",", skiprows=1).T
    y, _ = vhop_response(u, fs=FS)
    np.savetxt(record_csv, np.c_[t, u, y], delimiter=",", header="t,u,y", comments="",
               fmt="%.17g")


play(OUT / "u.csv", OUT / "rec.csv")
assert vhop(["identify", "--data", str(OUT / "rec.csv"), "--design", str(OUT / "u.json"),
             "--out", str(OUT / "h.npz")]) == 0

# %% [markdown]
# ## 2. The critical gains from the HTF
# `vhop closed-loop --critical-gains`: the gains nearest 0 on either side where a Floquet
# multiplier of the closed loop reaches the unit circle, each with a 2-sigma interval from
# the HTF's `G_std` and how much halving the input band moves it.

# %%
import contextlib
import io

buf = io.StringIO()
with contextlib.redirect_stdout(buf):
    assert vhop(["closed-loop", "--htf", str(OUT / "h.npz"), "--fs", str(FS), "--delay-samples",
                 "1", "--critical-gains", "--plot", str(OUT / "nyquist.png"), "--json"]) == 0
report = json.loads(buf.getvalue())
predicted = {c["multiplier"]: c["gain"] for c in report["critical_gains"]}
for c in report["critical_gains"]:
    print(f"from the HTF: multiplier {c['multiplier']:+g} at K = {c['gain']:.2f} N/m "
          f"(interval {c['interval'][0]:.2f} .. {c['interval'][1]:.2f})")

# %% [markdown]
# ## 3. Check them on the simulator
# The closed loop simulated sample by sample; its multipliers by differences of the period
# map (the controller's memory a state), each crossing located by Brent's method between
# 0.9 and 1.1 times the predicted gain.

# %%
from validation.vhop_data import hopping_orbit
from vhop_casadi import VhopParams
from vhop_casadi.feedback import ClosedLoop, OutputFeedback, critical_feedback_gains

_, lc = hopping_orbit(VhopParams())
for mu, K in sorted(predicted.items()):
    (sim,) = critical_feedback_gains(lc, sorted([0.9 * K, 1.1 * K]))
    print(f"multiplier {mu:+g}: simulated K = {sim['gain']:.2f} N/m, from the HTF "
          f"{K:.2f} N/m: {100 * (K / sim['gain'] - 1):+.2f} %")

# %% [markdown]
# ## 4. The closed loop's response
# At 60 % of the +1 gain, `vhop closed-loop --gain K --out` writes the closed loop's HTF
# from a reference `r` added to the input; `vhop predict` predicts a record with it. The
# record: the simulated closed loop under `r = 0.1 sin(2 pi f t)` N, judged over 30-40 s.

# %%
K = 0.6 * predicted[1.0]
assert vhop(["closed-loop", "--htf", str(OUT / "h.npz"), "--fs", str(FS), "--delay-samples", "1",
             "--gain", f"{K:.6f}", "--out", str(OUT / "closed.npz")]) == 0
loop = ClosedLoop(lc, OutputFeedback(K, 1), FS)
t = np.arange(40000) / FS
for f in (0.2, 1.0, 2.0):
    r = 0.1 * np.sin(2 * np.pi * f * t)
    y = loop.output_deviation(loop.simulate(len(t), r))
    np.savetxt(OUT / "closed.csv", np.c_[t, r, y], delimiter=",", header="t,u,y", comments="",
               fmt="%.17g")
    print(f"{f:g} Hz reference:", end=" ", flush=True)
    assert vhop(["predict", "--htf", str(OUT / "closed.npz"), "--data", str(OUT / "closed.csv"),
                 "--window", "30:40", "--out", str(OUT / "closed-predict.npz")]) == 0
