"""``vhop reproduce``: the paper's validation (Figures 5, 7-11) and ours, on the built-in VHOP.

Every case is written to ``DIR/cases/<key>.json`` (and its HTF to
``DIR/htf/<key>.npz``) as soon as it is done; ``resume=True`` skips the cases
already on disk, so an interrupted run loses nothing.
"""
from __future__ import annotations

import dataclasses
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from estimation import HTF
from estimation.atomic import atomic_write
from vhop_casadi import VhopParams

from .experiments import IdentConfig, identify, sinusoid_test, step_test, training_fit
from .executors import completed
from .sweeps import (ident_rows, ident_tasks, merge_same_identifications, noise_configs, rows_of,
                     sinusoid_sweep, sweep_key)

PAPER = {"sinusoid_1hz_percent": 3.3, "step_percent": 68.0}


LAYOUT_NAMES = ("paper", "jump-free", "jump-free-taper", "jump-free-gaps", "jump-free-alternating",
                "jump-free-gaps-alternating", "paper-data-multiplier", "jump-free-data-multiplier",
                "paper-naive", "jump-free-naive", "jump-free-gaps-naive")


@dataclasses.dataclass(frozen=True)
class Settings:
    """What a reproduction runs; ``quick()`` is the small version for CI."""

    f1s_hz: tuple = (5.0, 10.0)
    n_harmonics: tuple = (11, 15, 21, 31)
    sweep_hz: tuple = tuple(sorted(set(np.round(np.logspace(-1, np.log10(20), 40), 4).tolist()
                                       + [1.0, 2.0, 3.03, 6.06])))
    duration_s: float = 20.0
    n_copies: int = 21
    gap_s: float = 15.0
    taper_s: float = 0.5
    noise_snr: float = 12.5
    noise_seeds: tuple = (0, 1, 2)
    noise_cases: tuple = ("input", "output", "both")
    noise_hz: tuple = tuple(np.round(np.linspace(0.1, 1.0, 10), 3).tolist())
    theory_n_harmonics: int = 21
    theory_band_hz: float = 20.0
    theory_df_hz: float = 0.01
    alpha: float = IdentConfig.alpha
    multisine_duration_s: float = 440.0
    multisine_hz: tuple = (0.2, 0.5, 1.0, 2.0, 3.0, 4.0)
    layouts: tuple = LAYOUT_NAMES

    @classmethod
    def quick(cls):
        return cls(f1s_hz=(5.0,), n_harmonics=(11, 21), sweep_hz=(0.5, 1.0, 2.0, 4.0),
                   duration_s=6.0, gap_s=6.0, noise_seeds=(0,), noise_cases=("both",),
                   noise_hz=(0.5, 1.0), theory_n_harmonics=11, theory_band_hz=5.0,
                   theory_df_hz=0.02, multisine_duration_s=60.0, multisine_hz=(1.0,),
                   layouts=("paper", "jump-free", "jump-free-gaps", "paper-naive"))

    def __post_init__(self):
        unknown = sorted(set(self.layouts) - set(LAYOUT_NAMES))
        if unknown:
            raise ValueError(f"layouts {unknown} are not among {LAYOUT_NAMES}")

    def to_dict(self):
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(self).items()}


