"""Identification through the phase, for a system that keeps its own time (SPEC 14).

A hopper whose drive restarts at touchdown has no clock: an input moves its phase for good,
and over a long record the phase wanders by milliseconds (the input's own doing, and a
disturbance's). The deviation from a time-based orbit is then neither small nor periodic in
``t``, and an estimate of it fails. Here the phase is tracked instead:

1. the phase ``phi(t)`` (s, an advance) is read from the touchdowns of a ``contact`` column
   and refined cycle by cycle by the time shift that best fits the orbit to the output, one
   value per cycle made smooth by a cubic B-spline (:func:`track_phase`); without a contact
   column it comes from the output alone;
2. the record is re-timed, ``s = t + phi(s)``: in ``s`` the orbit is periodic again and
   ``y(t) = y_lc(s) + y_t(s)``, with ``y_t`` the small transverse deviation;
3. two ordinary estimates on the re-timed record (:func:`retimed_records`): ``G^t``, the
   HTF from ``u`` to ``y_t``, and ``P``, the HTF from ``u`` to the phase rate ``dphi/dt``
   (no pole on the imaginary axis: its short memory is the transverse modes');
4. the input-to-output HTF of the linearisation (:func:`htf_through_phase`): ``y - y_lc(t)
   = ydot_lc phi + y_t``, so

       G_k(w) = G^t_k(w) + sum_m c_m P_(k-m)(w - m wp) / (j (w - m wp)),

   ``c_m`` the Fourier coefficients of ``ydot_lc``. Its poles at ``w = m wp`` have the
   residues ``c_m b_(k-m)``, ``b_l = P_l(0)`` (the phase response's Fourier coefficients
   times the input's direction): they become the HTF's
   :class:`~estimation.marginal.MarginalMode`, for every ``l`` whose pole input ``-l wp``
   lies in the band, and the grid keeps the rest.
"""
from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

import numpy as np
import scipy.interpolate
import scipy.linalg

from .htf import HTF
from .marginal import MarginalMode
from .record import Record, RecordError

ORBIT_HARMONICS = 120  # of the orbit template (at most the Nyquist frequency's)
TRACK_ITERATIONS = 5  # the per-cycle fit converges by about 0.3 per pass
POLE_FIT_HZ = 0.3  # half-width of the fit that reads b_l = P_l(0) off the grid
POLE_FIT_DEGREE = 2
# the free response of a re-timed record: the orbit's multipliers and these fast ones, for
# the two cycles over which the phase's B-spline reaches (440 s multisine, noise-free: 0.2 /
# 0.5 / 1 Hz E_rms 1.22 / 0.49 / 0.34 % on the slow multiplier alone, 0.97 / 0.31 / 0.35 %
# with these)
FAST_MULTIPLIERS = (0.2, 0.1, 0.05, 0.02)


def touchdowns_from_contact(t, contact) -> np.ndarray:
    """Touchdown times (s): where ``contact`` steps from 0 to 1, half a sample before the
    first sample in contact (the event lies in the sample step before it).

    Raises RecordError unless ``contact`` holds only 0 and 1 and has at least 3 touchdowns.
    """
    t = np.asarray(t, dtype=float)
    c = np.asarray(contact, dtype=float)
    if c.shape != t.shape:
        raise RecordError(f"contact has shape {c.shape}, t {t.shape}")
    bad = np.flatnonzero((c != 0) & (c != 1))
    if bad.size:
        raise RecordError(f"contact must be 0 (flight) or 1 (on the ground), got {c[bad[0]]:g} "
                          f"at index {bad[0]} (t={t[bad[0]]:.9g} s)")
    i = np.flatnonzero((c[1:] == 1) & (c[:-1] == 0)) + 1
    if len(i) < 3:
        raise RecordError(f"contact shows {len(i)} touchdowns: the phase needs at least 3")
    return t[i] - 0.5 * (t[1] - t[0])


def load_contact(path):
    """The ``contact`` column of a record file (a CSV's column or an ``.npz``'s key), or
    None where it has none."""
    from pathlib import Path

    from .record import csv_header, read_csv

    path = Path(path)
    if path.suffix == ".csv":
        return read_csv(path, ("contact",))["contact"] if "contact" in csv_header(path) else None
    with np.load(path) as f:
        return np.asarray(f["contact"], dtype=float) if "contact" in f.files else None


