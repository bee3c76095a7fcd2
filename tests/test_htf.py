import numpy as np
import pytest

import ltp_reference as L
from estimation.htf import HTF


@pytest.fixture(scope="module")
def balance_htf():
    """The test system's HTF by harmonic balance on a 0.0025 Hz grid, |k| <= 4."""
    f = np.arange(-14.0, 14.0 + 1e-9, 0.0025)
    ks = np.arange(-4, 5)
    G = np.array([L.htf_harmonic_balance(k, 2 * np.pi * f, n_trunc=12) for k in ks])
    return HTF(ks, 2 * np.pi * f, G, L.T)


def test_predict_matches_simulation(balance_htf):
    # The convention Y(w) = sum_k G_k(w) U(w - k wp): predicting the steady
    # response to a 1.3 Hz sinusoid must match an independent time-domain
    # simulation once the start transient (time constant 0.5 s) has died.
    fs = 1000.0  # the simulation holds u first-order: gain error (pi f / fs)^2 / 3 = 6e-6
    t = np.arange(int(40 * fs)) / fs
    # a smooth 5 s fade in and out keeps u inside the grid's +-14 Hz, where G
    # is known: an abrupt start or end would ring through the grid's edge
    fade = np.clip(np.minimum(t, t[-1] - t) / 5, 0, 1)
    fade = 0.5 - 0.5 * np.cos(np.pi * fade)
    u = 0.1 * fade * np.sin(2 * np.pi * 1.3 * t)
    y = L.simulate(t, u)
    yhat = balance_htf.predict(u, fs=fs)
    win = (t > 15) & (t < 25)
    err = np.sqrt(np.mean((y[win] - yhat[win]) ** 2) / np.mean(y[win] ** 2))
    # harmonics |k| > 4 carry ~(a1 / 2 wp)^5 ~ 1e-8 of the output; linear
    # interpolation on a 0.0025 Hz grid errs by dw^2 |G''| / 8 ~ 1e-5 of |G|
    assert err < 3e-5


def test_steady_sinusoid_is_exact_against_a_long_simulation(balance_htf):
    # SPEC 11: the closed-form steady state of a sinusoid switched on at t = 0 (no fade,
    # no window) against the independent simulation 30 s later, 60 time constants past
    # the start-up transient (e^-60 of it left)
    fs, f = 1000.0, 1.3
    t = np.arange(int(40 * fs)) / fs
    u = 0.1 * np.sin(2 * np.pi * f * t)
    y = L.simulate(t, u)
    win = t > 30
    yhat = balance_htf.steady_sinusoid(f, t[win], amplitude=0.1)
    err = np.sqrt(np.mean((y[win] - yhat) ** 2) / np.mean(y[win] ** 2))
    # the same bounds as the faded prediction above: interpolation ~1e-5, first-order hold 6e-6
    assert err < 3e-5
    # through an FFT window the abrupt start rings through the grid's +-14 Hz edge
    yfft = balance_htf.predict(u, fs=fs)[win]
    err_fft = np.sqrt(np.mean((y[win] - yfft) ** 2) / np.mean(y[win] ** 2))
    assert err < err_fft
    with pytest.raises(ValueError, match="f_hz=-1"):
        balance_htf.steady_sinusoid(-1.0, t)


def test_steady_sinusoid_equals_the_sum_of_its_lines(balance_htf):
    # SPEC 11's formula term by term, 2 n_h exponentials, against the Horner evaluation
    h, f, A, ts = balance_htf, 0.83, 0.1, 0.37
    t = np.arange(0.0, 7.0, 1e-3)
    w = 2 * np.pi * f
    y = np.zeros(t.shape, complex)
    for k in h.harmonics:
        wk = k * h.omega_p
        y += (h.evaluate(int(k), np.array([w + wk]))[0] * np.exp(1j * ((w + wk) * t - w * ts))
              - h.evaluate(int(k), np.array([-w + wk]))[0] * np.exp(1j * ((wk - w) * t + w * ts)))
    direct = (A / 2j * y).real
    # rounding: n_h = 9 multiply-adds on |z| = 1 against exponentials of arguments up to 1e3 rad
    assert np.max(np.abs(h.steady_sinusoid(f, t, amplitude=A, t_start=ts) - direct)) < 1e-12 * np.max(np.abs(direct))