class CaseStore:
    """The cases of one reproduction on disk: ``out/cases/<key>.json``, ``out/htf/<key>.npz``.

    Files are written to a temporary name and renamed, so an interrupted run
    never leaves a case cut off mid-write. ``out/settings.json`` records the
    settings; resuming with other settings is refused, so a quick and a full
    run never mix in one directory.
    """

    def __init__(self, out: Path, resume: bool, log, settings: dict):
        self.out = out
        (out / "cases").mkdir(parents=True, exist_ok=True)
        (out / "htf").mkdir(exist_ok=True)
        self.resume = resume
        self.log = log
        path = out / "settings.json"
        if resume and path.exists():
            before = json.loads(path.read_text())
            if before != settings:
                changed = sorted(k for k in set(before) | set(settings)
                                 if before.get(k) != settings.get(k))
                raise ValueError(f"{out} holds a run with other settings (differing: "
                                 f"{', '.join(changed)}); resume it with those settings "
                                 "or use another directory")
        elif not resume:
            for old in [*(out / "cases").glob("*.json"), *(out / "cases").glob("*.npz"),
                        *(out / "htf").glob("*.npz")]:
                old.unlink()
        self.write_text(path, json.dumps(settings, indent=1))

    @staticmethod
    def write_text(path: Path, text: str):
        """Write ``text`` to ``path`` atomically (temporary file, then rename)."""
        atomic_write(path, lambda fh: fh.write(text.encode()))

    def load(self, key):
        """The value of case ``key`` saved before (with ``resume``), or None."""
        path = self.out / "cases" / f"{key}.json"
        if not (self.resume and path.exists()):
            return None
        try:
            return json.loads(path.read_text())
        except json.JSONDecodeError:
            self.log(f"  {key}: unreadable case file, recomputed")
            return None

    def save(self, key, value):
        self.write_text(self.out / "cases" / f"{key}.json", json.dumps(value, indent=1))

    def case(self, key, fn):
        """The value of ``fn()``, from disk if done before; written as soon as it is computed."""
        value = self.load(key)
        if value is not None:
            self.log(f"  {key}: done before, skipped")
            return value
        t0 = time.perf_counter()
        value = fn()
        self.save(key, value)
        self.log(f"  {key}: {time.perf_counter() - t0:.1f} s")
        return value

    def run_cases(self, tasks: dict, executor=None, progress=None) -> dict:
        """Values of ``tasks`` (key -> ``(fn, args)``, ``fn`` a module-level function).

        Those on disk (with ``resume``) are read; the others run on
        ``executor`` (None: here, in order) and each is written as soon as it
        is done. A failing case does not stop the others: every case that
        finishes is written, then the first failure is raised.
        """
        values = {k: v for k in tasks if (v := self.load(k)) is not None}
        todo = [k for k in tasks if k not in values]
        if todo and values:
            self.log(f"  {len(values)} cases done before, skipped")
        failed = []
        t0 = time.perf_counter()
        for i, (j, result) in enumerate(completed([tasks[k] for k in todo], executor)):
            key = todo[j]
            try:
                values[key] = result()
            except Exception as err:  # noqa: BLE001 - reported after the others are saved
                failed.append((key, err))
                continue
            self.save(key, values[key])
            if progress:
                progress(i + 1, len(todo))
        if todo:
            self.log(f"  {len(todo)} cases: {time.perf_counter() - t0:.1f} s")
        if failed:
            key, err = failed[0]
            raise RuntimeError(f"{len(failed)} case(s) failed ({', '.join(k for k, _ in failed)}); "
                               f"the others are saved, --resume reruns only these. First: {key}: "
                               f"{err}") from err
        return {k: values[k] for k in tasks}

    def htf_path(self, key):
        return self.out / "htf" / f"{key}.npz"

    def data_path(self, key):
        """Where a figure's data is saved (``out/cases/<key>.npz``)."""
        return self.out / "cases" / f"{key}.npz"


FIT_SPAN_S = (95.0, 110.0)  # the part of the training fit Fig. 7 draws


def ident_case(cfg: dict, htf_path: str, fit_path: str | None = None) -> dict:
    """Worker: identify with ``cfg`` (an :class:`IdentConfig` as a dict), save the HTF.

    With ``fit_path`` the training fit over ``FIT_SPAN_S`` is saved too (Fig. 7).
    """
    cfg = IdentConfig(**cfg)
    htf, info, rec = identify(cfg)
    htf.save(htf_path)
    fit = training_fit(htf, rec)
    if fit_path:
        fit.save(fit_path, t_range=FIT_SPAN_S)
    return {"config": cfg.to_dict(), "estimate": info.to_dict(),
            "training_e_rms_percent": fit.e_rms_percent}