def orbit_fourier(s, y, period: float, n_harmonics: int) -> np.ndarray:
    """Least-squares Fourier coefficients ``c_m``, ``m = -M..M``, of a ``period``-periodic
    function sampled at the irregular points ``s`` (s): ``y(s) ~ sum_m c_m exp(j m wp s)``.

    The normal matrix of an exponential basis is Toeplitz (entry ``(m, m')`` is ``sum
    exp(j (m' - m) wp s)``): it is built from ``2 M + 1`` sums and solved by Levinson's
    recursion, without the ``n x (2M+1)`` design matrix.
    """
    M = int(n_harmonics)
    z = np.exp(1j * 2 * np.pi / period * np.asarray(s, dtype=float))
    y = np.asarray(y, dtype=float)
    moments = np.empty(2 * M + 1, complex)  # sum z^d
    rhs = np.empty(2 * M + 1, complex)  # sum conj(z^m) y, m = -M..M
    power = np.ones_like(z)
    for d in range(2 * M + 1):
        moments[d] = power.sum()
        if d <= M:
            rhs[M + d] = np.vdot(power, y)
        power *= z
    rhs[:M] = np.conj(rhs[M + 1:][::-1])
    return scipy.linalg.solve_toeplitz((np.conj(moments), moments), rhs)


def fourier_values(c, s, period: float, derivative: int = 0) -> np.ndarray:
    """The real function of coefficients ``c`` (``m = -M..M``, ``c_-m = conj c_m``) or its
    ``derivative``-th derivative at the points ``s`` (s)."""
    M = len(c) // 2
    wp = 2 * np.pi / period
    z = np.exp(1j * wp * np.asarray(s, dtype=float))
    power, total = np.ones_like(z), np.zeros(len(z), complex)
    for m in range(1, M + 1):
        power *= z
        total += c[M + m] * (1j * m * wp) ** derivative * power
    return 2 * total.real + (c[M].real if derivative == 0 else 0.0)


@dataclass(frozen=True)
class PhaseTrack:
    """The phase of a record of a system that keeps its own time.

    Attributes
    ----------
    s0, ds : float
        The first point and the step of a uniform grid of the re-timed clock ``s`` (s).
    values : ndarray
        The phase advance ``phi`` (s) on that grid: one value per cycle, made smooth by
        :func:`cycle_spline`; ``s = t + phi(s)``.
    orbit : ndarray of complex (2 M + 1,)
        Fourier coefficients of the orbit's output ``y_lc(s)`` (its unit).
    period : float
        ``T`` (s).
    source : {"contact", "output"}
        Where the cycles came from: a contact column's touchdowns (the re-timed clock then
        puts the touchdowns at whole periods, on average, as the model's orbit starts at
        touchdown), or the output alone (the phase then averages 0 over the record).
    """

    s0: float
    ds: float
    values: np.ndarray
    orbit: np.ndarray
    period: float
    source: str

    @functools.cached_property
    def _spline(self):
        grid = self.s0 + self.ds * np.arange(len(self.values))
        return scipy.interpolate.CubicSpline(grid, self.values)

    def phase(self, s, derivative: int = 0) -> np.ndarray:
        """``phi`` (s) or its derivative (s/s) at the re-timed times ``s`` (s)."""
        return self._spline(np.asarray(s, dtype=float), derivative)

    def retime(self, t) -> np.ndarray:
        """``s`` with ``s = t + phi(s)`` at the record's times ``t`` (s); the fixed point
        gains about ``|dphi/ds|`` (1e-5) per pass."""
        t = np.asarray(t, dtype=float)
        s = t + self.phase(t)
        for _ in range(2):
            s = t + self.phase(s)
        return s

    def orbit_values(self, s, derivative: int = 0) -> np.ndarray:
        """``y_lc`` or its derivative at the re-timed times ``s`` (s)."""
        return fourier_values(self.orbit, s, self.period, derivative)

    @property
    def orbit_rate(self) -> np.ndarray:
        """Fourier coefficients of ``ydot_lc`` (the output's unit per s)."""
        M = len(self.orbit) // 2
        return self.orbit * (1j * 2 * np.pi / self.period * np.arange(-M, M + 1))


