"""A slow drift of the sensor and of the orbit, found in a record and taken off it (SPEC 13).

A robot's output drifts: the sensor (temperature, an integrated IMU) and the
orbit itself (a sagging battery changes every orbit harmonic's amplitude over
minutes). Over the record, with ``tau`` in [-1, 1] across it,

    d(t) = sum_{p <= TREND_DEGREE} a_p P_p(tau)
         + sum_{k = 1..K} sum_{p <= ORBIT_DEGREE} P_p(tau) (b_kp cos(k wp t) + c_kp sin(k wp t)),

``P_p`` the Legendre polynomials, all coefficients real. Its window DFT is linear
in them. In a periodic experiment in steady state most output lines are reached
by no input line through any harmonic (the detection lines, the even lines, DC):
they hold noise, distortion and the drift, never the linear response. The drift
is fitted by least squares on those lines alone, so it takes nothing of the
response, and is taken off the samples where it is significant against the noise
on those lines and matters on the fitted ones (:func:`remove_drift`); the few lines
next to DC and the orbit harmonics that the free lines cannot pin down are then left
out of the fit.

A transient record (chirps) has no such lines: every output bin carries response,
and a ramp's spectrum near an orbit harmonic has the shape of a slow Floquet pole's
there, so the two cannot be told apart without a model of the free response. Such
records are left as they are here (``DriftEstimate.fitted`` False); with
``drift_transient`` the estimator fits the drift's columns beside the free response
(:func:`estimation.problem.transient_drift_columns`).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.polynomial import legendre
from scipy.ndimage import uniform_filter1d

from .record import Record
from .spectra import UNREACHED, line_reach, modulated_spectra, record_windows

TREND_DEGREE = 4  # the sensor's trend: Legendre degree of the k = 0 term
ORBIT_DEGREE = 2  # each orbit harmonic's amplitude: quadratic in time (SPEC 13)
DRIFT_HARMONICS = 40  # orbit harmonics k = 1..K modelled (below Nyquist less 1 Hz)
TRANSIENT_HARMONICS = 2  # ... in a transient record's residual, tested for: |k| <= 2
# ... and fitted with a transient record's response: every orbit harmonic within the fitted
# output band, at most this many (the columns join the Schur complement: 6 real ones a
# harmonic). A sag moves them all; on the 443 s chirps of a 1 % sag, |k| <= 2 left
# 15 / 14 / 11 % at 0.2 / 0.5 / 1 Hz, the band's 7 2.1 / 2.5 / 1.8 %
TRANSIENT_HARMONICS_MAX = 12
NULL_CUTOFF = 1e-9  # eigenvalues of the fit's normal matrix left out, relative to its largest
# the drift's significance (DriftEstimate.significance: about 1 for a fit to noise alone,
# white or low-frequency; 1.0-1.2 measured) above which it is taken off: a 0.1 % sag of the
# VHOP's drive stands at 146, a sensor drift of 10 times the response at 8e5
SIGNIFICANT = 10.0
# ... and its power on the fitted lines over the noise there above which it matters (a
# 0.1 % sag: 2e-3; the structure a strong distortion leaves on the free lines: 3e-5)
MATTERS = 1e-3
# ... and over the response there (mean line powers): below, the drift moves G by less than
# sqrt(1e-5) = 0.3 %, and taking it off would cost more (it takes the slow transient's tail)
AGAINST_RESPONSE = 1e-5
# what is left of the drift on a line beside the noise its fit carries there, relative to
# the drift: its model's error (noise-free, a 1 % sag of the VHOP's drive leaves 1e-6 of
# it; 1e-3 allows for drifts the model holds less well)
REMOVAL_ERROR = 1e-3
# a line is left out of the estimate where what is left of the drift there (the fit's
# noise, from its covariance, and its model's error) stands above this fraction of the
# line's own noise power; only within NEAR_BINS of DC or of an orbit harmonic, where the
# polynomials' spectra are steep (further out it is 1e-4 of a flat spectrum, and leaving
# a band of lines out would cost more than it)
UNFIT_OVER_NOISE = 0.5
NEAR_BINS = 10
NOISE_NEIGHBOURS = 16  # free lines either side over which the noise is averaged
ROW_CHUNK = 8192
TEST_LOW_HZ, TEST_BAND_HZ = 0.5, 5.0  # where a transient residual's white level is read  # rows of the drift's columns made at a time


@dataclass
class DriftEstimate:
    """The drift found in the records (output units, e.g. m), per record.

    Attributes
    ----------
    fitted : list of bool
        Whether each record's drift was fitted (steady windows only).
    removed : list of bool
        Whether it was taken off (where it matters, see ``leakage_over_noise``).
    rms : list of float
        The drift's rms over its span, offset left out (output units).
    output_rms : list of float
        The rms of the record's output over the same span with the drift taken off and
        its mean left out (the response and the noise): the drift's scale.
    leakage_over_noise : list of float
        The drift's power on the fitted (response) lines, away from DC and the orbit
        harmonics, over the noise's there (read off the lines no input reaches): above
        ``MATTERS`` it matters.
    significance : list of float
        Twice the drift's power on the lines it was fitted on over the noise there, per
        term: about 1 for a fit to noise alone; above ``SIGNIFICANT`` it is a drift.
    leakage_over_response : list of float
        The same power over the record's mean power on the fitted lines: above
        ``AGAINST_RESPONSE`` it mattered too.
    orbit_rms : list of float
        The rms of the drift's orbit harmonics (``k >= 1``; output units): the orbit's own
        change, as a sagging drive makes it (a sensor's drift has none).
    orbit_significance : list of float
        ``significance`` of those terms alone: above ``SIGNIFICANT`` the orbit changed
        over the record, and the robot's dynamics may have changed with it.
    unfit_lines : list of int
        Lines left out of the fit where the drift was taken off (see :func:`drift_on_lines`).
    models : list of dict or None
        Per record, what was taken off (``coef``, ``span``, ``n_orbit`` of
        :func:`drift_signal`), or None.
    transient_tests : list
        Per record, ``[significance, over_response]`` of :func:`transient_drift_test` (a
        transient record's), or None.
    transient_found : list of bool
        Whether each record's test found a drift, which was then estimated with the
        response.
    transient_harmonics : list of int
        Per record where a drift was found, the highest orbit harmonic whose terms alone
        stand above ``SIGNIFICANT`` in the residual (:func:`drift_harmonics`; 0: a trend
        only), which the estimate's drift columns then hold; else 0.
    n_terms : int
        Real coefficients per record.
    """

    fitted: list = field(default_factory=list)
    removed: list = field(default_factory=list)
    rms: list = field(default_factory=list)
    output_rms: list = field(default_factory=list)
    leakage_over_noise: list = field(default_factory=list)
    significance: list = field(default_factory=list)
    leakage_over_response: list = field(default_factory=list)
    orbit_rms: list = field(default_factory=list)
    orbit_significance: list = field(default_factory=list)
    unfit_lines: list = field(default_factory=list)
    models: list = field(default_factory=list)
    transient_tests: list = field(default_factory=list)
    transient_found: list = field(default_factory=list)
    transient_harmonics: list = field(default_factory=list)
    n_terms: int = 0

    @property
    def matters(self) -> bool:
        return any(self.removed) or any(self.transient_found)

    def statement(self) -> str:
        """One line naming the drift where it mattered (else "")."""
        if not self.matters:
            return ""
        if not any(self.removed):
            i = int(np.argmax([t[0] if f else -1 for f, t in zip(self.transient_found,
                                                                   self.transient_tests)]))
            s, r = self.transient_tests[i]
            return (f"drift: a slow drift of {np.sqrt(r):.3g} times the response's rms ({s:.3g} "
                    "times what noise alone would fit) was found in the residual and estimated "
                    "with the response")
        i = int(np.argmax([r if f else -1 for f, r in zip(self.removed, self.significance)]))
        text = (f"drift: a slow drift of {self.rms[i]:.3g} rms ({self.rms[i] / self.output_rms[i]:.3g} "
                f"times the rest of the output, {self.significance[i]:.3g} times what noise alone "
                f"would fit) was found on the lines no input reaches and taken off; on the fitted "
                f"lines it stood {self.leakage_over_noise[i]:.3g} times the noise")
        if self.orbit_significance[i] > SIGNIFICANT:
            text += (f"; {self.orbit_rms[i]:.3g} rms of it on the orbit's harmonics "
                     f"({self.orbit_significance[i]:.3g} times noise): the orbit itself changed "
                     "over the record (a sagging drive, a warming motor) and the robot's dynamics "
                     "may have changed with it: the HTF is the record's average")
        return text

    def to_dict(self) -> dict:
        return {"fitted": list(self.fitted), "removed": list(self.removed), "rms": list(self.rms),
                "output_rms": list(self.output_rms),
                "leakage_over_noise": list(self.leakage_over_noise),
                "significance": list(self.significance),
                "leakage_over_response": list(self.leakage_over_response),
                "orbit_rms": list(self.orbit_rms),
                "orbit_significance": list(self.orbit_significance),
                "unfit_lines": list(self.unfit_lines), "models": list(self.models),
                "transient_tests": list(self.transient_tests),
                "transient_found": list(self.transient_found),
                "transient_harmonics": list(self.transient_harmonics), "n_terms": self.n_terms,
                "statement": self.statement()}


def drift_basis(t, span, period: float, n_orbit: int):
    """The drift's real basis functions at times ``t`` (s): ``(n_terms, len(t))``, the
    trend's Legendre polynomials, then per harmonic ``k`` and degree ``p`` the cosine and
    sine terms (module docstring)."""
    tau = (2 * np.asarray(t, float) - (span[0] + span[1])) / (span[1] - span[0])
    wp = 2 * np.pi / period
    out = [legendre.legval(tau, np.eye(TREND_DEGREE + 1)[p]) for p in range(TREND_DEGREE + 1)]
    for k in range(1, n_orbit + 1):
        c, s = np.cos(k * wp * t), np.sin(k * wp * t)
        for p in range(ORBIT_DEGREE + 1):
            P = legendre.legval(tau, np.eye(ORBIT_DEGREE + 1)[p])
            out += [P * c, P * s]
    return np.array(out)


def basis_spectra(t, span, period: float, ks, m: int):
    """The window DFTs (bins ``0..m-1``) of the drift's pieces on samples at ``t`` (s):
    ``(trend, orbit)``, the Legendre polynomials over ``span`` to ``TREND_DEGREE``
    (``(TREND_DEGREE + 1, m)``) and those to ``ORBIT_DEGREE`` times ``exp(j k wp t)`` for
    each ``k`` of ``ks`` (``(ORBIT_DEGREE + 1, len(ks), m)``, by
    :func:`~estimation.spectra.modulated_spectra`: exact shifts where the window holds whole
    periods)."""
    tau = (2 * np.asarray(t, float) - (span[0] + span[1])) / (span[1] - span[0])
    trend = np.array([np.fft.fft(legendre.legval(tau, np.eye(TREND_DEGREE + 1)[p]))[:m]
                      for p in range(TREND_DEGREE + 1)])
    wp = 2 * np.pi / period
    orbit = np.array([modulated_spectra(legendre.legval(tau, np.eye(ORBIT_DEGREE + 1)[p]), t, ks,
                                        wp, m) for p in range(ORBIT_DEGREE + 1)])
    return trend, orbit


def window_columns(rec: Record, a: int, b: int, span, n_orbit: int, m: int) -> np.ndarray:
    """The window DFT (bins ``0..m-1``) of each basis function (:func:`drift_basis` order,
    real coefficients) on samples ``a:b``: complex ``(n_terms, m)``."""
    trend, orbit = basis_spectra(rec.t[a:b], span, rec.period, np.arange(-n_orbit, n_orbit + 1), m)
    cols = list(trend)
    for k in range(1, n_orbit + 1):
        for p in range(ORBIT_DEGREE + 1):
            up, down = orbit[p, n_orbit + k], orbit[p, n_orbit - k]
            cols += [(up + down) / 2, (up - down) / 2j]
    return np.array(cols)


def transient_drift_columns(t, period: float, m: int, n_orbit: int) -> np.ndarray:
    """The window DFTs (bins ``0..m-1``) of a transient window's drift on samples at ``t``
    (s), for :class:`~estimation.problem.HTFProblem`'s free columns: the trend over the
    window and the orbit harmonics ``0 < |k| <= n_orbit`` with complex coefficients (only
    ``w >= 0`` is fitted), shape (n_basis, m)."""
    ks = np.array([k for k in range(-n_orbit, n_orbit + 1) if k], dtype=int)
    trend, orbit = basis_spectra(t, (t[0], t[-1]), period, ks, m)
    return np.concatenate([trend, orbit.reshape(-1, m)])


def orbit_harmonics(rec: Record) -> int:
    """``K``: the orbit harmonics modelled, ``DRIFT_HARMONICS`` or fewer below Nyquist
    less 1 Hz."""
    return int(max(0, min(DRIFT_HARMONICS, np.floor((rec.fs / 2 - 1.0) * rec.period))))


class DriftFit(NamedTuple):
    """A record's drift as :func:`fit_drift` finds it."""

    coef: np.ndarray  # real coefficients, in drift_basis order (output units)
    span: tuple  # (start_s, stop_s) of the Legendre polynomials: the whole record
    n_orbit: int  # orbit harmonics modelled
    leakage_over_response: float  # DriftEstimate.leakage_over_response
    # the coefficients' covariance per unit noise variance of a fitted real part (the
    # normal matrix's pseudo-inverse): how the noise on the free lines enters the fit
    coef_cov: np.ndarray


def fit_drift(rec: Record) -> DriftFit | None:
    """``rec``'s drift, fitted on the lines of its steady windows that no input line
    reaches; None for a record without steady windows."""
    wins, steady = record_windows(rec, None)
    if not steady:
        return None
    # the whole record: its lead-in (which the free response is found on) is inside the span
    span = (float(rec.t[0]), float(rec.t[-1] + rec.dt))
    K = orbit_harmonics(rec)
    n_terms = TREND_DEGREE + 1 + 2 * K * (ORBIT_DEGREE + 1)
    G = np.zeros((n_terms, n_terms))  # on the free lines: the fit's normal matrix
    G_reached = np.zeros((n_terms, n_terms))  # on the reached lines: the drift's leakage
    rhs = np.zeros(n_terms)
    y2_reached = 0.0
    for a, b in wins:
        L = b - a
        m = min(L // 2, int(np.ceil((K + 1) / rec.period * L / rec.fs)) + 1)
        periods = int(round(L / (rec.period * rec.fs)))
        free = line_reach(rec.u[a:b], periods, m) == UNREACHED
        C = window_columns(rec, a, b, span, K, m)
        Y = np.fft.fft(rec.y[a:b])[:m]
        for c0 in range(0, m, ROW_CHUNK):
            rows = slice(c0, min(c0 + ROW_CHUNK, m))
            f = free[rows]
            # Re(C C^H) and Re(C Y^*) as real products of the (Re, Im) parts
            R = np.concatenate([C[:, rows].real, C[:, rows].imag], axis=1)
            ff = np.concatenate([f, f])
            G += R[:, ff] @ R[:, ff].T
            G_reached += R[:, ~ff] @ R[:, ~ff].T
            rhs += R[:, ff] @ np.concatenate([Y[rows].real, Y[rows].imag])[ff]
            y2_reached += float(np.sum(np.abs(Y[rows][~f]) ** 2))
    # the minimum-norm solution: terms the free lines do not see (a constant orbit
    # harmonic sits on its own even bin, which an odd design's fit never reads) stay 0
    w, V = np.linalg.eigh(G)
    keep = w > NULL_CUTOFF * w[-1]
    coef = V[:, keep] @ ((V[:, keep].T @ rhs) / w[keep])
    # its power on the reached (response) lines against the record's there
    leak = float(coef @ G_reached @ coef)
    coef_cov = (V[:, keep] / w[keep]) @ V[:, keep].T
    return DriftFit(coef, span, K, leak / max(y2_reached, 1e-300), coef_cov)


def drift_signal(coef, t, span, period: float, n_orbit: int) -> np.ndarray:
    """``d(t)`` of the coefficients ``coef`` (in :func:`drift_basis` order) at times ``t``:
    the orbit harmonics summed by powers of ``exp(j wp t)``, no basis matrix made."""
    t = np.asarray(t, float)
    tau = (2 * t - (span[0] + span[1])) / (span[1] - span[0])
    d = legendre.legval(tau, coef[:TREND_DEGREE + 1])
    if not n_orbit:
        return d
    bc = coef[TREND_DEGREE + 1:].reshape(n_orbit, ORBIT_DEGREE + 1, 2)
    z1 = np.exp(2j * np.pi / period * t)
    z = np.ones_like(z1)
    sums = np.zeros((ORBIT_DEGREE + 1, len(t)))
    for k in range(n_orbit):
        z *= z1  # exp(j (k + 1) wp t)
        for p in range(ORBIT_DEGREE + 1):
            # b cos + c sin = Re((b - j c) exp(j k wp t))
            sums[p] += (bc[k, p, 0] * z.real + bc[k, p, 1] * z.imag)
    for p in range(ORBIT_DEGREE + 1):
        d += legendre.legval(tau, np.eye(ORBIT_DEGREE + 1)[p]) * sums[p]
    return d


def fit_noise_gain(rec: Record, a: int, b: int, fit: DriftFit, bins) -> np.ndarray:
    """The power the drift's fit ``fit`` carries onto ``bins`` of window ``a:b``'s DFT per
    unit noise power on the lines it was fitted on (noise taken white near them):
    ``E |D_fit - D|^2 / E |N|^2`` on each bin, from the coefficients' covariance."""
    bins = np.asarray(bins, dtype=np.int64)
    m = int(bins.max()) + 1 if bins.size else 1
    C = window_columns(rec, a, b, fit.span, fit.n_orbit, m)[:, bins]
    # a real part's noise is half a bin's power
    return 0.5 * (np.einsum("iq,ij,jq->q", C.real, fit.coef_cov, C.real)
                  + np.einsum("iq,ij,jq->q", C.imag, fit.coef_cov, C.imag))


def drift_on_lines(rec: Record, d: np.ndarray, fit: DriftFit, d_orbit: np.ndarray):
    """``(ratio, chi2, chi2_orbit, unfit)`` of the drift ``d`` (on ``rec.t``, fitted as
    ``fit``; ``d_orbit`` its orbit harmonics alone) in
    ``rec``'s steady windows: its power on the reached (response) lines over the noise's
    there (beyond ``NEAR_BINS`` of DC and of the orbit harmonics), the noise read off
    the lines no input reaches once the drift is taken off, averaged over the
    ``NOISE_NEIGHBOURS`` free lines either side of each line (coloured noise is local:
    a fit to low-frequency noise is no drift); ``chi2``, the drift's power on the lines it
    was fitted on over that noise, summed (a fit to noise alone gives half its number of
    terms, whatever the noise's colour), ``chi2_orbit`` the same of ``d_orbit``; and the
    reached lines where what is left of the
    drift would stand above ``UNFIT_OVER_NOISE`` of that noise: the noise its fit carries
    there (``fit.coef_cov``, the local noise taken for the free lines' that the nearby
    terms are fitted on) and ``REMOVAL_ERROR`` of it. These are the lowest input lines and
    those next to the orbit harmonics, whose output the free lines around them cannot tell
    from a drift (on the 440 s multisine under a 1 % sag, the first line's is 40 times its
    noise)."""
    wins, _ = record_windows(rec, None)
    L = wins[0][1] - wins[0][0]
    m = L // 2 + 1
    periods = int(round(L / (rec.period * rec.fs)))
    near = np.abs((np.arange(m) + periods // 2) % periods - periods // 2) <= NEAR_BINS
    bad = np.zeros(m, bool)
    drift_power = noise_power = chi2 = chi2_orbit = 0.0
    for a, b in wins:
        reach = line_reach(rec.u[a:b], periods, m)
        free = reach == UNREACHED
        free[0] = False
        D = np.fft.rfft(d[a:b])
        R2 = np.abs(np.fft.rfft(rec.y[a:b]) - D) ** 2
        lines = np.flatnonzero(free)
        local = uniform_filter1d(R2[lines], 2 * NOISE_NEIGHBOURS + 1, mode="nearest")
        noise = np.interp(np.arange(m), lines, local)
        # the lines next to DC and the orbit harmonics left out of the ratio: there even a
        # fit to noise stands high (the polynomials' spectra are steep)
        reached = ~free & ~near
        drift_power += float(np.sum(np.abs(D[reached]) ** 2))
        noise_power += float(np.sum(noise[reached]))
        chi2 += float(np.sum(np.abs(D[free]) ** 2 / noise[free]))
        chi2_orbit += float(np.sum(np.abs(np.fft.rfft(d_orbit[a:b])[free]) ** 2 / noise[free]))
        # the fit's noise on the lines near DC and the orbit harmonics that it modelled
        m_fit = min(m, int(np.ceil((fit.n_orbit + 1) / rec.period * L / rec.fs)) + 1)
        q = np.flatnonzero(near[:m_fit] & (reach[:m_fit] != UNREACHED))
        left = noise[q] * fit_noise_gain(rec, a, b, fit, q) + REMOVAL_ERROR ** 2 * np.abs(D[q]) ** 2
        bad[q[left > UNFIT_OVER_NOISE * noise[q]]] = True
    return (drift_power / max(noise_power, 1e-300), chi2, chi2_orbit,
            tuple(int(q) for q in np.flatnonzero(bad)))


def remove_drift(records) -> tuple:
    """``(records, DriftEstimate)``: each record with its drift (:func:`fit_drift`) taken
    off its output where it matters (its significance above ``SIGNIFICANT``, its leakage
    onto the fitted lines above ``MATTERS`` of the noise there and ``AGAINST_RESPONSE`` of
    the response), the lines where what is
    left of it would stand above the noise left out of the fit
    (``SteadyWindows.unfit_lines``); other records unchanged."""
    out, est = [], DriftEstimate()
    for rec in records:
        found = fit_drift(rec)
        if found is None:
            out.append(rec)
            for name, value in (("fitted", False), ("removed", False), ("rms", 0.0),
                                ("output_rms", float("nan")), ("leakage_over_noise", 0.0),
                                ("significance", 0.0),
                                ("leakage_over_response", 0.0), ("orbit_rms", 0.0),
                                ("orbit_significance", 0.0), ("unfit_lines", 0),
                                ("models", None)):
                getattr(est, name).append(value)
            continue
        d = drift_signal(found.coef, rec.t, found.span, rec.period, found.n_orbit)
        y = rec.y - d
        trend_free = found.coef.copy()
        trend_free[:TREND_DEGREE + 1] = 0.0
        d_orbit = drift_signal(trend_free, rec.t, found.span, rec.period, found.n_orbit)
        over_noise, chi2, chi2_orbit, unfit = drift_on_lines(rec, d, found, d_orbit)
        significance = 2 * chi2 / len(found.coef)
        n_orbit_terms = len(found.coef) - TREND_DEGREE - 1
        removed = (significance > SIGNIFICANT and over_noise > MATTERS
                   and found.leakage_over_response > AGAINST_RESPONSE)
        unfit = unfit if removed else ()
        est.fitted.append(True)
        est.removed.append(bool(removed))
        est.rms.append(float(np.std(d)))
        est.output_rms.append(float(np.std(y)))
        est.leakage_over_noise.append(float(over_noise))
        est.significance.append(float(significance))
        est.leakage_over_response.append(float(found.leakage_over_response))
        est.orbit_rms.append(float(np.std(d_orbit)))
        est.orbit_significance.append(float(2 * chi2_orbit / n_orbit_terms) if n_orbit_terms else 0.0)
        est.unfit_lines.append(len(unfit))
        est.models.append({"coef": found.coef.tolist(), "span": list(found.span),
                           "n_orbit": found.n_orbit} if removed else None)
        est.n_terms = len(found.coef)
        out.append(dataclasses.replace(rec, y=y, steady=dataclasses.replace(rec.steady, unfit_lines=unfit))
                   if removed else rec)
    return out, est


def transient_residual(rec: Record, htf) -> tuple:
    """``(r, yhat, white)``: a transient record's residual ``y - htf.predict(u)`` (a first
    estimate without the drift), that prediction, and the residual's white level per sample
    read below ``TEST_BAND_HZ`` (the median of a chi2 with 2 degrees of freedom)."""
    yhat = htf.predict(rec.u, fs=rec.fs, t0=rec.t[0])
    r = rec.y - yhat
    R2 = np.abs(np.fft.rfft(r)) ** 2
    f = np.fft.rfftfreq(len(r), 1 / rec.fs)
    band = (f > TEST_LOW_HZ) & (f < TEST_BAND_HZ)
    return r, yhat, float(np.median(R2[band])) / np.log(2) / len(r)


def transient_drift_test(rec: Record, r, yhat, white: float) -> tuple:
    """``(significance, over_response)`` of a drift in a transient record's residual ``r``
    (:func:`transient_residual`, with ``yhat`` and ``white``): the power its least squares
    fit on :func:`drift_basis` (``TRANSIENT_HARMONICS`` orbit harmonics) explains, per
    term, over the white level (about 1 for noise alone), and over the prediction's power."""
    B = drift_basis(rec.t, (rec.t[0], rec.t[-1]), rec.period, TRANSIENT_HARMONICS).T
    c, *_ = np.linalg.lstsq(B, r, rcond=None)
    explained = float(np.sum((B @ c) ** 2))
    return explained / (B.shape[1] * white), explained / float(np.sum(yhat ** 2))


def drift_harmonics(rec: Record, r, white: float, n_max: int = TRANSIENT_HARMONICS_MAX) -> int:
    """The highest orbit harmonic ``k <= n_max`` of a drift in a transient record's residual
    ``r`` (white level ``white``, :func:`transient_residual`) whose terms alone
    (``2 (ORBIT_DEGREE + 1)`` of them) explain more than ``SIGNIFICANT`` times what noise
    alone would, per term, in a least-squares fit of :func:`drift_basis` to ``n_max``
    harmonics; 0 where none does. A sensor's drift holds no orbit harmonic, a sagging
    drive all of them."""
    span = (rec.t[0], rec.t[-1])
    n_terms = TREND_DEGREE + 1 + 2 * n_max * (ORBIT_DEGREE + 1)
    G, b = np.zeros((n_terms, n_terms)), np.zeros(n_terms)
    for a in range(0, len(r), ROW_CHUNK * 4):  # the basis a chunk of samples at a time
        B = drift_basis(rec.t[a:a + ROW_CHUNK * 4], span, rec.period, n_max)
        G += B @ B.T
        b += B @ r[a:a + ROW_CHUNK * 4]
    c = np.linalg.lstsq(G, b, rcond=None)[0]
    per = 2 * (ORBIT_DEGREE + 1)
    found = 0
    for k in range(1, n_max + 1):
        blk = slice(TREND_DEGREE + 1 + (k - 1) * per, TREND_DEGREE + 1 + k * per)
        explained = float(c[blk] @ G[blk, blk] @ c[blk])
        if explained / (per * white) > SIGNIFICANT:
            found = k
    return found


def transient_drift_found(records, htf, est=None) -> "DriftEstimate":
    """``est`` (a :class:`DriftEstimate` or None) with each transient record's
    :func:`transient_drift_test` against ``htf`` (None for a steady record), whether it
    found a drift (significance above ``SIGNIFICANT`` and power above ``AGAINST_RESPONSE``
    of the prediction's) and, where it did, its orbit harmonics (:func:`drift_harmonics`)."""
    est = DriftEstimate() if est is None else est
    est.transient_tests, est.transient_found, est.transient_harmonics = [], [], []
    for rec in records:
        test, found, harmonics = None, False, 0
        if rec.steady is None:
            residual = transient_residual(rec, htf)
            test = [float(v) for v in transient_drift_test(rec, *residual)]
            found = test[0] > SIGNIFICANT and test[1] > AGAINST_RESPONSE
            if found:
                harmonics = drift_harmonics(rec, residual[0], residual[2])
        est.transient_tests.append(test)
        est.transient_found.append(bool(found))
        est.transient_harmonics.append(harmonics)
    return est


def drift_taken_off(rec: Record, model) -> Record:
    """``rec`` with the drift ``model`` (a :attr:`DriftEstimate.models` entry, or None)
    taken off its output, as the estimate saw it."""
    if model is None:
        return rec
    d = drift_signal(np.asarray(model["coef"]), rec.t, model["span"], rec.period, model["n_orbit"])
    return dataclasses.replace(rec, y=rec.y - d)
