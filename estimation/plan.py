"""A plan before the experiment: what a design will give on a robot's noise (SPEC 13).

A quiet record (the robot on its cycle with no input) gives the output noise's
spectrum. The plan runs the estimator itself on the design's input with a noise of
that spectrum (Gaussian, seeded, as long as the design) added to a pilot HTF's
response to it (or to nothing): the ``G_std`` it reports is the one the real
experiment's estimate will report, from the same equations (the normal matrix of the
design's lines, the noise on its detection lines, the regularisation), and with a
pilot the 0.1 N sinusoids' expected E_rms follow from it (:meth:`HTF.predict` with
``return_std``). Without a pilot there is no response to choose ``alpha`` by, and the
plan's estimate uses a fixed small one (``NO_PILOT_ALPHA``): its ``G_std`` is then the
lines' own, which the regularised estimate lowers a little.
"""
from __future__ import annotations

import numpy as np
import scipy.integrate
import scipy.signal

from .errors import VhopError
from .excitation import design_input, match_design
from .record import Record, csv_header, read_csv

PLAN_FREQUENCIES_HZ = (0.2, 0.3, 0.5, 0.7, 1.0, 1.5, 2.0, 3.0, 4.0)
SINE_AMPLITUDE = 0.1  # N: the sinusoids whose E_rms a plan predicts
NO_PILOT_ALPHA = 1e-6  # Hz^4: the plan's alpha without a pilot (the lines' own G_std)
NO_PILOT_HARMONICS = 13
PLAN_DRAWS = 3
WELCH_SEGMENT_S = 60.0  # the noise spectrum's resolution: 1/60 Hz (Hann, half overlap) ...
WELCH_SEGMENTS = 15  # ... or coarser, for at least 15 segments: a spectrum read off fewer
# scatters line by line, and the estimator, reading the noise as a typical level, sees
# the planned noise lower than it is (one 60 s segment: G_std 0.56 of the estimate's)
SHAPE_STEP_HZ = 0.05  # the shaped design's gain curve: one value per 0.05 Hz
SINE_S = 60.0  # length of the sinusoid inputs; E_rms is judged on their last half


def load_quiet(path, period: float) -> Record:
    """A quiet record from ``path``: a CSV with columns ``t,y`` (or ``t,u,y`` with ``u``
    zero), or a record's ``.npz``."""
    from pathlib import Path

    if Path(path).suffix != ".csv" or "u" in csv_header(path):
        return Record.load(path, period=period)
    columns = read_csv(path, ("t", "y"))
    return Record(columns["t"], np.zeros_like(columns["y"]), columns["y"], period,
                  {"source": str(path)})


def quiet_output(rec: Record) -> np.ndarray:
    """The quiet record's output (``y``), refused if it had an input (``u`` not zero) or
    dropped samples."""
    if np.any(rec.u != 0):
        raise VhopError(f"a quiet record has no input: its u is not zero (rms {np.std(rec.u):.3g}); "
                        "record the robot on its cycle with the input off")
    if rec.n_missing:
        raise VhopError(f"the quiet record drops {rec.n_missing} samples: the noise spectrum "
                        "needs a whole record")
    return rec.y - np.mean(rec.y)


def noise_spectrum(y, fs: float):
    """``(f_hz, psd)``: the one-sided power spectral density of ``y`` (units^2 / Hz), by
    Welch's method with Hann segments of ``WELCH_SEGMENT_S``, or shorter for
    ``WELCH_SEGMENTS`` of them (half overlap)."""
    n = min(int(WELCH_SEGMENT_S * fs), int(2 * len(y) / (WELCH_SEGMENTS + 1)))
    if n < 16:
        raise VhopError(f"the quiet record's {len(y)} samples are too few for a noise spectrum")
    return scipy.signal.welch(y, fs=fs, window="hann", nperseg=n, detrend="linear")


