"""Identification and prediction experiments on the simulated VHOP (paper eq. 20, Figures 7-11).

Protocol: the hopper is on its limit cycle when the test input starts at
``t = 0``; sinusoids are judged after ``settle_s`` (10 slow time constants)
over a window of whole hopping periods that is also (nearly) a whole number
of input periods; every record runs ``tail_s`` past its window, so the
prediction inside it does not see the record's end.
"""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Literal, NamedTuple, get_args

import numpy as np

from estimation import HTF, Record, chirp_train, e_rms, estimate_htf
from estimation.metrics import periodic_part_removed
from estimation.htf import check_n_harmonics
from estimation.atomic import atomic_write
from estimation.estimator import EstimateInfo
from estimation.options import EstimatorOptions, InputNoise, ResidueForm
from estimation.regularisation import Smoothness
from estimation.signals import LAYOUTS, WIDE_ABOVE_HZ, Layout, multisine, sinusoid, step
from vhop_casadi import VhopParams

from .vhop_data import hopping_orbit, vhop_record, vhop_response

Excitation = Literal["chirp", "multisine"]
EXCITATIONS = get_args(Excitation)
MultipliersFrom = Literal["model", "data"]
MULTIPLIERS_FROM = get_args(MultipliersFrom)


@dataclass(frozen=True)
class IdentConfig:
    """One identification run: the chirp design and the estimator settings.

    Frequencies in Hz, times in s. ``band_hz=None`` uses ``f1_hz + 10``: the
    unknowns reach past the chirp so that the input's leakage and the
    jumps' broadband content have somewhere to go. The defaults (``alpha``
    1e-7 Hz^4, band ``f1 + 10``) were chosen on the VHOP from alpha in
    1e-9..1e-7 and band f1 + 5 or f1 + 10, for the paper's, the jump-free and
    the gapped layouts (1 Hz E_rms 2.6 %, 0.87 %, 0.36 %), with a uniform
    penalty and no peak prior. On noisy data use :meth:`robust`: ``alpha``
    by GCV, relative smoothness and the peak prior.

    ``excitation="multisine"`` replaces the chirps by the periodic design of
    :func:`estimation.signals.multisine` over ``duration_s_total`` seconds
    (lead-in included), at ``multisine_rms`` N over 0-``f1_hz`` Hz.
    ``multisine_realisations`` and ``multisine_periods`` split it into ``M``
    realisations of ``P`` steady blocks each. ``n_harmonics="auto"`` lets the
    data choose (see :func:`estimation.estimate_htf`).
    ``input_noise="correct"`` takes the input noise's expected part off the
    normal equations (see :func:`estimation.estimate_htf`).
    """

    f1_hz: float = 5.0
    duration_s: float = 20.0
    n_copies: int = 21
    layout: Layout = "paper"
    gap_s: float = 0.0
    taper_s: float = 0.0
    alternate_sign: bool = False
    n_harmonics: int = 21
    alpha: float | str = 1e-7
    smoothness: Smoothness = "uniform"
    peak_prior: bool = False
    band_hz: float | None = None
    transient: bool = True
    multipliers_from: MultipliersFrom = "model"
    windows: int | None = None
    fs: float = 1000.0
    input_snr: float | None = None
    output_snr: float | None = None
    seed: int = 0
    excitation: Excitation = "chirp"
    duration_s_total: float = 440.0
    multisine_rms: float = 0.1 / np.sqrt(2)
    design_seed: int = 0
    input_noise: InputNoise = "ignore"
    multisine_realisations: int = 1
    multisine_periods: int = 1
    residues: bool | str = "auto"
    shrink: bool = True
    residue_form: ResidueForm = "factored"

    def __post_init__(self):
        for name, allowed in (("layout", LAYOUTS), ("excitation", EXCITATIONS),
                              ("multipliers_from", MULTIPLIERS_FROM)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name}={getattr(self, name)!r} must be one of {allowed}")
        if self.n_harmonics != "auto":
            check_n_harmonics(self.n_harmonics)
        self.estimator_options()  # the estimator's fields, checked where they are checked

    def estimator_options(self, floquet_multipliers=None) -> EstimatorOptions:
        """The :class:`~estimation.options.EstimatorOptions` of this run, with the free
        response on ``floquet_multipliers``; a wide design's bands are left to its record
        (``estimate_htf`` reads them)."""
        return EstimatorOptions(
            alpha=self.alpha, band_hz=None if self.wide and self.band_hz is None else self.band,
            floquet_multipliers=floquet_multipliers, windows=self.windows,
            transient=self.transient, smoothness=self.smoothness, peak_prior=self.peak_prior,
            input_noise=self.input_noise, seed=self.seed, residues=self.residues,
            shrink=self.shrink, residue_form=self.residue_form)

    @property
    def band(self) -> float:
        """Input band of the unknowns (Hz).

        A multisine's lines end at ``f1_hz`` (margin 0.1 Hz). With noise on the
        input the chirp's margin shrinks from 10 Hz to 1 Hz: past the chirp the
        input holds only noise, and unknowns multiplying noise regressors
        absorb the output (at SNR 12.5, 1 Hz E_rms 60-90 % with a 10 Hz
        margin, 2-4 % with 1 Hz).
        """
        if self.band_hz is not None:
            return float(self.band_hz)
        if self.excitation == "multisine":
            return self.f1_hz + 0.1
        return self.f1_hz + (1.0 if self.input_snr is not None else 10.0)

    @property
    def wide(self) -> bool:
        """A multisine past ``WIDE_ABOVE_HZ``: lines dense below 5 Hz, log-spaced above."""
        return self.excitation == "multisine" and self.f1_hz > WIDE_ABOVE_HZ

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def robust(self, **changes) -> "IdentConfig":
        """This config with the noise-robust estimator, the estimator's own defaults (GCV
        ``alpha``, relative smoothness, peak prior: :class:`EstimatorOptions`), and
        ``changes``."""
        own = EstimatorOptions()
        return dataclasses.replace(self, **{**{k: getattr(own, k) for k in ROBUST_FIELDS},
                                            **changes})


