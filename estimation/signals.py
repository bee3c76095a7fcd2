"""Identification and validation inputs (paper eqs. 18-19).

Frequencies in Hz carry ``_hz`` in their names; times are in seconds.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np

Layout = Literal["paper", "jump-free"]
LAYOUTS = get_args(Layout)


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


def _copy_starts(layout: Layout, n: int, D: float, T: float, gap_s: float):
    """Start times, local-time origins (s) and total length (s) of ``n`` copies of length ``D``."""
    idx = np.arange(n)
    if layout == "paper":
        starts = idx * D
        return starts, starts - idx * T / n, n * D
    # slot = D + pause with slot = T/n (mod T): copy i starts at phase (i-1)/n
    pause = np.mod(T / n - D, T)
    if pause < gap_s:
        pause += np.ceil((gap_s - pause) / T) * T
    starts = idx * (D + pause)
    # the last slot keeps its pause too: n slots of D + pause are a whole
    # number of periods, so harmonic shifts are whole FFT bins
    return starts, starts.copy(), n * (D + pause)


def _taper(since_start, until_end, taper_s: float):
    """Raised-cosine weight over ``taper_s`` seconds at both ends of a copy."""
    w = np.ones_like(since_start)
    w = np.where(since_start < taper_s, 0.5 - 0.5 * np.cos(np.pi * since_start / taper_s), w)
    return np.where(until_end < taper_s, 0.5 - 0.5 * np.cos(np.pi * until_end / taper_s), w)


def chirp_train(*, period: float, f1_hz: float = 5.0, fs: float = 1000.0,
                amplitude: float = 0.1, duration_s: float = 20.0, n_copies: int = 21,
                layout: Layout = "jump-free", gap_s: float = 0.0,
                taper_s: float = 0.0, alternate_sign: bool = False,
                tail_s: float = 0.0) -> ChirpTrain:
    """The identification input of the paper (eqs. 18-19): phase-shifted chirps.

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
        _require(np.isfinite(value) and value > 0, f"{name}={value} must be a finite number > 0")
    for name, value in (("gap_s", gap_s), ("taper_s", taper_s), ("tail_s", tail_s)):
        _require(np.isfinite(value) and value >= 0, f"{name}={value} must be >= 0 (s)")
    _require(int(n_copies) == n_copies and n_copies >= 1, f"n_copies={n_copies} must be an integer >= 1")
    _require(layout in LAYOUTS, f"layout={layout!r} must be one of {LAYOUTS}")
    _require(f1_hz < fs / 2, f"f1_hz={f1_hz} must be below the Nyquist frequency fs/2={fs / 2}")
    _require(2 * taper_s <= duration_s, f"taper_s={taper_s} must be at most duration_s/2")
    if layout == "paper":
        _require(gap_s == 0, f"gap_s={gap_s}: the paper layout has no gaps; use layout='jump-free'")
    n = int(n_copies)
    D, T = float(duration_s), float(period)
    starts, origins, length = _copy_starts(layout, n, D, T, float(gap_s))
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
            seg = seg * _taper(t[sel] - starts[i], end - t[sel], taper_s)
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
    _require(np.isfinite(f_hz) and f_hz > 0, f"f_hz={f_hz} must be > 0 (Hz)")
    t = np.asarray(t, dtype=float)
    return np.where(t >= t_start, amplitude * np.sin(2 * np.pi * f_hz * (t - t_start)), 0.0)


def step(t, t_step: float, amplitude: float = 0.01):
    """``amplitude`` for ``t >= t_step`` (s), else 0."""
    t = np.asarray(t, dtype=float)
    return np.where(t >= t_step, float(amplitude), 0.0)