def test_real_symmetry_and_evaluate(balance_htf):
    w = 2 * np.pi * np.array([0.7, 3.1])
    for k in (-2, 1, 3):
        np.testing.assert_allclose(balance_htf.evaluate(-k, -w), np.conj(balance_htf.evaluate(k, w)),
                                   rtol=1e-9)
        np.testing.assert_allclose(balance_htf.evaluate(k, w), L.htf_harmonic_balance(k, w), rtol=1e-3)
    # outside the grid and its mirror: zero (not identified)
    assert balance_htf.evaluate(0, 2 * np.pi * 50.0) == 0
    with pytest.raises(ValueError, match="k=9"):
        balance_htf.evaluate(9, w)


def test_save_load_roundtrip(tmp_path, balance_htf):
    p = balance_htf.save(tmp_path / "h.npz")
    with np.load(p) as f:
        assert {"omega", "harmonics", "G", "period"} <= set(f.files)
    back = HTF.load(p)
    np.testing.assert_array_equal(back.G, balance_htf.G)
    assert back.period == L.T


def test_to_frd_gives_back_g_k(balance_htf):
    # the test extra installs python-control: a missing one is a broken install, not a skip
    import control

    h = balance_htf
    for k in (0, 1):
        frd = h.to_frd(k)
        assert isinstance(frd, control.FrequencyResponseData)
        nu = frd.omega
        # control's own evaluation at the grid points and between them
        np.testing.assert_allclose(frd.eval(nu[::7]), h.evaluate(k, nu[::7] + k * h.omega_p),
                                   rtol=1e-9)
        mid = 0.5 * (nu[10:-10:13] + nu[11:-9:13])
        np.testing.assert_allclose(frd.eval(mid), h.evaluate(k, mid + k * h.omega_p),
                                   rtol=1e-3, atol=1e-6 * np.abs(h.G).max())
    # at k = 0 the known HTF of the test system, computed afresh by harmonic balance
    nu = h.to_frd(0).omega[5:-5:50]
    ref = L.htf_harmonic_balance(0, nu, n_trunc=12)
    np.testing.assert_allclose(h.to_frd(0).eval(nu), ref, rtol=1e-9)
    with pytest.raises(ValueError, match="k=99 is outside"):
        h.to_frd(99)


def test_load_refuses_files_that_are_not_htfs(tmp_path):
    np.savez(tmp_path / "rec.npz", t=np.arange(3.0), u=np.zeros(3), y=np.zeros(3), period=0.33)
    with pytest.raises(ValueError, match=r"rec.npz is not an HTF file: it lacks \['G', 'harmonics', 'omega'\]"):
        HTF.load(tmp_path / "rec.npz")
    (tmp_path / "h.npz").write_text("not a zip")
    with pytest.raises(ValueError, match="h.npz is not an HTF file"):
        HTF.load(tmp_path / "h.npz")


def test_plot(balance_htf):
    import matplotlib
    matplotlib.use("Agg")
    axes = balance_htf.plot()
    assert axes.shape == (2, 5)


def test_one_fft_serves_every_harmonic_where_the_period_is_whole_samples():
    # where wp is q whole bins, FFT(u exp(j k wp t)) is FFT(u) shifted by k q bins times
    # exp(j k wp t0): against the modulated transforms themselves, at t0 = 0.7 s, and the
    # power-of-2 length where the period is no whole number of samples
    from estimation.htf import input_lines, prediction_length

    fs, T, t0 = 1000.0, 0.33, 0.7
    u = np.random.default_rng(0).standard_normal(2000)
    n_fft = prediction_length(5000, T * fs)
    assert n_fft % 330 == 0 and n_fft >= 5000
    assert prediction_length(5000, 330.5) == 8192
    sel = np.arange(0, n_fft, 7)
    lines = input_lines(u, fs, t0, 2 * np.pi / T, n_fft, sel)
    t = t0 + np.arange(len(u)) / fs
    for k in (-3, 0, 1, 5):
        direct = np.fft.fft(u * np.exp(1j * k * 2 * np.pi / T * t), n_fft)[sel]
        np.testing.assert_allclose(lines(k), direct, atol=1e-10 * np.abs(direct).max())