def _noisy(x, snr, rng):
    """``x`` plus white Gaussian noise at ``SNR = (rms x / rms noise)^2``."""
    if snr is None:
        return x
    if not snr > 0:
        raise ValueError(f"snr={snr} must be > 0")
    sigma = np.sqrt(np.mean(x ** 2) / snr)
    return x + rng.normal(0.0, sigma, size=x.shape)


ROBUST_FIELDS = ("alpha", "smoothness", "peak_prior")  # IdentConfig.robust: the estimator's own

# IdentConfig fields that do not change the record
ESTIMATOR_FIELDS = ("n_harmonics", "alpha", "smoothness", "peak_prior", "band_hz", "transient",
                    "multipliers_from", "windows", "input_noise", "residues", "shrink",
                    "residue_form")


def identification_record(cfg: IdentConfig, params: VhopParams | None = None) -> Record:
    """The VHOP's response to the chirp train of ``cfg`` (noise added if asked)."""
    params = VhopParams() if params is None else params
    # the noise-free record depends only on the input design: the noise runs share it
    design = dataclasses.replace(cfg, input_snr=None, output_snr=None, seed=0,
                                 **{f.name: f.default for f in dataclasses.fields(IdentConfig)
                                    if f.name in ESTIMATOR_FIELDS})
    rec = _clean_record(design, params)
    if cfg.input_snr is None and cfg.output_snr is None:
        return rec
    # Noise on the measurements only: the hopper was driven by the clean input.
    rng = np.random.default_rng(cfg.seed)
    u = _noisy(rec.u, cfg.input_snr, rng)
    y = _noisy(rec.y, cfg.output_snr, rng)
    meta = dict(rec.metadata, input_snr=cfg.input_snr, output_snr=cfg.output_snr, seed=cfg.seed)
    return Record(rec.t, u, y, rec.period, meta, rec.steady)