UPSAMPLE = 64  # points per cycle of the phase's grid
END_CYCLES = 3  # the end values repeated past each end (the spline's reach is 2 cycles)


def cycle_spline(values, upsample: int = UPSAMPLE) -> np.ndarray:
    """The cubic B-spline of a sequence (one value per cycle) on a grid ``upsample`` times
    finer: ``sum_i v_i B_3(x - i)``. Local (two cycles either side, so a re-timed record's
    transients stay short), twice differentiable (its rate holds images at the cycle rate's
    multiples suppressed as ``sinc^4``), exact for a line, and not interpolating: a sinusoid
    of ``omega`` rad per cycle is ``(2 + cos omega) / 3`` of itself at the cycles. A fixed
    filter of the cycle's values: a linear, ``T``-periodic function of them (the ends'
    values repeated past them)."""
    v = np.asarray(values, dtype=float)
    padded = np.concatenate([np.full(END_CYCLES, v[0]), v, np.full(END_CYCLES, v[-1])])
    stuffed = np.zeros((len(padded) - 1) * upsample + 1)
    stuffed[::upsample] = padded
    z = np.abs(np.arange(-2 * upsample, 2 * upsample + 1) / upsample)
    kernel = np.where(z < 1, 2 / 3 - z ** 2 + z ** 3 / 2, np.where(z < 2, (2 - z) ** 3 / 6, 0.0))
    fine = np.convolve(stuffed, kernel, mode="same")
    return fine[END_CYCLES * upsample:len(fine) - END_CYCLES * upsample]