@dataclass(frozen=True)
class Multisine:
    """A periodic multisine for LTP identification in steady state, sampled.

    ``M`` realisations (independent random phases on the same lines), each a
    lead-in and ``P`` steady-state blocks of ``K`` hopping periods.

    Attributes
    ----------
    t, u : ndarray
        Sample times (s, from 0 at rate ``fs``) and input samples.
    lines : ndarray of int
        Excited lines ``q`` of one block: frequencies ``q / block_s`` (Hz).
    detection_lines : ndarray of int
        Odd lines of the design left unexcited (their residue pairs modulo
        ``K`` carry no input): every output line ``+-q + k K`` they reach
        holds only noise and odd-order distortion.
    periods_per_block : int
        ``K``: one block is ``K`` hopping periods.
    block_s, lead_in_s : float
        Block length and each realisation's lead-in (s); the lead-in is the
        block's last part, so the steady state starts with the first block.
    steady_windows_s : list of (start_s, stop_s)
        The ``M P`` steady-state blocks, for :func:`estimation.estimate_htf`.
    steady_realisations : list of int
        The realisation of each steady window.
    crest_factor : float
        Largest ``max |u| / rms(u)`` of the realisations.
    settings : dict
    """

    t: np.ndarray
    u: np.ndarray
    lines: np.ndarray
    periods_per_block: int
    block_s: float
    lead_in_s: float
    steady_windows_s: list
    crest_factor: float
    settings: dict
    detection_lines: np.ndarray = None
    steady_realisations: list = None

    @property
    def f_hz(self) -> np.ndarray:
        """Excited frequencies (Hz)."""
        return self.lines / self.block_s

    @property
    def realisations(self) -> int:
        return int(self.settings["realisations"])

    @property
    def periods(self) -> int:
        """``P``, steady-state blocks per realisation."""
        return int(self.settings["periods"])


WIDE_ABOVE_HZ = 10.0  # a band past it is a wide design: dense lines below WIDE_DENSE_HZ
WIDE_DENSE_HZ = 5.0
WIDE_DENSE_FRACTION = 0.7  # of the lines below WIDE_DENSE_HZ in a wide design


def multisine_lines(K: int, q_max: int, *, odd: bool = True, q_dense: int | None = None,
                    dense_fraction: float = 0.5) -> np.ndarray:
    """Excited lines ``q <= q_max`` of a block of ``K`` periods, spread evenly
    (or, with ``q_dense < q_max``, evenly up to ``q_dense`` and log-spaced above).

    Harmonic ``k`` carries input line ``q`` to output line ``q + k K`` (and
    ``-q`` to ``-q + k K``), so two lines share an output line exactly when
    their residues modulo ``K`` are equal or sum to ``K`` (or 0): one line per
    residue pair ``{r, K - r}``, residues 0 and ``K/2`` excluded, whatever
    the number of harmonics. ``odd`` keeps odd ``q`` only (``K`` a multiple
    of 4), so even-order distortion falls on even output lines, which carry
    no linear response.

    A wide band spends its budget of lines where the HTF has structure:
    with ``q_dense``, the fraction ``dense_fraction`` of the lines is spread
    evenly over ``q <= q_dense``, the rest at a constant ratio from one to
    the next above it, up to ``q_max``.
    """
    _require(int(K) == K and K >= 4, f"K={K!r} periods per block must be an integer >= 4")
    if q_dense is not None:
        _require(int(q_dense) == q_dense and 1 <= q_dense <= q_max,
                 f"q_dense={q_dense!r} must be an integer in 1..q_max={q_max}")
        _require(0 < dense_fraction <= 1, f"dense_fraction={dense_fraction} must be in (0, 1]")
    if odd:
        _require(K % 4 == 0, f"K={K} must be a multiple of 4 for an odd-line design")
    cand = np.arange(1, q_max + 1)
    if odd:
        cand = cand[cand % 2 == 1]
    r = np.mod(cand, K)
    cand = cand[(r != 0) & (2 * r != K)]
    pair = np.minimum(np.mod(cand, K), K - np.mod(cand, K))
    n_pairs = len(np.unique(pair))
    _require(n_pairs >= 1, f"no line fits below q_max={q_max} with K={K}")
    used = np.zeros(K, dtype=bool)
    taken = np.zeros(len(cand), dtype=bool)
    out = []
    x = (np.arange(n_pairs) + 0.5) / n_pairs
    if q_dense is None or q_dense >= q_max:
        targets = x * q_max
    else:
        # x in (0, f] evenly onto (0, q_dense], x in (f, 1] geometrically onto (q_dense, q_max]
        f = dense_fraction
        targets = np.where(x <= f, x / f * q_dense,
                           q_dense * (q_max / q_dense) ** ((x - f) / max(1 - f, 1e-12)))
    for target in targets:
        for j in np.argsort(np.abs(cand - target), kind="stable"):
            if not taken[j] and not used[pair[j]]:
                taken[j] = used[pair[j]] = True
                out.append(int(cand[j]))
                break
    return np.array(sorted(out))


