"""The figures of ``vhop reproduce`` (PNG), drawn from what the run saved."""
from __future__ import annotations

import json

import numpy as np

from estimation import HTF
from vhop_casadi import VhopParams

from .compare import plot_comparison
from .experiments import PredictionResult


def make_figures(out, summary, store, *, settings):
    """Every figure of the reproduction, as PNG files in ``out``, from what the run saved."""
    _orbit_figure(out)
    _training_fit_figure(out, summary, store)
    _sinusoid_sweep_figure(out, summary, period=VhopParams().period)
    _sinusoid_and_step_figure(out, store)
    _noise_figure(out, summary, settings.noise_snr)
    _uncertainty_figure(out, summary["noise"], store, settings.noise_snr)
    _layouts_figure(out, summary)
    _theory_figure(out, store)
    _lines_figure(out, store)


def _orbit_figure(out):
    """Fig. 5: the limit cycle, stance and flight coloured."""
    import matplotlib.pyplot as plt

    from .orbit_plot import orbit_title, plot_orbit
    from .vhop_data import hopping_orbit

    _, lc = hopping_orbit(VhopParams())
    ax = plot_orbit(lc.trajectory(2e4), title=orbit_title(lc))
    ax[0].figure.savefig(out / "fig5_orbit.png", dpi=110, bbox_inches="tight")
    plt.close("all")


def _training_fit_figure(out, summary, store):
    """Fig. 7: the identification record against the HTF's prediction of it."""
    import matplotlib.pyplot as plt

    from .vhop_data import hopping_orbit

    _, lc = hopping_orbit(VhopParams())
    fit = PredictionResult.load(store.data_path("fig7_fit"))
    fig, axs = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    sel = (fit.t > 100) & (fit.t < 103)
    axs[0].plot(fit.t[sel], 1e3 * fit.y[sel], label="y (simulation)")
    axs[0].plot(fit.t[sel], 1e3 * fit.yhat[sel], "--", label="HTF prediction")
    axs[1].plot(fit.t[sel], 1e3 * (fit.y - fit.yhat)[sel], color="tab:red")
    # the orbit's stance phases (the LTP model's assumption); the perturbed
    # motion's would differ only by the tiny perturbation
    stance = np.array([lc.modes[j] == "stance" for j in lc.mode_at(fit.t)])
    for a in axs:
        a.fill_between(fit.t[sel], 0, 1, where=stance[sel], transform=a.get_xaxis_transform(),
                       color="0.9", label="stance")
    axs[0].set_ylabel("y (mm)")
    axs[1].set_ylabel("error (mm)")
    axs[1].set_xlabel("time (s)")
    nh = summary["sinusoid_1hz"]["n_harmonics"]
    axs[0].set_title(f"Fig. 7: training fit, E_rms = {fit.e_rms_percent:.2f} % (paper layout, "
                     f"n_h = {nh}; stance shaded)")
    axs[0].legend(loc="upper right")
    fig.savefig(out / "fig7_training_fit.png", dpi=110, bbox_inches="tight")
    plt.close(fig)


def _sinusoid_sweep_figure(out, summary, *, period: float):
    """Fig. 8: E_rms of sinusoid predictions over frequency, per chirp band and n_h."""
    import matplotlib.pyplot as plt

    rows = summary["sinusoid_sweep"]
    f1s = sorted({r["chirp_max_hz"] for r in rows})
    fig, axs = plt.subplots(1, len(f1s), figsize=(6 * len(f1s), 4), squeeze=False)
    theory = summary["theory"]["sinusoid_sweep"]
    for c, f1 in enumerate(f1s):
        for nh in sorted({r["n_harmonics"] for r in rows}):
            pts = sorted((r["f_hz"], r["e_rms_percent"]) for r in rows
                         if r["chirp_max_hz"] == f1 and r["n_harmonics"] == nh)
            axs[0, c].loglog(*zip(*pts), "o-", ms=3, label=f"n_h = {nh}")
        axs[0, c].loglog(*zip(*sorted((r["f_hz"], r["e_rms_percent"]) for r in theory)), "k:",
                         label="model-based HTF")
        axs[0, c].axvline(1 / period, color="0.7", lw=0.8)
        axs[0, c].set_title(f"Fig. 8{chr(ord('A') + c)}: 0-{f1:g} Hz chirp, paper layout")
        axs[0, c].set_xlabel("sinusoid frequency (Hz)")
        axs[0, c].set_ylabel("E_rms (%)")
        axs[0, c].legend(fontsize=8)
    fig.savefig(out / "fig8_sinusoid_sweep.png", dpi=110, bbox_inches="tight")
    plt.close(fig)



def _sinusoid_and_step_figure(out, store):
    """Fig. 9: the 1 Hz sinusoid and the step, measured against predicted."""
    import matplotlib.pyplot as plt

    sine = PredictionResult.load(store.data_path("fig9_sinusoid"))
    st = PredictionResult.load(store.data_path("fig9_step"))
    fig, axs = plt.subplots(2, 1, figsize=(9, 6))
    sine.plot(axs[0])
    a, b = st.window
    sel = (st.t > a - 1) & (st.t < a + 8)
    axs[1].plot(st.t[sel], 1e3 * st.y[sel], label="measured (simulation)")
    axs[1].plot(st.t[sel], 1e3 * st.yhat[sel], "--", label="HTF prediction")
    axs[1].set_title(f"Fig. 9B: step 0.01 after cycle 200, E_rms = {st.e_rms_percent:.1f} % over 100 periods")
    axs[1].set_xlabel("time (s)")
    axs[1].legend()
    axs[0].set_title("Fig. 9A: " + axs[0].get_title())
    fig.tight_layout()
    fig.savefig(out / "fig9_sinusoid_and_step.png", dpi=110, bbox_inches="tight")
    plt.close(fig)