def track_phase(t, y, period: float, touchdowns=None, *, orbit_harmonics: int | None = None,
                iterations: int = TRACK_ITERATIONS) -> PhaseTrack:
    """The phase of the raw output ``y`` (with its orbit) sampled at ``t``.

    The first guess: the touchdowns' advance on whole periods where ``touchdowns`` (s) are
    given, else 0. Each pass re-times the record with the phase so far, fits the orbit to
    the output (:func:`orbit_fourier`), and moves each cycle's phase (a whole period of
    ``s``) by the time shift that best fits it (:func:`cycle_shift`): a linear, periodic
    function of the deviation, to first order, as the estimate needs.

    Raises RecordError when touchdowns are missed (a step of other than one period) or the
    output has no orbit to track (its periodic part no larger than the rest).
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    fs = 1.0 / (t[1] - t[0])
    M = min(ORBIT_HARMONICS if orbit_harmonics is None else int(orbit_harmonics),
            int(np.floor(0.5 * fs * period)) - 1)
    if touchdowns is not None:
        td = np.asarray(touchdowns, dtype=float)
        steps = np.diff(td) / period
        odd = np.flatnonzero(np.abs(steps - 1) > 0.25)
        if odd.size:
            i = int(odd[0])
            raise RecordError(f"touchdowns at {td[i]:.6g} s and {td[i + 1]:.6g} s are "
                              f"{steps[i]:.3g} periods apart: a missed or a doubled touchdown "
                              f"(the orbit has one per period of {period:g} s)")
        nominal = (np.round(td[0] / period) + np.arange(len(td))) * period
        knots, phase = nominal, nominal - td
    else:
        knots = np.arange(np.ceil(t[0] / period), np.floor(t[-1] / period) + 1) * period
        phase = np.zeros(len(knots))
    if len(knots) < 4:
        raise RecordError(f"the record holds {len(knots) - 1} whole cycles: the phase needs 3")
    inside = (t >= knots[0] - phase[0]) & (t <= knots[-1] - phase[-1])
    tc, yc = t[inside], y[inside]
    track = PhaseTrack(knots[0], period / UPSAMPLE, cycle_spline(phase),
                       np.zeros(2 * M + 1, complex), period, "")
    for _ in range(iterations + 1):
        s = track.retime(tc)
        orbit = orbit_fourier(s, yc, period, M)
        track = dataclasses.replace(track, orbit=orbit)
        rate = track.orbit_values(s, 1)
        r = yc - track.orbit_values(s)
        periodic = np.std(yc - r)
        if not periodic > np.std(r):
            raise RecordError(f"the output's periodic part (rms {periodic:.3g}) is no larger than "
                              f"its rest (rms {np.std(r):.3g}): the phase is read off the orbit in "
                              "the output, so give the raw output (the orbit in it), not a deviation")
        # cycles are whole periods of the re-timed clock (a window fixed in s: the phase is
        # then a periodic linear function of the deviation, not of where samples fell)
        cycle = np.floor(s / period).astype(np.int64)
        whole = (cycle > cycle[0]) & (cycle < cycle[-1])
        n, starts = np.unique(cycle[whole], return_index=True)
        centres = (n + 0.5) * period
        phase = track.phase(centres) + cycle_shift(rate[whole], r[whole], starts)
        track = PhaseTrack(centres[0], period / UPSAMPLE, cycle_spline(phase), orbit, period, "")
    if touchdowns is not None:  # touchdowns at whole periods of s, on average
        near = (nominal > centres[0]) & (nominal < centres[-1])
        offset = np.mean(nominal[near] - td[near] - track.phase(nominal[near]))
    else:
        offset = -np.mean(phase)
    track = dataclasses.replace(track, values=track.values + offset)
    s = track.retime(tc)
    return dataclasses.replace(track, orbit=orbit_fourier(s, yc, period, M),
                               source="contact" if touchdowns is not None else "output")


@dataclass(frozen=True)
class PhaseEstimate:
    """What :func:`estimate_through_phase` found besides the HTF.

    Attributes
    ----------
    track : PhaseTrack
    transverse, phase_rate : tuple
        ``(HTF, EstimateInfo)`` of the two estimates on the re-timed record.
    phase_range_s : float
        How far the phase moved over the record (s, largest minus smallest).
    transverse_rms, deviation_rms : float
        The rms of the deviation from the re-timed orbit and from the orbit in ``t``.
    unexplained_steps_s : dict
        ``{n: rms}``: the rms change over ``n`` cycles (1 and ``WALK_CYCLES``) of the phase
        the input does not explain (the phase rate's residual, integrated; s). Measurement
        noise changes it alike over any span; a disturbance that moves the phase makes a
        random walk, its change growing as ``sqrt(n)`` (:func:`phase_statement`).
    """

    track: PhaseTrack
    transverse: tuple
    phase_rate: tuple
    phase_range_s: float
    transverse_rms: float
    deviation_rms: float
    unexplained_steps_s: dict


def estimate_through_phase(record: Record, n_harmonics, options=None, touchdowns=None):
    """The HTF of a system that keeps its own time from ``record`` (raw output), as the
    module docstring says; ``touchdowns`` (s) from a contact column, else the phase comes
    from the output alone. Returns ``(HTF, PhaseEstimate)``; ``options`` (an
    :class:`~estimation.options.EstimatorOptions`) for both estimates, by default the
    estimator's with the free response on a multiplier from the record (the re-timed
    records are transient ones)."""
    from .estimator import check_arguments, estimate_htf, record_multiplier
    from .multiplier import MU_HARMONICS
    from .options import EstimatorOptions

    if options is None:
        options = EstimatorOptions(floquet_multipliers="auto")
    check_complete(record)
    track = track_phase(record.t, record.y, record.period, touchdowns)
    transverse, phase_rate = retimed_records(record, track)
    mus = options.floquet_multipliers
    if isinstance(mus, str):  # "auto": the transverse record's slow multiplier
        mus = (record_multiplier([transverse], MU_HARMONICS,
                                 check_arguments([transverse], MU_HARMONICS, options)),)
    if mus is not None:
        options = options.replace(floquet_multipliers=tuple(mus) + FAST_MULTIPLIERS)
    G_t = estimate_htf(transverse, n_harmonics, options)
    P = estimate_htf(phase_rate, n_harmonics, options)
    htf = htf_through_phase(G_t[0], P[0], track.orbit_rate, G_t[1].band_hz)
    s = track.retime(record.t)
    inside = (s >= transverse.t[0]) & (s <= transverse.t[-1])
    info = PhaseEstimate(track, G_t, P, float(np.ptp(track.phase(s[inside]))),
                         float(np.std(transverse.y)),
                         float(np.std(record.y[inside] - track.orbit_values(record.t[inside]))),
                         unexplained_steps(phase_rate, P[0]))
    htf.metadata.update(phase={"source": track.source, "range_s": info.phase_range_s,
                               "transverse_rms": info.transverse_rms,
                               "deviation_rms": info.deviation_rms})
    return htf, info


WALK_CYCLES = 100  # the span over which a random walk of the phase shows against noise
# the walk's size over the record against the phase's range, above which a disturbance moves
# the phase; measured on the 440 s multisine: 10 % with a 1 mN force disturbance, 0.52 % with
# white measurement noise, 1.9 % noise-free (the model's own error)
WALK_SHARE = 0.05


def unexplained_steps(phase_rate: Record, P: HTF) -> dict:
    """``PhaseEstimate.unexplained_steps_s`` of the re-timed ``phase_rate`` record and its
    estimate ``P``."""
    fs = phase_rate.fs
    rest = phase_rate.y - P.predict(phase_rate.u, fs=fs, t0=phase_rate.t[0])
    phase = np.cumsum(rest) / fs
    out = {}
    for n in (1, WALK_CYCLES):
        lag = int(round(n * phase_rate.period * fs))
        if lag < len(phase) // 4:
            out[n] = float(np.sqrt(np.mean((phase[lag:] - phase[:-lag]) ** 2)))
    return out


def phase_statement(info: PhaseEstimate) -> str:
    """The phase the input does not explain, split into white noise ``sigma`` per cycle and
    a random walk of step ``w`` per cycle (its change over ``n`` cycles ``sqrt(2 sigma^2 + n
    w^2)``), and what the walk is: a disturbance that moves the phase where its size over the
    record passes ``WALK_SHARE`` of the phase's range."""
    steps = info.unexplained_steps_s
    if WALK_CYCLES not in steps:
        return (f"phase not explained by the input: {steps[1]:.3g} s rms over a cycle (the "
                f"record is too short, {WALK_CYCLES} cycles, to tell a random walk from noise)")
    d1, dn = steps[1], steps[WALK_CYCLES]
    walk2 = max(dn ** 2 - d1 ** 2, 0.0) / (WALK_CYCLES - 1)
    noise = np.sqrt(max(d1 ** 2 - walk2, 0.0) / 2)
    walk = np.sqrt(walk2 * (len(info.track.values) - 1) / UPSAMPLE)  # over the tracked cycles
    share = walk / info.phase_range_s
    what = (f"a disturbance moves the phase for good (process noise): its random walk is "
            f"{100 * share:.2g} % of the phase's motion, and its power grows towards low "
            "frequencies, where it costs the estimate most" if share > WALK_SHARE else
            f"no disturbance shows: the walk is {100 * share:.2g} % of the phase's motion")
    noise_said = f"{noise:.3g} s rms of noise per cycle and " if noise > 0 else ""
    return (f"phase not explained by the input: {noise_said}a random walk of {walk:.3g} s over "
            f"the record; {what}")