def multisine(*, period: float, duration_s: float = 440.0, f_max_hz: float = 4.5,
              rms: float = 0.1 / np.sqrt(2), fs: float = 1000.0, lead_in_s: float = 20.0,
              odd: bool = True, seed: int = 0, crest_iterations: int = 200,
              realisations: int = 1, periods: int = 1, detection_every: int = 8,
              dense_hz: float | str | None = "auto",
              dense_fraction: float = WIDE_DENSE_FRACTION, shape=None) -> Multisine:
    """An odd random-phase multisine in steady-state blocks for LTP identification.

    The record is ``realisations`` (``M``) parts, each a lead-in of whole
    periods (at least ``lead_in_s``, long enough for the slow Floquet mode to
    decay: 20 s leave 5e-5 of a start-up transient on the VHOP) and
    ``periods`` (``P``) blocks of ``K`` periods, ``K`` the largest multiple
    of 4 that lets everything fit ``duration_s``. Lines from
    :func:`multisine_lines` below ``f_max_hz``; every ``detection_every``-th
    of them is left unexcited (a detection line, 0: none), the others have
    one amplitude giving ``rms``. Each realisation draws its own phases
    (from ``seed``), then lowers its crest factor by ``crest_iterations`` of
    clipping and restoring the amplitude spectrum (the best iterate is kept).

    With ``P >= 2`` the block-to-block differences of one realisation measure
    the noise; with ``M >= 2`` the spread over realisations measures the
    stochastic nonlinear distortion; the detection lines measure noise plus
    odd-order distortion on every output frequency.

    Parameters
    ----------
    period : float
        Hopping period ``T`` (s); ``T fs`` must be a whole number of samples.
    duration_s : float
        The whole record (s), lead-ins included.
    f_max_hz : float
        Highest excited frequency (Hz).
    rms : float
        Rms of the input (N for the VHOP).
    fs : float
        Sample rate (Hz).
    realisations, periods : int
        ``M >= 1`` and ``P >= 1``.
    detection_every : int
        One line in ``detection_every`` is a detection line (>= 2, or 0 for none).
    dense_hz, dense_fraction : float
        A wide band: ``dense_fraction`` of the lines evenly below ``dense_hz``
        (Hz), the others log-spaced up to ``f_max_hz`` (see
        :func:`multisine_lines`). None: all evenly. ``"auto"``: a band past
        ``WIDE_ABOVE_HZ`` (10 Hz) is a wide design with ``dense_hz``
        ``WIDE_DENSE_HZ`` (5 Hz), a narrower one all even.
    shape : (f_hz, gain) or None
        Line amplitudes proportional to ``gain`` interpolated at each line's frequency
        (``f_hz`` increasing, Hz; ``gain`` > 0), scaled to ``rms``; None: all equal.
        :func:`estimation.plan.noise_shape` makes one from a robot's noise.
    """
    for name, value in (("period", period), ("duration_s", duration_s), ("f_max_hz", f_max_hz),
                        ("rms", rms), ("fs", fs), ("lead_in_s", lead_in_s)):
        _require(np.isfinite(value) and value > 0, f"{name}={value} must be a finite number > 0")
    _require(f_max_hz < fs / 2, f"f_max_hz={f_max_hz} must be below the Nyquist frequency {fs / 2}")
    if dense_hz == "auto":
        dense_hz = WIDE_DENSE_HZ if f_max_hz > WIDE_ABOVE_HZ else None
    _require(dense_hz is None or (np.isfinite(dense_hz) and 0 < dense_hz <= f_max_hz),
             f"dense_hz={dense_hz} must be None or in (0, f_max_hz={f_max_hz}] (Hz)")
    for name, value in (("realisations", realisations), ("periods", periods)):
        _require(int(value) == value and value >= 1, f"{name}={value!r} must be an integer >= 1")
    _require(int(detection_every) == detection_every and (detection_every == 0 or detection_every >= 2),
             f"detection_every={detection_every!r} must be 0 (no detection lines) or an integer >= 2")
    M, P = int(realisations), int(periods)
    n_per = period * fs
    _require(abs(n_per - round(n_per)) < 1e-6 * n_per,
             f"period * fs = {n_per:.6g} samples must be whole (choose fs so that T fs is an integer)")
    n_per = int(round(n_per))
    n_lead = int(np.ceil(lead_in_s / period - 1e-9))
    n_total = int(np.floor(duration_s / period + 1e-9))
    K = (n_total // M - n_lead) // P
    K -= K % 4
    _require(K >= 4, f"duration_s={duration_s} leaves {K} periods per block after {M} lead-in(s) of "
             f"{n_lead} periods and {M} x {P} blocks: at least 4 are needed")
    block_s = K * period
    q_max = int(np.floor(f_max_hz * block_s + 1e-9))
    q_dense = None if dense_hz is None else max(1, int(np.floor(dense_hz * block_s + 1e-9)))
    every = multisine_lines(K, q_max, odd=odd, q_dense=q_dense, dense_fraction=dense_fraction)
    if detection_every:
        detect = np.zeros(len(every), bool)
        detect[detection_every - 1::detection_every] = True
        _require(not detect.all(), "no excited line is left")
        lines, detection = every[~detect], every[detect]
    else:
        lines, detection = every, every[:0]
    n_b = K * n_per
    if shape is None:
        amp = rms * np.sqrt(2.0 / len(lines))
    else:
        f_s, g_s = (np.asarray(v, dtype=float) for v in shape)
        _require(f_s.ndim == 1 and f_s.shape == g_s.shape and len(f_s) >= 2
                 and np.all(np.diff(f_s) > 0) and np.all(np.isfinite(g_s)) and np.all(g_s > 0),
                 "shape must be (f_hz, gain): two equal-length lists, f_hz increasing, gain > 0")
        g = np.interp(lines / block_s, f_s, g_s)
        amp = rms * np.sqrt(2.0) * g / np.sqrt(np.sum(g ** 2))
    rng = np.random.default_rng(seed)
    lead = n_lead * n_per

    def synth(ph):
        X = np.zeros(n_b // 2 + 1, complex)
        X[lines] = 0.5 * amp * n_b * np.exp(1j * ph)
        return np.fft.irfft(X, n_b)

    parts, windows, owners, crest = [], [], [], []
    for m in range(M):
        phase = rng.uniform(0, 2 * np.pi, len(lines))
        x = synth(phase)
        best, best_cf = phase, np.max(np.abs(x)) / rms
        for _ in range(int(crest_iterations)):
            c = 0.9 * np.max(np.abs(x))
            phase = np.angle(np.fft.rfft(np.clip(x, -c, c))[lines])
            x = synth(phase)
            cf = np.max(np.abs(x)) / rms
            if cf < best_cf:
                best, best_cf = phase, cf
        x = synth(best)
        start = sum(len(p) for p in parts) + lead
        # the lead-in is the periodic signal's last lead samples (tiled when longer than a block)
        lead_in = np.tile(x, -(-lead // n_b))[len(x) * -(-lead // n_b) - lead:] if lead else x[:0]
        parts.append(np.concatenate([lead_in] + [x] * P))
        windows += [((start + p * n_b) / fs, (start + (p + 1) * n_b) / fs) for p in range(P)]
        owners += [m] * P
        crest.append(float(best_cf))
    u = np.concatenate(parts)
    t = np.arange(len(u)) / fs
    lead_s = n_lead * period
    settings = dict(period=float(period), duration_s=float(duration_s), f_max_hz=float(f_max_hz),
                    rms=float(rms), fs=float(fs), lead_in_s=lead_s, odd=bool(odd), seed=int(seed),
                    periods_per_block=K, n_lines=int(len(lines)), crest_factor=max(crest),
                    peak=float(np.max(np.abs(u))), realisations=M, periods=P,
                    detection_every=int(detection_every), n_detection_lines=int(len(detection)),
                    dense_hz=None if dense_hz is None else float(dense_hz),
                    shape=None if shape is None else [[float(v) for v in shape[0]],
                                                      [float(v) for v in shape[1]]],
                    dense_fraction=float(dense_fraction))
    return Multisine(t, u, lines, K, block_s, lead_s, windows, max(crest), settings,
                     detection, owners)
