"""A slow drift of the sensor and of the orbit (SPEC 13) on the synthetic LTP system of
``ltp_reference``: the drift added is known, and so is the HTF (harmonic balance)."""
import numpy as np
import pytest

import ltp_reference as L
from estimation import Record, estimate_htf, multisine
from estimation.drift import (NEAR_BINS, SIGNIFICANT, drift_signal, fit_drift, fit_noise_gain,
                             remove_drift)
from estimation.spectra import UNREACHED, line_reach, record_windows

FS = 1000.0
NOISE = 2e-3  # output noise std; the response's rms is about 0.3


@pytest.fixture(scope="module")
def clean():
    ms = multisine(period=L.T, duration_s=120.0, f_max_hz=3.0, rms=1.0, fs=FS, lead_in_s=5.0)
    y = L.simulate(ms.t, ms.u) + np.random.default_rng(7).normal(0.0, NOISE, len(ms.t))
    return ms, y


def record(ms, y):
    return Record(ms.t, ms.u, y, L.T, {"steady_windows_s": ms.steady_windows_s,
                                       "steady_realisations": ms.steady_realisations})


def known_drift(t, scale, k=3):
    """A sensor's warm-up and ramp, and the orbit harmonic ``k`` whose amplitude grows
    linearly (a sagging drive), each ``scale`` rms (output units)."""
    s = t / t[-1]
    sensor = (1 - np.exp(-t / 150.0)) + 0.3 * s
    sensor = (sensor - sensor.mean()) / np.std(sensor) * scale + 0.05
    orbit = scale * np.sqrt(2) * s * np.cos(k * L.WP * t + 0.4)
    return sensor + orbit


def g0_error(htf):
    """rms of G_0 - the harmonic-balance G_0 over 0.2-2.5 Hz, relative to its rms."""
    i = htf.n_harmonics // 2
    sel = htf.identified[i] & (htf.f_hz > 0.2) & (htf.f_hz < 2.5)
    w = htf.omega[sel][::5]
    g = L.htf_harmonic_balance(0, w, n_trunc=12)
    return float(np.sqrt(np.mean(np.abs(htf.evaluate(0, w) - g) ** 2) / np.mean(np.abs(g) ** 2)))


def test_the_drift_fitted_is_the_drift_added(clean):
    ms, y = clean
    d = known_drift(ms.t, 10 * np.std(y))
    (rec,), est = remove_drift([record(ms, y + d)])
    assert est.removed == [True] and est.significance[0] > 1e4
    # what is left of it, over the steady block, against the noise it sits in
    a, b = (int(round(x * FS)) for x in ms.steady_windows_s[0])
    left = rec.y[a:b] - y[a:b]
    # a linear drift leaves 0.16 NOISE (the noise its 245 terms fit), this one 0.18
    assert np.std(left) < 0.3 * NOISE
    assert est.rms[0] == pytest.approx(np.std(d), rel=1e-3)


def test_a_drift_of_ten_times_the_response_costs_little(clean):
    ms, y = clean
    d = known_drift(ms.t, 10 * np.std(y))
    base = g0_error(estimate_htf(record(ms, y), 9, floquet_multipliers=None)[0])
    htf, info = estimate_htf(record(ms, y + d), 9, floquet_multipliers=None)
    raw, _ = estimate_htf(record(ms, y + d), 9, floquet_multipliers=None, drift=False)
    assert g0_error(htf) < 1.2 * base
    assert g0_error(raw) > 100 * base  # what it costs when left in (3000 times)
    assert info.limit.startswith("drift: ") and info.drift["removed"] == [True]
    assert htf.lines.limit.startswith("drift: ")