def coloured_noise(f_hz, psd, n: int, fs: float, seed: int) -> np.ndarray:
    """``n`` samples of Gaussian noise with the one-sided spectrum ``psd`` at ``f_hz``:
    unit white noise (one-sided PSD ``2 / fs``) shaped by ``sqrt(psd fs / 2)``."""
    w = np.random.default_rng(seed).standard_normal(n)
    f = np.fft.rfftfreq(n, 1 / fs)
    gain = np.sqrt(np.interp(f, f_hz, psd) * fs / 2)
    return np.fft.irfft(np.fft.rfft(w) * gain, n)


def periodic_output(htf, u_block: np.ndarray, fs: float) -> np.ndarray:
    """The steady-state output of ``htf`` to ``u_block`` repeated (a block of whole orbit
    periods): ``Y[l] = sum_k G_k(w_l) U[l - k K]`` on the block's DFT grid, ``K`` its
    periods, exact on its lines (:meth:`HTF.predict`'s grid does not hold them, and its
    leakage onto the detection lines would read as noise)."""
    L = len(u_block)
    K = int(round(L / (htf.period * fs)))
    U = np.fft.fft(u_block)
    w = 2 * np.pi * np.fft.fftfreq(L, 1 / fs)
    Y = np.zeros(L, complex)
    for k in htf.harmonics:
        Y += htf.evaluate(int(k), w) * np.roll(U, int(k) * K)
    return np.fft.ifft(Y).real


def planned_record(design: dict, noise: np.ndarray, pilot=None) -> Record:
    """The design's record as the plan imagines it: its input, the pilot's response to
    it (none without one; the lead-in's from rest, each steady block's exact) and
    ``noise``, matched to the design."""
    u = design_input(design)
    fs = float(design["fs"])
    y = noise[:len(u)].copy()
    rec = Record.from_arrays(u, y, fs=fs, period=float(design["period"]), metadata={"source": "plan"})
    rec = match_design(rec, design)
    if pilot is not None:
        response = pilot.predict(u, fs=fs)
        for a_s, b_s in rec.steady.windows_s:
            a, b = int(round(a_s * fs)), int(round(b_s * fs))
            response[a:b] = periodic_output(pilot, u[a:b], fs)
        rec.y = rec.y + response
    return rec


def sine_e_rms(htf, pilot, fs: float, frequencies=PLAN_FREQUENCIES_HZ) -> dict:
    """Expected E_rms (%) of ``SINE_AMPLITUDE`` sinusoids at ``frequencies`` (Hz) predicted
    by ``htf``: the rms of its prediction's standard deviation over the pilot's response,
    on the last half of ``SINE_S``."""
    t = np.arange(int(SINE_S * fs)) / fs
    late = t >= SINE_S / 2
    out = {}
    for f in frequencies:
        u = SINE_AMPLITUDE * np.sin(2 * np.pi * f * t)
        _, std = htf.predict(u, fs=fs, return_std=True)
        y = pilot.predict(u, fs=fs)
        out[float(f)] = float(100 * np.sqrt(np.mean(std[late] ** 2)) / np.sqrt(np.mean(y[late] ** 2)))
    return out


def noise_shape(quiet: Record, f_max_hz: float, pilot=None, *, step_hz: float = SHAPE_STEP_HZ):
    """``(f_hz, gain)``: line amplitudes that put a design's power where ``quiet``'s noise
    is, for :func:`~estimation.signals.multisine`'s ``shape``.

    The error of ``G_0`` at a line is about ``sqrt(S(f)) / |U(f)|`` (``S`` the output
    noise's spectrum), and a sinusoid's E_rms that over ``|G_0(f)|``: amplitudes
    proportional to ``sqrt(S(f)) / |G_0(f)|`` (the ``pilot``'s; without one
    ``sqrt(S(f))``) make it the same at every line, the least worst case for a given rms.
    Sampled every ``step_hz`` from 0 to ``f_max_hz``.
    """
    f_hz, psd = noise_spectrum(quiet_output(quiet), quiet.fs)
    f = np.arange(0.0, f_max_hz + step_hz, step_hz)
    gain = np.sqrt(np.interp(f, f_hz, psd))
    if pilot is not None:
        g0 = np.abs(pilot.evaluate(0, 2 * np.pi * np.maximum(f, f_hz[1])))
        if not np.all(g0 > 0):
            raise VhopError(f"the pilot HTF's G_0 is zero at {f[g0 <= 0][0]:g} Hz: it does not "
                            f"cover the band 0-{f_max_hz:g} Hz")
        gain = gain / g0
    if not np.all(gain > 0):
        raise VhopError("the quiet record's noise spectrum is zero in the band: no shape")
    return f.tolist(), (gain / gain.max()).tolist()