def theory_case(n_harmonics: int, band_hz: float, df_hz: float, htf_path: str) -> dict:
    """Worker: the model-based HTF of the default VHOP, saved to ``htf_path``."""
    from .theory_htf import theory_htf
    from .vhop_data import hopping_orbit

    _, lc = hopping_orbit(VhopParams())
    theory_htf(lc, n_harmonics, band_hz=band_hz, df_hz=df_hz).save(htf_path)
    return {"n_harmonics": n_harmonics, "band_hz": band_hz}


def prediction_case(htf_path: str, sine_path: str | None = None, step_path: str | None = None) -> dict:
    """Worker: E_rms of the 1 Hz sinusoid and of the step (Fig. 9) for one HTF file.

    With ``sine_path``, ``step_path`` the part of each prediction Fig. 9 draws is saved.
    """
    h = HTF.load(htf_path)
    sine, st = sinusoid_test(h, 1.0), step_test(h)
    if sine_path:
        a = sine.window[0]
        sine.save(sine_path, t_range=(a, a + 6.0))
    if step_path:
        a = st.window[0]
        st.save(step_path, t_range=(a - 1.0, a + 8.0))
    return {"sinusoid_1hz": sine.e_rms_percent, "step": st.e_rms_percent}


def figure_key(paper_keys) -> str:
    """The identification the single-HTF figures (7, 9) and the headline numbers use."""
    return "paper_f5_nh21" if "paper_f5_nh21" in paper_keys else next(iter(paper_keys))


def paper_configs(s: Settings) -> dict:
    """``paper_f<f1>_nh<n_h>`` -> IdentConfig: the paper's layout, every chirp and n_h."""
    base = dict(duration_s=s.duration_s, n_copies=s.n_copies, alpha=s.alpha)
    return {f"paper_f{f1:g}_nh{nh}": IdentConfig(f1_hz=f1, n_harmonics=nh, **base)
            for f1 in s.f1s_hz for nh in s.n_harmonics}


def layout_configs(s: Settings) -> dict:
    """Chirp layouts and estimators at n_h = 21, 0-5 Hz (those ``s.layouts`` names)."""
    base = dict(duration_s=s.duration_s, n_copies=s.n_copies, alpha=s.alpha)
    every = {
        "paper": IdentConfig(**base),
        "jump-free": IdentConfig(layout="jump-free", **base),
        "jump-free-taper": IdentConfig(layout="jump-free", taper_s=s.taper_s, **base),
        "jump-free-gaps": IdentConfig(layout="jump-free", gap_s=s.gap_s, **base),
        # inverse repeat: copies of alternating sign cancel the even-order response
        "jump-free-alternating": IdentConfig(layout="jump-free", alternate_sign=True, **base),
        "jump-free-gaps-alternating": IdentConfig(layout="jump-free", gap_s=s.gap_s,
                                                  alternate_sign=True, **base),
        # the estimator on its own: the slow multiplier from the record, not the model
        "paper-data-multiplier": IdentConfig(multipliers_from="data", **base),
        "jump-free-data-multiplier": IdentConfig(layout="jump-free", multipliers_from="data", **base),
        "paper-naive": IdentConfig(transient=False, windows=s.n_copies, **base),
        "jump-free-naive": IdentConfig(layout="jump-free", transient=False, windows=s.n_copies, **base),
        "jump-free-gaps-naive": IdentConfig(layout="jump-free", gap_s=s.gap_s, transient=False,
                                            windows=s.n_copies, **base),
    }
    return {name: every[name] for name in s.layouts}