@lru_cache(maxsize=4)
def _clean_record(cfg: IdentConfig, params: VhopParams) -> Record:
    """The noise-free record of ``cfg``'s input design (cached; its arrays are read-only)."""
    if cfg.excitation == "multisine":
        ms = multisine(period=params.period, duration_s=cfg.duration_s_total, f_max_hz=cfg.f1_hz,
                       rms=cfg.multisine_rms, fs=cfg.fs, seed=cfg.design_seed,
                       realisations=cfg.multisine_realisations, periods=cfg.multisine_periods)
        rec = vhop_record(ms.u, fs=cfg.fs, params=params,
                          metadata={"multisine": ms.settings,
                                    "steady_windows_s": ms.steady_windows_s,
                                    "steady_realisations": ms.steady_realisations})
    else:
        train = chirp_train(period=params.period, f1_hz=cfg.f1_hz, fs=cfg.fs, layout=cfg.layout,
                            duration_s=cfg.duration_s, n_copies=cfg.n_copies,
                            gap_s=cfg.gap_s, taper_s=cfg.taper_s, alternate_sign=cfg.alternate_sign)
        rec = vhop_record(train.u, fs=cfg.fs, params=params,
                          metadata={"chirp": train.settings, "copy_starts_s": train.starts_s.tolist(),
                                    "copy_phases": train.phases.tolist()})
    for a in (rec.t, rec.u, rec.y):
        a.setflags(write=False)
    return rec


class Identification(NamedTuple):
    """What :func:`identify` returns (unpacks as ``htf, info, record``)."""

    htf: HTF
    info: EstimateInfo
    record: Record


def identify(cfg: IdentConfig, params: VhopParams | None = None,
             record: Record | None = None) -> Identification:
    """Identify the VHOP's HTF with ``cfg``; returns an :class:`Identification`.

    With ``cfg.transient`` the free response at the record's wrap is
    modelled on the orbit's Floquet multipliers: from the monodromy
    (``multipliers_from="model"``) or estimated from the record alone
    (``"data"``, as for a robot).
    ``cfg.windows = n`` with ``transient=False`` is the naive estimate that
    treats ``n`` equal segments as independent realisations.
    """
    from vhop_casadi.stability import stability

    params = VhopParams() if params is None else params
    rec = identification_record(cfg, params) if record is None else record
    mu = None
    if cfg.transient and cfg.multipliers_from == "data":
        mu = "auto"
    elif cfg.transient:
        _, lc = hopping_orbit(params)
        m = stability(lc).multipliers
        mu = m[np.abs(m) > 1e-9]
    htf, info = estimate_htf(rec, cfg.n_harmonics, cfg.estimator_options(mu))
    htf.metadata["ident"] = cfg.to_dict()
    return Identification(htf, info, rec)


@dataclass
class PredictionResult:
    """Measured and predicted output of one test, and E_rms over its window."""

    name: str
    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    yhat: np.ndarray
    window: tuple
    e_rms_percent: float
    extra: dict = field(default_factory=dict)

    def save(self, path, t_range=None) -> Path:
        """``.npz`` of the samples with ``t`` in ``t_range = (t0, t1)`` (s; default all)."""
        sel = np.ones(len(self.t), bool) if t_range is None else (
            (self.t >= t_range[0]) & (self.t < t_range[1]))
        return atomic_write(path, lambda fh: np.savez(
            fh, t=self.t[sel], u=self.u[sel], y=self.y[sel], yhat=self.yhat[sel],
            window=np.asarray(self.window, float), e_rms_percent=self.e_rms_percent,
            name=self.name, extra=json.dumps(self.extra)))

    @classmethod
    def load(cls, path) -> "PredictionResult":
        with np.load(path) as f:
            return cls(str(f["name"]), f["t"], f["u"], f["y"], f["yhat"], tuple(f["window"]),
                       float(f["e_rms_percent"]), json.loads(str(f["extra"])))

    def plot(self, ax=None, span_s: float = 6.0):
        """Measured and predicted output over the first ``span_s`` seconds of the window."""
        import matplotlib.pyplot as plt

        if ax is None:
            _, ax = plt.subplots(figsize=(8, 3.5))
        a, b = self.window
        sel = (self.t >= a) & (self.t < min(b, a + span_s))
        ax.plot(self.t[sel], 1e3 * self.y[sel], label="measured (simulation)")
        ax.plot(self.t[sel], 1e3 * self.yhat[sel], "--", label="HTF prediction")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("y = h - h_lc (mm)")
        ax.set_title(f"{self.name}: E_rms = {self.e_rms_percent:.2f} %")
        ax.legend()
        return ax