def cycle_shift(rate, r, starts) -> np.ndarray:
    """Each cycle's time shift ``d`` of the fit ``r ~ rate d + a`` over its samples (from
    ``starts``), with an offset ``a`` of its own: a slow change of the orbit's mean (its
    height) then moves no phase."""
    S = [np.add.reduceat(v, starts) for v in (rate * rate, rate, np.ones_like(rate), rate * r, r)]
    rr, r1, n, ry, y1 = S
    return (n * ry - r1 * y1) / (n * rr - r1 * r1)


def check_complete(record: Record):
    """RecordError where ``record`` drops samples: re-timing needs every one."""
    if record.missing is not None:
        raise RecordError(f"{record.n_missing} samples are missing: re-timing a record for "
                          "its phase needs every sample (cut the record at its gaps)")


def retimed_records(record: Record, track: PhaseTrack) -> tuple:
    """``(transverse, phase_rate)``: the record on the re-timed clock ``s`` (uniform, the
    record's sample step, over the tracked cycles), with outputs ``y - y_lc(s)`` and
    ``dphi/dt``; the input by cubic interpolation (a band-limited input loses nothing).
    ``record`` is complete (:func:`check_complete`: the phase was tracked on it)."""
    s_all = track.retime(record.t)
    grid_end = track.s0 + track.ds * (len(track.values) - 1)
    keep = (s_all >= track.s0) & (s_all <= grid_end)
    t, u, y, s = record.t[keep], record.u[keep], record.y[keep], s_all[keep]
    transverse = y - track.orbit_values(s)
    grid = s[0] + np.arange(int(np.floor((s[-1] - s[0]) * record.fs)) + 1) / record.fs
    t_of_s = grid - track.phase(grid)
    u_s = scipy.interpolate.CubicSpline(t, u)(t_of_s)
    y_s = scipy.interpolate.CubicSpline(t, transverse)(t_of_s)
    rate_s = track.phase(grid, 1)
    meta = dict(record.metadata, retimed=track.source)
    return (Record(grid, u_s, y_s, record.period, meta),
            Record(grid, u_s, rate_s, record.period, meta))