def reproduce(out, *, settings: Settings | None = None, executor=None, resume: bool = False,
              progress: bool = True, figures: bool = True) -> dict:
    """Run the reproduction into directory ``out``; returns the summary dict.

    Independent cases (identifications, the model-based HTF, predictions,
    sweep points) run on ``executor`` (None: here, one after another).
    """
    s = Settings() if settings is None else settings
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)

    def log(msg):
        if progress:
            print(msg, file=sys.stderr, flush=True)

    def bar(label):
        return (lambda i, n: log(f"  {label} [{i}/{n}]")) if progress else None

    store = CaseStore(out, resume, log, s.to_dict())
    t_start = time.perf_counter()
    summary = {"settings": s.to_dict(), "paper": PAPER}
    paper, layouts = paper_configs(s), layout_configs(s)
    fig_key = figure_key(paper)

    log("1/3 the model-based HTF")
    store.run_cases({"theory_htf": (theory_case, (s.theory_n_harmonics, s.theory_band_hz,
                                                  s.theory_df_hz, str(store.htf_path("theory"))))},
                    None)
    theory = store.htf_path("theory")

    log("2/3 identifications (paper layout: every chirp and n_h; layouts and estimators), noise "
        "on the identification data (jump-free chirps, noise-robust estimator) and multisine "
        "against chirps (equal duration, equal rms force)")
    tasks = {f"ident_{k}": (ident_case, (cfg.to_dict(), str(store.htf_path(k)),
                                         str(store.data_path("fig7_fit")) if k == fig_key else None))
             for k, cfg in paper.items()}
    tasks.update({f"ident_layout_{k}": (ident_case, (cfg.to_dict(), str(store.htf_path(f"layout_{k}"))))
                  for k, cfg in layouts.items()})
    snr = s.noise_snr
    cases = {"input": (snr, None), "output": (None, snr), "both": (snr, snr), "none": (None, None)}
    cases = {k: cases[k] for k in (*s.noise_cases, "none")}
    robust = IdentConfig(layout="jump-free", duration_s=s.duration_s, n_copies=s.n_copies).robust()
    ms = dict(excitation="multisine", f1_hz=4.5, duration_s_total=s.multisine_duration_s)
    seeds = [int(x) for x in s.noise_seeds]
    multisine_configs = {
        "chirp": [robust],
        "multisine": [IdentConfig(n_harmonics="auto", multipliers_from="data", **ms).robust()],
        f"chirp, SNR {snr:g}": [dataclasses.replace(robust, output_snr=snr, seed=x) for x in seeds],
        f"multisine, SNR {snr:g}": [IdentConfig(output_snr=snr, seed=x, n_harmonics="auto",
                                                multipliers_from="data", **ms).robust() for x in seeds],
    }
    groups = {
        "noise": ident_tasks(noise_configs(robust, cases, s.noise_seeds), s.noise_hz,
                             theory_path=theory, htf_dir=store.out / "htf"),
        "multisine": ident_tasks(multisine_configs, s.multisine_hz, theory_path=theory,
                                 htf_dir=store.out / "htf"),
    }
    keyed = {f"{group}_{sweep_key(t['case'], t['config']['seed'])}": t
             for group, ts in groups.items() for t in ts}
    # the noise group's output-noise and noise-free chirps are the multisine group's chirps:
    # each identification runs once
    unique, source = merge_same_identifications(keyed)
    tasks.update({k: (ident_rows, (t,)) for k, t in unique.items()})
    # every identification at once, the longest first (the multiplier searches, the noise
    # runs' GCV, the layouts' whole records), so that no long case starts last and runs alone
    tasks = dict(sorted(tasks.items(), key=lambda kv: ("data-multiplier" not in kv[0],
                                                        not kv[0].startswith(("noise", "multisine")),
                                                        "layout" not in kv[0])))
    done = store.run_cases(tasks, executor, bar("cases"))
    for key, task in keyed.items():
        made = unique[source[key]]["htf_path"]
        if made and task["htf_path"] and task["htf_path"] != made:
            shutil.copyfile(made, task["htf_path"])
    noise_rows, multisine_rows = ([row for k in keyed if k.startswith(group + "_")
                                   for row in rows_of(keyed[k], done[source[k]])]
                                  for group in ("noise", "multisine"))

    htf_paths = {k: store.htf_path(k) for k in paper}
    htf_paths.update({f"layout_{k}": store.htf_path(f"layout_{k}") for k in layouts})
    htf_paths["theory"] = store.htf_path("theory")
    log("3/3 sinusoid sweeps, 1 Hz sinusoid and step")
    sweep_rows = store.case("sinusoid_sweep", lambda: sinusoid_sweep(
        htf_paths, s.sweep_hz, executor=executor, progress=bar("frequencies")))
    fig9 = (str(store.data_path("fig9_sinusoid")), str(store.data_path("fig9_step")))
    tests = store.run_cases(
        {f"tests_{name}": (prediction_case, (str(path), *(fig9 if name == fig_key else ())))
         for name, path in htf_paths.items()}, executor, bar("predictions"))
    tests = {name: tests[f"tests_{name}"] for name in htf_paths}

    summary.update(_summarise(s, store, paper, layouts, sweep_rows, tests, noise_rows))
    summary.update(_summarise_multisine(multisine_rows, noise_rows))
    summary["elapsed_s"] = time.perf_counter() - t_start
    store.write_text(out / "summary.json", json.dumps(summary, indent=1))
    store.write_text(out / "summary.md", summary_markdown(summary))
    if figures:
        log("figures")
        from .figures import make_figures
        make_figures(out, summary, store, settings=s)
    log(f"done in {summary['elapsed_s']:.0f} s: {out / 'summary.md'}")
    return summary