def _test_response(signal, a, b, params, fs, tail_s):
    """``(t, u, y, (a, b))`` of the VHOP under ``signal(t)`` until ``b + tail_s``; read-only
    arrays, since the callers cache them and share them with every caller."""
    t = np.arange(int(round((b + tail_s) * fs))) / fs
    u = signal(t)
    y, _ = vhop_response(u, fs=fs, params=params)
    for x in (t, u, y):
        x.setflags(write=False)
    return t, u, y, (a, b)


def steady_window_periods(f_hz: float, period: float, *, lo: int = 90, hi: int = 130) -> int:
    """A number of hopping periods in ``[lo, hi]`` closest to a whole number of input periods."""
    n = np.arange(lo, hi + 1)
    cycles = n * period * f_hz
    return int(n[np.argmin(np.abs(cycles - np.round(cycles)) / np.maximum(np.round(cycles), 1))])


@lru_cache(maxsize=64)
def _sinusoid_test(f_hz, amplitude, params, fs, settle_s, tail_s):
    b = settle_s + steady_window_periods(f_hz, params.period) * params.period
    return _test_response(lambda t: sinusoid(t, f_hz, amplitude), settle_s, b, params, fs, tail_s)


def sinusoid_test(htf: HTF, f_hz: float, *, amplitude: float = 0.1,
                  params: VhopParams | None = None, fs: float = 1000.0, settle_s: float = 20.0,
                  tail_s: float = 10.0) -> PredictionResult:
    """Steady-state response to ``amplitude sin(2 pi f t)`` against the HTF's prediction.

    The prediction is the HTF's exact steady-state response
    (:meth:`estimation.HTF.steady_sinusoid`): no FFT window, so E_rms has no
    leakage floor of its own. ``yhat`` outside the window is that steady
    state too (it does not show the start-up transient).
    """
    params = VhopParams() if params is None else params
    t, u, y, (a, b) = _sinusoid_test(float(f_hz), float(amplitude), params, float(fs),
                                     float(settle_s), float(tail_s))
    yhat = htf.steady_sinusoid(float(f_hz), t, amplitude=float(amplitude))
    sel = (t >= a) & (t < b)
    ys, yhats = y[sel], yhat[sel]
    if params.clock == "touchdown":  # its phase offset from the start is no response (SPEC 14)
        ia = int(round(a * fs))
        whole = slice(ia, ia + int(round((b - a) * fs)))  # whole periods of the window
        ys, yhats = (periodic_part_removed(v[whole], params.period * fs) for v in (y, yhat))
    return PredictionResult(f"sinusoid {f_hz:g} Hz", t, u, y, yhat, (a, b), e_rms(ys, yhats),
                            {"f_hz": float(f_hz)})


@lru_cache(maxsize=8)
def _step_test(amplitude, after_cycles, judge_periods, params, fs, tail_s):
    a = after_cycles * params.period
    b = a + judge_periods * params.period
    return _test_response(lambda t: step(t, a, amplitude), a, b, params, fs, tail_s)


def step_test(htf: HTF, *, amplitude: float = 0.01, after_cycles: int = 200,
              judge_periods: int = 100, params: VhopParams | None = None, fs: float = 1000.0,
              tail_s: float = 10.0) -> PredictionResult:
    """The step applied after the 200th cycle, judged over the 100 periods from it on."""
    params = VhopParams() if params is None else params
    t, u, y, (a, b) = _step_test(float(amplitude), int(after_cycles), int(judge_periods), params,
                                 float(fs), float(tail_s))
    yhat = htf.predict(u, fs=fs)
    sel = (t >= a) & (t < b)
    return PredictionResult(f"step {amplitude:g} after cycle {after_cycles}", t, u, y, yhat, (a, b),
                            e_rms(y[sel], yhat[sel]))


def training_fit(htf: HTF, record: Record) -> PredictionResult:
    """The HTF's prediction of its own identification record (Fig. 7)."""
    yhat = htf.predict(record.u, fs=record.fs, t0=record.t[0])
    kept = slice(None) if record.missing is None else ~record.missing  # dropped: not judged
    return PredictionResult("training fit", record.t, record.u, record.y, yhat,
                            (record.t[0], record.t[-1] + record.dt),
                            e_rms(record.y[kept], yhat[kept]))
