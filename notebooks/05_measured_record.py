# %% [markdown]
# # A measured record, from files only
#
# The loop a robot experimenter runs: design an input for the robot's period
# and sample rate (`vhop excite`), play it on the robot and record `t, u, y`,
# identify from the record and its design (`vhop identify --data --design`),
# then predict a new experiment (`vhop predict`). Every step reads and writes
# files; the shell commands are the same with `vhop` in front.
#
# The robot here is a stand-in: a hopper whose parameters the rest of the
# notebook never sees, simulated once per experiment with measurement noise
# on its output. Replace the cell marked "the robot" with your hardware.

# %%
import os
from pathlib import Path

import numpy as np

from vhop_cli import main as vhop

QUICK = os.environ.get("VHOP_QUICK") == "1"
OUT = Path(os.environ.get("VHOP_OUT", "measured-record"))
OUT.mkdir(parents=True, exist_ok=True)
PERIOD, FS = 0.33, 1000.0  # the robot's clock period (s) and the logger's rate (Hz)
DURATION = 60.0 if QUICK else 440.0

# %% [markdown]
# ## 1. The input and its design
# `u.csv` holds the samples the robot plays (`t,u`); `u.json` the design:
# lines, detection lines, steady blocks, lead-in, seed.

# %%
assert vhop(["excite", "--excitation", "multisine", "--period", str(PERIOD), "--fs", str(FS),
             "--duration-s", str(DURATION), "--out", str(OUT / "u.csv")]) == 0


# %% [markdown]
# ## 2. The robot (a stand-in)
# It reads an input file and writes what a logger would: `t,u,y` as CSV, the
# output with white noise at `snr` (`(rms y / rms noise)^2`). Its parameters
# stay inside this cell. A robot's log may also hold a sensor that drifts
# (`drift`: a warm-up and a ramp, in rms of the response), an actuator that
# sags (`sag`: the drive's amplitude falls by this fraction over the record,
# a battery) and samples the logger dropped (`drop` bursts of 20); `drive` is the
# drive's state while it plays (1: a full battery).

# %%
def robot(input_csv, record_csv, seed, snr=1000.0, drift=0.0, sag=0.0, drop=0, drive=1.0):
    from validation.vhop_data import vhop_response
    from vhop_casadi import VhopParams

    hidden = VhopParams(M=2.9, k=6100.0, d=13.5, a=82.0 * drive)  # unknown to what follows
    t, u = np.loadtxt(input_csv, delimiter=",", skiprows=1).T
    span = t[-1] + 1 / FS
    # the force the sagging actuator applies; the log holds the commanded u
    applied = u - sag * (t / span) * hidden.a * np.cos(2 * np.pi / hidden.period * t)
    y, _ = vhop_response(applied, fs=FS, params=hidden)
    rng = np.random.default_rng(seed)
    if snr is not None:
        y = y + rng.normal(0, np.sqrt(np.mean(y ** 2) / snr), len(y))
    if drift:
        warm = (1 - np.exp(-t / 150.0)) + 0.3 * t / span
        y = y + drift * np.std(y) * (warm - warm.mean()) / np.std(warm) + 0.01  # and an offset
    keep = np.ones(len(t), bool)
    for start in rng.choice(np.arange(1000, len(t) - 1000), drop, replace=False):
        keep[start:start + 20] = False
    np.savetxt(record_csv, np.c_[t, u, y][keep], delimiter=",", header="t,u,y", comments="",
               fmt="%.17g")


robot(OUT / "u.csv", OUT / "rec.csv", seed=1)

# %% [markdown]
# ## 3. Identify from the record and its design
# With `--design` the record is checked against the design (rate, length,
# input from the same first sample) and estimated on its steady blocks; the
# output says what limits the estimate.

# %%
assert vhop(["identify", "--data", str(OUT / "rec.csv"), "--design", str(OUT / "u.json"),
             "--out", str(OUT / "h.npz"), "--plot-lines", str(OUT / "lines.png"), "--quiet"]) == 0

# %% [markdown]
# ## 4. Predict a new experiment
# A 1 Hz sinusoid of 0.1 N played on the robot for 60 s, predicted by the HTF;
# E_rms over 30-50 s. The first seconds hold the robot's own start-up, and the
# last ones the prediction's end: an HTF known on a band is a little acausal, so
# the input's end reaches back into the prediction before it (on the default
# hopper 0.05 % in mid-record, 1.4 % in the last 10 s). The test record is taken
# noise-free (think of the average of many repeats): against one noisy record
# E_rms would not fall below its noise, 100 / sqrt(SNR) = 3.2 %.

# %%
t = np.arange(int(60 * FS)) / FS
np.savetxt(OUT / "sine.csv", np.c_[t, 0.1 * np.sin(2 * np.pi * 1.0 * t)], delimiter=",",
           header="t,u", comments="", fmt="%.17g")
robot(OUT / "sine.csv", OUT / "sine_rec.csv", seed=2, snr=None)
assert vhop(["predict", "--htf", str(OUT / "h.npz"), "--data", str(OUT / "sine_rec.csv"),
             "--period", str(PERIOD), "--window", "30:50", "--out", str(OUT / "sine_pred.npz")]) == 0

# %% [markdown]
# ## 5. The same robot's log as it comes
# The sensor drifts by 10 times the response's rms, the drive sags by 1 % in
# 440 s (a battery: the same rate at the quick settings' 60 s), and the logger
# drops 20 bursts of 20 samples. The log is identified as it is: the
# output names the drift, says that the orbit itself changed, and how many
# samples were missing. A robot whose drive sagged is another robot at the
# end of the log than at its start, and the HTF is the log's average: its
# prediction of the same sinusoid is judged, as above, against the robot as it
# stood at the log's middle (the drive 0.5 % down at 440 s; against the full
# drive it is 1.0 % at 1 Hz, the robot's own change).

# %%
SAG = 0.01 * DURATION / 440.0
robot(OUT / "u.csv", OUT / "raw.csv", seed=1, drift=10.0, sag=SAG, drop=20)
robot(OUT / "sine.csv", OUT / "sine_mid.csv", seed=2, snr=None, drive=1 - SAG / 2)
assert vhop(["identify", "--data", str(OUT / "raw.csv"), "--design", str(OUT / "u.json"),
             "--out", str(OUT / "h_raw.npz"), "--quiet"]) == 0
from estimation import HTF, e_rms  # noqa: E402

errors = {}
for name, test in (("h", "sine_rec"), ("h_raw", "sine_mid")):
    sine = np.loadtxt(OUT / f"{test}.csv", delimiter=",", skiprows=1)
    judged = (sine[:, 0] >= 30.0) & (sine[:, 0] < 50.0)
    yhat = HTF.load(OUT / f"{name}.npz").predict(sine[:, 1], fs=FS)
    errors[name] = e_rms(sine[judged, 2], yhat[judged])
print(f"1 Hz sinusoid, E_rms: {errors['h']:.3g} % from the clean log, "
      f"{errors['h_raw']:.3g} % from the log as it comes (on the robot at the log's middle)")

# %% [markdown]
# The same in Python, for data already in arrays:
#
# ```python
# from estimation import HTF, Record, estimate_htf
# rec = Record.from_arrays(u, y, fs=1000.0, period=0.33)       # or Record.load("rec.csv", design="u.json")
# htf, info = estimate_htf(rec, "auto")
# yhat = htf.predict(u_new, fs=1000.0)
# ```