def _median(rows, name, fmax):
    v = [r["e_rms_percent"] for r in rows if r["htf"] == name and r["f_hz"] <= fmax]
    return float(np.median(v)) if v else float("nan")


def _summarise(s, store, paper, layouts, sweep_rows, tests, noise_rows):
    from .compare import compare_htfs

    out = {}
    out["sinusoid_sweep"] = [
        {"chirp_max_hz": paper[r["htf"]].f1_hz, "n_harmonics": paper[r["htf"]].n_harmonics,
         "f_hz": r["f_hz"], "e_rms_percent": r["e_rms_percent"]}
        for r in sweep_rows if r["htf"] in paper]
    out["sweep_medians"] = [
        {"chirp_max_hz": cfg.f1_hz, "n_harmonics": cfg.n_harmonics,
         "median_e_rms_percent": _median(sweep_rows, k, np.inf),
         "median_above_5hz_percent": float(np.median([r["e_rms_percent"] for r in sweep_rows
                                                     if r["htf"] == k and r["f_hz"] > 5] or [np.nan]))}
        for k, cfg in paper.items()]
    ref = figure_key(paper)
    nh_ref = paper[ref].n_harmonics
    out["sinusoid_1hz"] = {"n_harmonics": nh_ref, "e_rms_percent": tests[ref]["sinusoid_1hz"]}
    out["step"] = {"n_harmonics": nh_ref, "e_rms_percent": tests[ref]["step"]}
    out["layouts"] = []
    for key, cfg in layouts.items():
        name = f"layout_{key}"
        ident = json.loads((store.out / "cases" / f"ident_{name}.json").read_text())
        out["layouts"].append({
            "layout": cfg.layout, "name": key,
            "estimator": "segments" if cfg.windows else (
                "whole record, multiplier from data" if cfg.multipliers_from == "data" else "whole record"),
            "gap_s": cfg.gap_s, "taper_s": cfg.taper_s, "alternate_sign": cfg.alternate_sign,
            "e_rms_1hz_percent": tests[name]["sinusoid_1hz"],
            "e_rms_median_le_5hz_percent": _median(sweep_rows, name, 5.0),
            "e_rms_step_percent": tests[name]["step"],
            "training_e_rms_percent": ident["training_e_rms_percent"]})
    out["noise"] = noise_rows
    out["noise_medians"] = {c: float(np.median([r["e_rms_percent"] for r in noise_rows if r["case"] == c]))
                            for c in sorted({r["case"] for r in noise_rows})}
    th = HTF.load(store.htf_path("theory"))
    comparison = {}
    for key in ("layout_paper", "layout_jump-free", "layout_jump-free-gaps"):
        if key in tests:
            cmp_ = compare_htfs(HTF.load(store.htf_path(key)), th, band_hz=5.0)
            comparison[key.replace("layout_", "")] = cmp_.to_dict()
    out["theory"] = {
        "n_harmonics": s.theory_n_harmonics,
        "e_rms_1hz_percent": tests["theory"]["sinusoid_1hz"],
        "e_rms_step_percent": tests["theory"]["step"],
        "sinusoid_sweep": [{"f_hz": r["f_hz"], "e_rms_percent": r["e_rms_percent"]}
                           for r in sweep_rows if r["htf"] == "theory"],
        "median_e_rms_percent": _median(sweep_rows, "theory", np.inf),
        "identified_vs_model": comparison,
    }
    return out