def test_what_is_left_of_the_drift_is_the_noise_its_fit_carries(clean):
    # next to DC and the orbit harmonics the reached lines' drift is read off the free lines
    # around them: what is left there is the noise the fit carries (its covariance), 1600
    # times a line's own noise on the first line; a bin's |error|^2 over its expected value is
    # exponential (chi2 with 2 degrees of freedom over 2): mean 1, median ln 2
    ms, _ = clean
    y = L.simulate(ms.t, ms.u) + np.random.default_rng(8).normal(0.0, NOISE, len(ms.t))
    d = known_drift(ms.t, 10 * np.std(y))
    rec = record(ms, y + d)
    fit = fit_drift(rec)
    left = drift_signal(fit.coef, rec.t, fit.span, rec.period, fit.n_orbit) - d
    (a, b), = record_windows(rec, None)[0]
    periods = int(round((b - a) / (L.T * FS)))
    q = np.arange(fit.n_orbit * periods)
    near = np.abs((q + periods // 2) % periods - periods // 2) <= NEAR_BINS
    q = q[near & (line_reach(rec.u[a:b], periods, q[-1] + 1) != UNREACHED)]
    ratio = np.abs(np.fft.rfft(left[a:b])[q]) ** 2 / (fit_noise_gain(rec, a, b, fit, q)
                                                      * NOISE ** 2 * (b - a))
    assert len(q) > 200 and 0.7 < np.mean(ratio) < 1.4 and 0.5 < np.median(ratio) < 0.9
    (_, est) = remove_drift([rec])
    assert est.unfit_lines[0] > 0  # the lines where it stands above half their noise


def test_a_changing_orbit_is_told_from_a_drifting_sensor(clean):
    # known_drift's two parts alone: a sensor's trend, a growing orbit harmonic (the
    # response's rms)
    ms, y = clean
    orbit = np.std(y) * np.sqrt(2) * ms.t / ms.t[-1] * np.cos(3 * L.WP * ms.t + 0.4)
    sensor = known_drift(ms.t, 10 * np.std(y)) - 10 * orbit
    (_, by_sensor) = remove_drift([record(ms, y + sensor)])
    (_, by_orbit) = remove_drift([record(ms, y + orbit)])
    assert by_sensor.removed == by_orbit.removed == [True]
    assert by_sensor.orbit_significance[0] < 0.3 * SIGNIFICANT  # noise's fit: about 1
    assert "orbit itself changed" not in by_sensor.statement()
    assert by_orbit.orbit_significance[0] > 100 * SIGNIFICANT
    assert by_orbit.orbit_rms[0] == pytest.approx(np.std(orbit), rel=0.02)
    assert "the orbit itself changed" in by_orbit.statement()


def test_noise_alone_is_no_drift(clean):
    ms, y = clean
    rec = record(ms, y)
    (same,), est = remove_drift([rec])
    assert same is rec and est.removed == [False]
    # a fit to noise alone: about 1 (1.0-1.2 measured, white and AR(1))
    assert 0.7 < est.significance[0] < 0.3 * SIGNIFICANT
    htf, info = estimate_htf(rec, 9, floquet_multipliers=None)
    assert "drift" not in info.limit


def test_a_transient_record_is_left_alone(clean):
    ms, y = clean
    rec = Record(ms.t, ms.u, y, L.T)
    assert fit_drift(rec) is None
    (same,), est = remove_drift([rec])
    assert same is rec and est.fitted == [False]


def test_a_transient_record_estimates_its_drift_with_the_response(clean):
    # the same multisine read as a transient record (no steady blocks), its free response on
    # the system's own multiplier exp(-A0 T); the drift's columns beside it (the orbit's
    # harmonics |k| <= 2 only: the sag here on k = 1)
    ms, y = clean
    mu = (float(np.exp(-L.A0 * L.T)),)
    d = known_drift(ms.t, 10 * np.std(y), k=1)
    base, base_info = estimate_htf(Record(ms.t, ms.u, y, L.T), 9, floquet_multipliers=mu)
    assert base_info.drift["transient_found"] == [False]  # noise alone: no drift
    assert base_info.drift["transient_tests"][0][0] < SIGNIFICANT  # 4.6 (VHOP chirps: 0.8-1.4)
    found, info = estimate_htf(Record(ms.t, ms.u, y + d, L.T), 9, floquet_multipliers=mu)
    assert info.drift["transient_found"] == [True] and info.limit.startswith("drift: ")
    without = estimate_htf(Record(ms.t, ms.u, y + d, L.T), 9, floquet_multipliers=mu,
                           drift_transient=False)[0]
    assert g0_error(found) < 1.5 * g0_error(base)  # 0.97 measured
    assert g0_error(without) > 20 * g0_error(base)  # 2600 measured


def test_a_transient_record_holds_the_orbit_harmonics_its_drift_has(clean):
    # a growing third orbit harmonic (beyond the |k| <= 2 the test looks at) read as a
    # transient record: the drift test finds it, its harmonics found are 3 (the highest
    # whose terms stand above noise), and the estimate takes it with the response; a
    # sensor's drift holds no orbit harmonic (the trend alone)
    ms, y = clean
    mu = (float(np.exp(-L.A0 * L.T)),)
    base = estimate_htf(Record(ms.t, ms.u, y, L.T), 9, floquet_multipliers=mu)[0]
    d = known_drift(ms.t, 10 * np.std(y), k=3)
    orbit = np.std(y) * 10 * np.sqrt(2) * ms.t / ms.t[-1] * np.cos(3 * L.WP * ms.t + 0.4)
    found, info = estimate_htf(Record(ms.t, ms.u, y + d, L.T), 9, floquet_multipliers=mu)
    assert info.drift["transient_found"] == [True] and info.drift["transient_harmonics"] == [3]
    assert g0_error(found) < 1.5 * g0_error(base)  # 3.5e-4 against 3.8e-4 (|k| <= 2: 3.0e-2)
    sensor, s_info = estimate_htf(Record(ms.t, ms.u, y + d - orbit, L.T), 9, floquet_multipliers=mu)
    assert s_info.drift["transient_found"] == [True] and s_info.drift["transient_harmonics"] == [0]
    assert g0_error(sensor) < 1.5 * g0_error(base)