def plan(design: dict, quiet: Record, pilot=None, *, seed: int = 0, n_harmonics="auto",
         draws: int = PLAN_DRAWS, options=None):
    """``(htf, info)``: the estimate a design will give on the noise of ``quiet``.

    Parameters
    ----------
    design : dict
        The design (``vhop excite``'s JSON, checked).
    quiet : Record
        The robot on its cycle with no input (``u`` zero), at the design's rate and
        period; any length (its spectrum is what is used).
    pilot : HTF or None
        A first estimate of the robot: the planned record holds its response, the
        estimate is the estimator's defaults, and ``info["e_rms_percent"]`` the expected
        E_rms of 0.1 N sinusoids (0.2-4 Hz). Without it the record is noise alone,
        estimated with ``NO_PILOT_HARMONICS`` harmonics at ``NO_PILOT_ALPHA``.
    seed : int
        The first noise draw's seed (the others follow it).
    draws : int
        Noise draws estimated; ``G_std`` is their rms (one draw's scatters by about 20 %
        on a 120 s record, its noise read off some 40 detection lines).
    n_harmonics : int or "auto"
        With a pilot, the estimate's (as :func:`estimate_htf`); without, ``"auto"`` is
        ``NO_PILOT_HARMONICS``.
    options : EstimatorOptions or None
        The estimator's options (default: ``vhop identify --data``'s, the slow
        multiplier from the record).
    """
    from .estimator import estimate_htf
    from .options import EstimatorOptions

    fs, T = float(design["fs"]), float(design["period"])
    if abs(quiet.fs - fs) > 1e-6 * fs:
        raise VhopError(f"the quiet record is sampled at {quiet.fs:.6g} Hz, the design at {fs:g} Hz")
    if abs(quiet.period - T) > 1e-9 * T:
        raise VhopError(f"the quiet record's period is {quiet.period:g} s, the design's {T:g} s")
    f_hz, psd = noise_spectrum(quiet_output(quiet), fs)
    # vhop identify --data's estimator: the defaults with the multiplier from the record
    opts = options or EstimatorOptions(floquet_multipliers="auto")
    if pilot is None:
        n_h = NO_PILOT_HARMONICS if n_harmonics == "auto" else n_harmonics
        opts = opts.replace(alpha=NO_PILOT_ALPHA, floquet_multipliers=None, shrink=False, drift=False)
    else:  # the planned noise has no drift, and a fit to it would move alpha
        n_h = n_harmonics
        opts = opts.replace(drift=False)
    if not (int(draws) == draws and draws >= 1):
        raise VhopError(f"draws={draws!r} must be an integer >= 1")
    htf, alphas, var = None, [], 0.0
    for i in range(int(draws)):
        noise = coloured_noise(f_hz, psd, int(design["n_samples"]), fs, seed + i)
        est_htf, est = estimate_htf(planned_record(design, noise, pilot), n_h, opts)
        if htf is None:
            htf, n_h = est_htf, est_htf.n_harmonics  # the later draws keep the first's n_h
        var = var + est_htf.G_std ** 2
        alphas.append(float(est.alpha))
    htf.G_std = np.sqrt(var / int(draws))
    htf.G_std_noise = htf.G_std_nonlinear = None
    info = {"seed": int(seed), "draws": int(draws),
            "quiet_rms": float(np.sqrt(scipy.integrate.trapezoid(psd, f_hz))),
            "pilot": pilot is not None, "n_harmonics": int(htf.n_harmonics), "alphas": alphas}
    if pilot is not None:
        info["e_rms_percent"] = sine_e_rms(htf, pilot, fs)
    htf.metadata["plan"] = info
    return htf, info