def _summarise_multisine(rows, noise_rows) -> dict:
    """Median E_rms per case and frequency, and the coverage of the 2-sigma bands."""
    out = {"multisine": {}, "uncertainty": {}}
    for case in dict.fromkeys(r["case"] for r in rows):
        sel = [r for r in rows if r["case"] == case]
        out["multisine"][case] = {
            "e_rms_percent": {f"{f:g}": float(np.median([r["e_rms_percent"] for r in sel if r["f_hz"] == f]))
                              for f in dict.fromkeys(r["f_hz"] for r in sel)},
            "median_e_rms_percent": float(np.median([r["e_rms_percent"] for r in sel])),
            "alpha": float(np.median([r["alpha"] for r in sel])),
            "n_harmonics": sorted({int(r["n_harmonics"]) for r in sel})}
        limits = {r["limit"] for r in sel if r.get("limit")}
        if limits:
            out["multisine"][case]["limit"] = sorted(limits)[0]
    for case in dict.fromkeys(r["case"] for r in noise_rows + rows):
        cov = [r["coverage_2sigma"] for r in noise_rows + rows if r["case"] == case and "coverage_2sigma" in r]
        if cov:
            out["uncertainty"][case] = {"coverage_2sigma_median": float(np.median(cov)),
                                        "coverage_2sigma_min": float(np.min(cov)),
                                        "coverage_2sigma_max": float(np.max(cov))}
            cov_n = [r["coverage_2sigma_noise"] for r in noise_rows + rows
                     if r["case"] == case and "coverage_2sigma_noise" in r]
            if cov_n:
                out["uncertainty"][case].update(coverage_2sigma_noise_median=float(np.median(cov_n)),
                                                coverage_2sigma_noise_min=float(np.min(cov_n)),
                                                coverage_2sigma_noise_max=float(np.max(cov_n)))
    return out


