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
# stay inside this cell.

# %%
def robot(input_csv, record_csv, seed, snr=1000.0):
    from validation.vhop_data import vhop_record
    from vhop_casadi import VhopParams

    hidden = VhopParams(M=2.9, k=6100.0, d=13.5, a=82.0)  # unknown to what follows
    t, u = np.loadtxt(input_csv, delimiter=",", skiprows=1).T
    rec = vhop_record(u, fs=FS, params=hidden)
    rng = np.random.default_rng(seed)
    y = rec.y if snr is None else rec.y + rng.normal(0, np.sqrt(np.mean(rec.y ** 2) / snr), len(rec.y))
    np.savetxt(record_csv, np.c_[t, u, y], delimiter=",", header="t,u,y", comments="",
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
# A 1 Hz sinusoid of 0.1 N played on the robot, predicted by the HTF; E_rms
# over the last 20 s (the first seconds hold the robot's own start-up). The
# test record is taken noise-free (think of the average of many repeats):
# against one noisy record E_rms would not fall below its noise,
# 100 / sqrt(SNR) = 3.2 %.

# %%
t = np.arange(int(60 * FS)) / FS
np.savetxt(OUT / "sine.csv", np.c_[t, 0.1 * np.sin(2 * np.pi * 1.0 * t)], delimiter=",",
           header="t,u", comments="", fmt="%.17g")
robot(OUT / "sine.csv", OUT / "sine_rec.csv", seed=2, snr=None)
assert vhop(["predict", "--htf", str(OUT / "h.npz"), "--data", str(OUT / "sine_rec.csv"),
             "--period", str(PERIOD), "--window", "40:60", "--out", str(OUT / "sine_pred.npz")]) == 0

# %% [markdown]
# The same in Python, for data already in arrays:
#
# ```python
# from estimation import HTF, Record, estimate_htf
# rec = Record.from_arrays(u, y, fs=1000.0, period=0.33)       # or Record.load("rec.csv", design="u.json")
# htf, info = estimate_htf(rec, "auto")
# yhat = htf.predict(u_new, fs=1000.0)
# ```