def pole_value(P: HTF, l: int, half_width_hz: float = POLE_FIT_HZ,
               degree: int = POLE_FIT_DEGREE) -> complex:
    """``P_l(0)``, from a polynomial fitted over ``|v| <= half_width_hz``: ``v > 0`` from
    ``P_l``, ``v < 0`` from ``conj P_(-l)(-v)`` (a real system's symmetry), ``v = 0`` left
    out (a grid's end, where no input reaches)."""
    w = P.omega[(P.omega > 0) & (P.omega <= 2 * np.pi * half_width_hz)]
    if len(w) <= degree:
        raise ValueError(f"{len(w)} grid points within {half_width_hz:g} Hz of 0: a pole's "
                         f"residue needs more than {degree}")
    v = np.concatenate([-w[::-1], w])
    values = np.concatenate([np.conj(P.evaluate(-l, w))[::-1], P.evaluate(l, w)])
    return complex(np.polynomial.polynomial.polyfit(v, values, degree)[0])


def htf_through_phase(transverse: HTF, phase_rate: HTF, orbit_rate, band_hz: float) -> HTF:
    """The input-to-output HTF of the module docstring's step 4 from ``G^t``
    (``transverse``), ``P`` (``phase_rate``) and ``ydot_lc``'s coefficients ``orbit_rate``.

    ``G_std`` adds the parts in quadrature, ``P``'s divided by ``max(|v|, 2 pi
    POLE_FIT_HZ)`` (the residue's own uncertainty, where its pole is near).
    """
    wp = 2 * np.pi / transverse.period
    N, L = transverse.n_harmonics // 2, phase_rate.n_harmonics // 2
    Mc = len(orbit_rate) // 2
    M = min(Mc, N + L)
    c = np.asarray(orbit_rate)[Mc - M:Mc + M + 1]
    b = np.array([pole_value(phase_rate, l) if abs(l) * wp <= 2 * np.pi * band_hz else 0j
                  for l in range(-L, L + 1)])
    w = transverse.omega
    G, var = transverse.G.copy(), transverse.G_std ** 2
    floor = 2 * np.pi * POLE_FIT_HZ
    eps = 1e-6 * (w[1] - w[0])
    for i, k in enumerate(transverse.harmonics):
        part, part_var = np.zeros(len(w), complex), np.zeros(len(w))
        for m in range(max(-M, k - L), min(M, k + L) + 1):
            l, v = k - m, w - m * wp
            on_pole = np.abs(v) < eps
            with np.errstate(divide="ignore", invalid="ignore"):
                rest = (phase_rate.evaluate(l, v) - b[l + L]) / (1j * v)
            if on_pole.any():  # the removable point: the derivative
                rest[on_pole] = (phase_rate.evaluate(l, v[on_pole] + eps)
                                 - phase_rate.evaluate(l, v[on_pole] - eps)) / (2j * eps)
            part += c[m + M] * rest
            part_var += (abs(c[m + M]) * phase_rate.evaluate_std(l, v)
                         / np.maximum(np.abs(v), floor)) ** 2
        on = transverse.identified[i]
        G[i] = np.where(on, G[i] + part, 0)
        var[i] = np.where(on, var[i] + part_var, 0)
    return HTF(transverse.harmonics, w, G, transverse.period, transverse.identified,
               dict(transverse.metadata), np.sqrt(var),
               marginal=MarginalMode(transverse.period, b, c))
