"""Identification and validation inputs (SPEC section 4, paper eqs. 18-19).

Frequencies in Hz carry ``_hz`` in their names; times are in seconds.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np


def chirp(tau, f1_hz: float, duration_s: float, amplitude: float = 0.1):
    """Linear chirp ``amplitude * sin(pi (f1 / D) tau^2)``, zero outside ``[0, D)``.

    Its instantaneous frequency rises from 0 to ``f1_hz`` over ``D = duration_s``.
    """
    tau = np.asarray(tau, dtype=float)
    inside = (tau >= 0) & (tau < duration_s)
    return np.where(inside, amplitude * np.sin(np.pi * f1_hz / duration_s * tau ** 2), 0.0)


@dataclass(frozen=True)
class ChirpTrain:
    """Concatenated phase-shifted chirp copies, sampled.

    Attributes
    ----------
    t : ndarray
        Sample times (s), from 0 at rate ``fs``.
    u : ndarray
        Input samples.
    starts_s : ndarray, shape (n_copies,)
        Start time (s) of each copy's slot.
    origins_s : ndarray, shape (n_copies,)
        Time (s) at which each copy's local chirp time is zero.
    phases : ndarray, shape (n_copies,)
        ``mod(origins_s, period) / period``: the cycle phase each copy meets.
    settings : dict
        The design parameters, as plain JSON types.
    """

    t: np.ndarray
    u: np.ndarray
    starts_s: np.ndarray
    origins_s: np.ndarray
    phases: np.ndarray
    settings: dict

    @property
    def fs(self) -> float:
        return float(self.settings["fs"])

    @property
    def duration_s(self) -> float:
        return len(self.t) / self.fs


def _require(cond, message):
    if not cond:
        raise ValueError(message)


def chirp_train(*, period: float, f1_hz: float = 5.0, fs: float = 1000.0,
                amplitude: float = 0.1, duration_s: float = 20.0, n_copies: int = 21,
                layout: Literal["paper", "jump-free"] = "jump-free", gap_s: float = 0.0,
                taper_s: float = 0.0, alternate_sign: bool = False,
                tail_s: float = 0.0) -> ChirpTrain:
    """The identification input of SPEC section 4.

    Parameters
    ----------
    period : float
        Hopping period ``T`` (s).
    f1_hz : float
        Highest chirp frequency (Hz).
    fs : float
        Sample rate (Hz).
    amplitude : float
        Chirp amplitude (N for the VHOP).
    duration_s : float
        Length ``D`` of one sweep (s).
    n_copies : int
        Number of copies; copy ``i`` meets the cycle at phase ``(i-1)/n_copies``.
    layout : {"paper", "jump-free"}
        ``"paper"``: eq. 19 literally, copy ``i`` fills ``[(i-1) D, i D)`` with
        local time ``t - ((i-1) D - (i-1) T / n)`` (jumps at slot edges).
        ``"jump-free"``: every copy sweeps from local time 0 and a pause of
        at least ``gap_s`` before each later copy puts its start at phase
        ``(i-1)/n`` exactly (0.44 T for the defaults).
    gap_s : float
        Least quiet time between copies (s), jump-free layout only.
    taper_s : float
        Raised-cosine taper at both ends of each copy (s).
    alternate_sign : bool
        Multiply copy ``i`` by ``(-1)^(i-1)``.
    tail_s : float
        Quiet time after the last copy (s). The jump-free layout always ends
        with the last copy's pause, so without a tail its record is a whole
        number of periods long.
    """
    for name, value in (("period", period), ("f1_hz", f1_hz), ("fs", fs),
                        ("duration_s", duration_s), ("amplitude", amplitude)):
        _require(np.isfinite(value) and value > 0, f"{name}={value!r} must be a finite number > 0")
    for name, value in (("gap_s", gap_s), ("taper_s", taper_s), ("tail_s", tail_s)):
        _require(np.isfinite(value) and value >= 0, f"{name}={value!r} must be >= 0 (s)")
    _require(int(n_copies) == n_copies and n_copies >= 1, f"n_copies={n_copies!r} must be an integer >= 1")
    _require(layout in ("paper", "jump-free"), f"layout={layout!r} must be 'paper' or 'jump-free'")
    _require(f1_hz < fs / 2, f"f1_hz={f1_hz} must be below the Nyquist frequency fs/2={fs / 2}")
    _require(2 * taper_s <= duration_s, f"taper_s={taper_s} must be at most duration_s/2")
    if layout == "paper":
        _require(gap_s == 0, f"gap_s={gap_s}: the paper layout has no gaps; use layout='jump-free'")
    n = int(n_copies)
    D, T = float(duration_s), float(period)
    idx = np.arange(n)
    if layout == "paper":
        starts = idx * D
        origins = starts - idx * T / n
        length = n * D
    else:
        # slot = D + pause with slot = T/n (mod T): copy i starts at phase (i-1)/n
        pause = np.mod(T / n - D, T)
        if pause < gap_s:
            pause += np.ceil((gap_s - pause) / T) * T
        starts = idx * (D + pause)
        origins = starts.copy()
        # the last slot keeps its pause too: n slots of D + pause are a whole
        # number of periods, so harmonic shifts are whole FFT bins
        length = n * (D + pause)
    length += tail_s
    n_samples = int(round(length * fs))
    t = np.arange(n_samples) / fs
    u = np.zeros(n_samples)
    for i in range(n):
        end = starts[i] + D
        sel = (t >= starts[i]) & (t < end)
        tau = t[sel] - origins[i]
        seg = amplitude * np.sin(np.pi * f1_hz / D * tau ** 2)
        if taper_s > 0:
            w = np.ones_like(seg)
            a = t[sel] - starts[i]
            b = end - t[sel]
            w = np.where(a < taper_s, 0.5 - 0.5 * np.cos(np.pi * a / taper_s), w)
            w = np.where(b < taper_s, 0.5 - 0.5 * np.cos(np.pi * b / taper_s), w)
            seg = seg * w
        if alternate_sign and i % 2:
            seg = -seg
        u[sel] = seg
    settings = dict(period=T, f1_hz=float(f1_hz), fs=float(fs), amplitude=float(amplitude),
                    duration_s=D, n_copies=n, layout=layout, gap_s=float(gap_s),
                    taper_s=float(taper_s), alternate_sign=bool(alternate_sign),
                    tail_s=float(tail_s))
    return ChirpTrain(t, u, starts, origins, np.mod(origins, T) / T, settings)


def sinusoid(t, f_hz: float, amplitude: float = 0.1, t_start: float = 0.0):
    """``amplitude * sin(2 pi f_hz (t - t_start))`` for ``t >= t_start``, else 0."""
    _require(np.isfinite(f_hz) and f_hz > 0, f"f_hz={f_hz!r} must be > 0 (Hz)")
    t = np.asarray(t, dtype=float)
    return np.where(t >= t_start, amplitude * np.sin(2 * np.pi * f_hz * (t - t_start)), 0.0)


def step(t, t_step: float, amplitude: float = 0.01):
    """``amplitude`` for ``t >= t_step`` (s), else 0."""
    t = np.asarray(t, dtype=float)
    return np.where(t >= t_step, float(amplitude), 0.0)
