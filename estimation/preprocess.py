"""Checks and levels read off the records before an estimate: band, input noise, same system."""
from __future__ import annotations

from typing import Sequence

import numpy as np

from .record import Record, RecordError
from .signals import WIDE_DENSE_HZ
from .smoothing import moving_average

# a transient record's band past it is estimated as a wide one (a 0-10 Hz chirp keeps every
# harmonic over its whole band; at 20 Hz and n_h 41 that is already 680k unknowns)
TRANSIENT_WIDE_ABOVE_HZ = 20.0


def detect_band_hz(record: Record, energy_fraction: float = 1 - 1e-4) -> float:
    """Input frequency (Hz) below which ``energy_fraction`` of the input's signal energy lies.

    The input's noise floor (the median power of its upper half band, where
    an identification input has no energy) is taken off first, so white
    measurement noise on ``u`` does not push the band to Nyquist.
    """
    P = np.abs(np.fft.rfft(record.u)) ** 2
    f = np.fft.rfftfreq(len(record.u), record.dt)
    if not P.any():
        raise RecordError("the input u is identically zero: nothing to identify")
    floor = input_noise_floor(record) * len(record.u)
    n_s = max(1, int(round(1.0 / (f[1] - f[0]))))  # 1 Hz of smoothing
    excess = moving_average(P, n_s) - 10 * floor
    c = np.cumsum(np.where(excess > 0, P, 0.0))
    return float(f[np.searchsorted(c, energy_fraction * c[-1])])


def default_bands(record: Record):
    """``(band_hz, wide_band_hz, wide_output_hz)`` for an estimate not given its band.

    A record of a wide multisine design (its metadata's ``dense_hz``): every
    harmonic to the dense band plus 0.1 Hz, the wide band to the design's top
    plus 0.1 Hz onto outputs below half of it. A transient record whose
    :func:`detect_band_hz` is past ``TRANSIENT_WIDE_ABOVE_HZ``: the same with
    the band found. Else the band found, and no wide band (None, None).
    """
    s = record.metadata.get("multisine") or {}
    steady = record.steady is not None
    if steady and s.get("dense_hz") is not None:
        return float(s["dense_hz"]) + 0.1, float(s["f_max_hz"]) + 0.1, float(s["f_max_hz"]) / 2
    detected = detect_band_hz(record)
    if not steady and detected > TRANSIENT_WIDE_ABOVE_HZ:
        return WIDE_DENSE_HZ + 0.1, detected, detected / 2
    return detected, None, None


def white_noise_floor(x) -> float:
    """Variance per sample of white noise on the signal ``x``, from the upper half band of
    its spectrum.

    White noise of variance ``s^2`` gives ``|DFT(x)|^2`` of mean ``N s^2`` in
    every bin of an ``N``-sample DFT, exponentially distributed; the median
    of an exponential variable is ``ln 2`` times its mean. A signal that is
    exactly zero there (a simulated, noise-free one) gives 0.
    """
    P = np.abs(np.fft.rfft(x)) ** 2
    upper = P[len(P) // 2:]
    return float(np.median(upper) / np.log(2) / len(x)) if len(upper) else 0.0


def input_noise_floor(record: Record) -> float:
    """Variance (per sample, u's units squared) of white noise on ``u``
    (:func:`white_noise_floor`): an identification input has no energy in its upper half
    band."""
    return white_noise_floor(record.u)


def output_noise_floor(record: Record) -> float:
    """Variance (per sample, y's units squared) of white noise on ``y``
    (:func:`white_noise_floor`); its response is read there too, so it means noise only
    where the model's output lines stay below a quarter of the sample rate."""
    return white_noise_floor(record.y)


def check_same_system(records: Sequence[Record]):
    """Refuse records that disagree in period or sample rate (names both values)."""
    a = records[0]
    for i, r in enumerate(records[1:], start=1):
        if abs(r.period - a.period) > 1e-9 * a.period:
            raise RecordError(f"record {i} has period {r.period:g} s, record 0 has {a.period:g} s: "
                              "records of one estimate must come from the same orbit")
        if abs(r.fs - a.fs) > 1e-6 * a.fs:
            raise RecordError(f"record {i} is sampled at {r.fs:g} Hz, record 0 at {a.fs:g} Hz: "
                              "resample them to one rate first")