def summary_markdown(summary: dict) -> str:
    L = ["# vhop reproduce: summary", ""]
    L += ["| quantity | paper | ours |", "|---|---|---|"]
    L.append(f"| E_rms, 1 Hz sinusoid, n_h = {summary['sinusoid_1hz']['n_harmonics']}, paper layout | "
             f"3.3 % | {summary['sinusoid_1hz']['e_rms_percent']:.2f} % |")
    L.append(f"| E_rms, step 0.01 after cycle 200 (100 periods) | 68 % | {summary['step']['e_rms_percent']:.1f} % |")
    th = summary["theory"]
    L.append(f"| model-based HTF (n_h = {th['n_harmonics']}): 1 Hz / step | not available | "
             f"{th['e_rms_1hz_percent']:.2f} % / {th['e_rms_step_percent']:.1f} % |")
    L += ["", "## Chirp layouts and estimators (n_h = 21, 0-5 Hz chirp)", "",
          "| layout | estimator | gap (s) | taper (s) | signs | 1 Hz (%) | median f <= 5 Hz (%) | step (%) | training fit (%) |",
          "|---|---|---|---|---|---|---|---|---|"]
    for r in summary["layouts"]:
        signs = "alternating" if r.get("alternate_sign") else "same"
        L.append(f"| {r['layout']} | {r['estimator']} | {r['gap_s']:g} | {r['taper_s']:g} | {signs} | "
                 f"{r['e_rms_1hz_percent']:.2f} | {r['e_rms_median_le_5hz_percent']:.2f} | "
                 f"{r['e_rms_step_percent']:.1f} | {r['training_e_rms_percent']:.2f} |")
    L += ["", "## Sinusoid sweep (Fig. 8), paper layout: median E_rms", "",
          "| chirp | n_h | median over all f (%) | median f > 5 Hz (%) |", "|---|---|---|---|"]
    for r in summary["sweep_medians"]:
        L.append(f"| 0-{r['chirp_max_hz']:g} Hz | {r['n_harmonics']} | {r['median_e_rms_percent']:.2f} | "
                 f"{r['median_above_5hz_percent']:.2f} |")
    L.append(f"| model-based HTF | {th['n_harmonics']} | {th['median_e_rms_percent']:.2f} | |")
    L += ["", "## Noise on the identification data (Fig. 11), SNR 12.5, jump-free chirps, noise-robust estimator: median E_rms over f <= 1 Hz", ""]
    L += ["| case | median (%) |", "|---|---|"]
    for c, v in summary["noise_medians"].items():
        L.append(f"| {c} | {v:.2f} |")
    if "multisine" in summary:
        L += ["", "## Multisine against chirps (equal duration, rms 0.0707 N; median E_rms over seeds)", ""]
        freqs = next(iter(summary["multisine"].values()))["e_rms_percent"]
        L += ["| case | n_h | alpha | " + " | ".join(f"{f} Hz (%)" for f in freqs) + " | median (%) |",
              "|---|---|---|" + "---|" * (len(freqs) + 1)]
        for case, r in summary["multisine"].items():
            nh = "/".join(str(n) for n in r.get("n_harmonics", []))
            L.append(f"| {case} | {nh} | {r['alpha']:.2g} | "
                     + " | ".join(f"{v:.3f}" for v in r["e_rms_percent"].values())
                     + f" | {r['median_e_rms_percent']:.3f} |")
        L += [""] + [f"- {case}: {r['limit']}" for case, r in summary["multisine"].items()
                     if r.get("limit")]
        L += ["", "## Uncertainty: model-based G_k (|k| <= 2, 0.3-4.5 Hz) within 2 G_std "
              "(complex Gaussian: 98.2 %)", "",
              "G_std is the total; its noise part is G_std_noise where the record tells "
              "noise from distortion (a chirp record: by the white noise above the band).", "",
              "| case | median | min | max | noise part: median (min-max) |",
              "|---|---|---|---|---|"]
        for case, r in summary["uncertainty"].items():
            noise = (f"{100 * r['coverage_2sigma_noise_median']:.1f} % "
                     f"({100 * r['coverage_2sigma_noise_min']:.1f}-"
                     f"{100 * r['coverage_2sigma_noise_max']:.1f} %)"
                     if "coverage_2sigma_noise_median" in r else "-")
            L.append(f"| {case} | {100 * r['coverage_2sigma_median']:.1f} % | "
                     f"{100 * r['coverage_2sigma_min']:.1f} % | {100 * r['coverage_2sigma_max']:.1f} % "
                     f"| {noise} |")
    L += ["", "## Identified against model-based G_k (median relative error over |nu| <= 5 Hz)", ""]
    for name, cmp_ in th["identified_vs_model"].items():
        cells = ", ".join(f"k={r['k']}: {100 * r['median_relative_error']:.1f} %" for r in cmp_["per_harmonic"]
                          if abs(r["k"]) <= 3)
        L.append(f"- {name}: {cells}")
    L += ["", f"Run time: {summary.get('elapsed_s', float('nan')):.0f} s.", ""]
    return "\n".join(L)
