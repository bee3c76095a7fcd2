# %% [markdown]
# # Validation: the paper's reproduction
#
# Runs `vhop reproduce` (quick settings when `VHOP_QUICK=1`) and reads its
# summary: the sinusoid sweep of Fig. 8, the 1 Hz sinusoid and the step of
# Fig. 9, the chirp layouts, and the noise study of Fig. 11.

# %%
import json
import os
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt

from validation import Settings, reproduce

QUICK = os.environ.get("VHOP_QUICK") == "1"
out = Path(os.environ.get("VHOP_OUT", tempfile.mkdtemp(prefix="vhop-")))

# %%
summary = reproduce(out, settings=Settings.quick() if QUICK else Settings(), resume=True,
                    progress=False, figures=False)
print((out / "summary.md").read_text())

# %%
rows = summary["sinusoid_sweep"]
for nh in sorted({r["n_harmonics"] for r in rows}):
    pts = sorted((r["f_hz"], r["e_rms_percent"]) for r in rows
                 if r["n_harmonics"] == nh and r["chirp_max_hz"] == 5.0)
    plt.loglog(*zip(*pts), "o-", label=f"n_h = {nh}")
plt.xlabel("f (Hz)")
plt.ylabel("E_rms (%)")
plt.legend()
plt.show()

# %%
for r in summary["layouts"]:
    print(f"{r['name']:<22s} 1 Hz {r['e_rms_1hz_percent']:6.2f} %   step {r['e_rms_step_percent']:5.1f} %")
print(json.dumps(summary["noise_medians"], indent=1))