def _noise_figure(out, summary, snr: float):
    """Fig. 11: E_rms with noisy identification data, median and range over seeds."""
    import matplotlib.pyplot as plt

    noise = summary["noise"]
    fig, ax = plt.subplots(figsize=(6, 4))
    for case in sorted({r["case"] for r in noise}):
        fr = sorted({r["f_hz"] for r in noise})
        med = [np.median([r["e_rms_percent"] for r in noise if r["case"] == case and r["f_hz"] == f]) for f in fr]
        lo = [np.min([r["e_rms_percent"] for r in noise if r["case"] == case and r["f_hz"] == f]) for f in fr]
        hi = [np.max([r["e_rms_percent"] for r in noise if r["case"] == case and r["f_hz"] == f]) for f in fr]
        ax.plot(fr, med, "o-", ms=3, label=case)
        ax.fill_between(fr, lo, hi, alpha=0.2)
    ax.set_xlabel("sinusoid frequency (Hz)")
    ax.set_ylabel("E_rms (%)")
    ax.set_title(f"Fig. 11: noise on the identification data, SNR {snr:g}")
    ax.legend()
    fig.savefig(out / "fig11_noise.png", dpi=110, bbox_inches="tight")
    plt.close(fig)



def _layouts_figure(out, summary):
    """E_rms over frequency for every chirp layout and estimator."""
    import matplotlib.pyplot as plt

    sweep = json.loads((out / "cases" / "sinusoid_sweep.json").read_text())
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for r in summary["layouts"]:
        name = "layout_" + r["name"]
        pts = sorted((x["f_hz"], x["e_rms_percent"]) for x in sweep if x["htf"] == name and x["f_hz"] <= 5)
        ax.semilogy(*zip(*pts), "o-", ms=3, label=r["name"])
    ax.set_xlabel("sinusoid frequency (Hz)")
    ax.set_ylabel("E_rms (%)")
    ax.set_title("Chirp layouts and estimators, n_h = 21, 0-5 Hz chirp")
    ax.legend(fontsize=8)
    fig.savefig(out / "layouts.png", dpi=110, bbox_inches="tight")
    plt.close(fig)



def _theory_figure(out, store):
    """Identified against model-based G_k."""
    import matplotlib.pyplot as plt

    th = HTF.load(store.htf_path("theory"))
    fig, axs = plt.subplots(2, 4, figsize=(14, 6))
    for name, style in (("layout_paper", "paper layout"), ("layout_jump-free", "jump-free")):
        if store.htf_path(name).exists():
            plot_comparison(HTF.load(store.htf_path(name)), th, band_hz=5.0, ax=axs, label=style)
    fig.suptitle("Identified against model-based G_k over |nu| <= 5 Hz")
    fig.savefig(out / "theory_comparison.png", dpi=110, bbox_inches="tight")
    plt.close(fig)


def _uncertainty_figure(out, noise, store, snr):
    """One noisy estimate's ``|G_0|``, ``|G_1|`` with 2-sigma bands over the model-based HTF."""
    import matplotlib.pyplot as plt

    from .sweeps import sweep_htf_path

    cases = [c for c in ("output", "both", "input") if any(r["case"] == c for r in noise)]
    if not cases:
        return
    case = cases[0]
    seed = min(r["seed"] for r in noise if r["case"] == case)
    path = sweep_htf_path(store.out / "htf", case, seed)
    if not path.exists():
        return
    htf = HTF.load(path)
    th = HTF.load(store.htf_path("theory"))
    fig, axs = plt.subplots(2, 2, figsize=(10, 6), squeeze=False)
    htf.plot(harmonics=[0, 1], ax=axs, label=f"identified, {case} noise (2 G_std shaded)")
    th.plot(harmonics=[0, 1], ax=axs, label="model-based", color="k", ls=":", lw=1)
    for col, k in enumerate((0, 1)):
        f = htf.f_hz[htf.identified[k + htf.n_harmonics // 2]]
        for row in (0, 1):
            axs[row, col].set_xlim(f.min(), f.max())
    axs[0, 0].set_yscale("log")
    axs[0, 1].set_yscale("log")
    axs[0, 0].legend(fontsize=8)
    fig.suptitle(f"Uncertainty of a noisy estimate (SNR {snr:g}, seed {seed})")
    fig.savefig(out / "fig11b_uncertainty.png", dpi=110, bbox_inches="tight")
    plt.close(fig)


def _lines_figure(out, store):
    """What the noise-free and the first noisy multisine's output lines hold (noise, distortion,
    truncation)."""
    import matplotlib.pyplot as plt

    from .sweeps import sweep_htf_path

    paths = [sweep_htf_path(store.out / "htf", case, 0) for case in ("multisine",)]
    paths += sorted((store.out / "htf").glob("multisine-SNR-*_seed*.npz"))[:1]
    htfs = [(p.stem, HTF.load(p)) for p in paths if p.exists()]
    htfs = [(name, h) for name, h in htfs if h.lines is not None]
    if not htfs:
        return
    fig, axs = plt.subplots(len(htfs), 1, figsize=(9, 4 * len(htfs)), squeeze=False)
    for ax, (name, h) in zip(axs[:, 0], htfs):
        h.lines.plot(ax=ax)
        ax.set_title(f"{name} (n_h = {h.n_harmonics}): " + ax.get_title(), fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "multisine_lines.png", dpi=110, bbox_inches="tight")
    plt.close(fig)
