"""Uncertainty, several records and noise robustness of the estimator on the VHOP."""
import dataclasses

import numpy as np
import pytest

from estimation import HTF, Record, estimate_htf
from estimation.record import RecordError
from validation.experiments import IdentConfig, identification_record, identify

# A short jump-free chirp experiment (11 copies of 10 s, n_h = 11) keeps ten
# noise seeds affordable; the noise enters after the simulation, so one
# simulation serves every seed.
CFG = IdentConfig(layout="jump-free", duration_s=10.0, n_copies=11, n_harmonics=11).robust()
SNR = 12.5


@pytest.fixture(scope="module")
def clean_record():
    return identification_record(CFG)


@pytest.fixture(scope="module")
def model_htf(vhop_lc):
    from validation.theory_htf import theory_htf
    return theory_htf(vhop_lc, 11, band_hz=5.0, df_hz=0.005)


def noisy(rec, seed):
    rng = np.random.default_rng(seed)
    sigma = np.sqrt(np.mean(rec.y ** 2) / SNR)
    return Record(rec.t, rec.u, rec.y + rng.normal(0, sigma, rec.y.shape), rec.period)


def values(htf, ref, k, f_lo=0.3, f_hi=4.5):
    i = k + htf.n_harmonics // 2
    nu = np.abs(htf.omega - k * htf.omega_p) / (2 * np.pi)
    sel = (nu >= f_lo) & (nu <= f_hi) & htf.identified[i]
    return htf.G[i, sel], htf.G_std[i, sel], ref.evaluate(k, htf.omega[sel])


def test_two_sigma_band_covers_the_model_based_htf(clean_record, model_htf):
    # Issue 8: over 10 seeds at SNR 12.5 the fraction of model-based G_k
    # (|k| <= 2, input 0.3-4.5 Hz) within 2 G_std of the estimate lies in
    # [80 %, 99.5 %]. A complex Gaussian error gives 1 - exp(-4) = 98.2 %; a
    # band 15 % too wide gives 99.5 %, the penalty's bias pulls it lower.
    hits, n = 0, 0
    for seed in range(10):
        htf, info, _ = identify(dataclasses.replace(CFG, seed=seed), record=noisy(clean_record, seed))
        for k in range(-2, 3):
            g, s, r = values(htf, model_htf, k)
            hits += int(np.sum(np.abs(g - r) <= 2 * s))
            n += len(g)
    coverage = hits / n
    assert 0.80 <= coverage <= 0.995, coverage


def test_white_noise_bins_drawn_directly_match_the_fft_of_white_noise():
    # the input-noise probes draw the DFT bins of white noise (variance L, N[-q] = conj N[q])
    # instead of an FFT of a time series: the same second moments as the modulated spectra
    # of time-domain draws, for the pairs that read one bin (covariance) and mirror bins
    # (pseudo-covariance), to the Monte Carlo error of 4000 draws (1.6 %, here 4 sigma)
    from types import SimpleNamespace
    from estimation.spectra import modulated_spectra
    from estimation.uncertainty import white_spectra

    fs, T, L, m = 100.0, 0.5, 400, 60  # 8 bins per harmonic
    wp, h = 2 * np.pi / T, np.arange(-2, 3)
    w = SimpleNamespace(L=L, t0=0.37)
    rng = np.random.default_rng(0)
    direct = np.array([white_spectra(rng, w, h, wp, fs, m) for _ in range(4000)])
    t = w.t0 + np.arange(L) / fs
    fft = np.array([modulated_spectra(rng.standard_normal(L), t, h, wp, m) for _ in range(4000)])
    for X in (direct, fft):
        assert abs(np.mean(np.abs(X) ** 2) / L - 1) < 0.02
    for moment in (lambda X: X[:, 2, 10] * np.conj(X[:, 3, 18]),  # both read bin 10
                   lambda X: X[:, 2, 8] * X[:, 4, 8]):  # bins 8 and -8
        a, b = (np.mean(moment(X)) / L for X in (direct, fft))
        assert abs(a) > 0.9 and abs(a - b) < 0.065, (a, b)


def test_input_noise_level_is_the_response_of_a_noise_record():
    # the expected power of the estimate's response to white input noise, against the
    # design HTFProblem builds from a record whose input is white noise (averaged over
    # 200 rows a band: 7 % of Monte Carlo error)
    import ltp_reference as L
    from estimation import chirp_train
    from estimation.problem import HTFProblem
    from estimation.uncertainty import input_noise_level, input_noise_response

    c = chirp_train(period=L.T, f1_hz=2.0, duration_s=20.0, n_copies=10, fs=50.0)
    rec = Record(c.t, c.u, L.simulate(c.t, c.u), L.T)
    prob = HTFProblem([rec], 3, 3.0)
    g = prob.values(*prob.solve(1e-6))
    level = input_noise_level(prob, g, [0.01])
    noise = np.random.default_rng(1).normal(0, 0.1, len(c.u))
    other = HTFProblem([Record(c.t, noise, rec.y, L.T)], 3, 3.0)
    direct = np.abs(other.A @ g) ** 2 * prob.norm / other.norm
    n = len(level) // 200 * 200
    ratio = direct[:n].reshape(-1, 200).mean(1) / level[:n].reshape(-1, 200).mean(1)
    assert np.all(np.abs(ratio - 1) < 0.3) and abs(np.median(ratio) - 1) < 0.1, ratio
    drawn = np.mean(np.abs(input_noise_response(prob, g, [0.01], 64, 0)) ** 2, axis=1)
    assert abs(drawn.sum() / level.sum() - 1) < 0.05


def input_noisy(rec, seed):
    rng = np.random.default_rng(seed)
    sigma = np.sqrt(np.mean(rec.u ** 2) / SNR)
    return Record(rec.t, rec.u + rng.normal(0, sigma, rec.u.shape), rec.y, rec.period)


def test_input_noise_band_covers_the_model_based_htf(clean_record, model_htf):
    # White noise on the measured input at SNR 12.5, none on the output: the noise part of
    # G_std (the input noise above the band, probed through the estimate) covers the
    # model-based G_k in [80 %, 99.5 %] over 10 seeds, as the output noise's band does;
    # the rest of the residual (the hopper's distortion) is the other part
    hits, n, shares = 0, 0, []
    for seed in range(10):
        htf, info, _ = identify(dataclasses.replace(CFG, seed=seed),
                                record=input_noisy(clean_record, seed))
        assert "white noise measured above the band" in info.separation
        for k in range(-2, 3):
            i = k + htf.n_harmonics // 2
            g, _, r = values(htf, model_htf, k)
            nu = np.abs(htf.omega - k * htf.omega_p) / (2 * np.pi)
            sel = (nu >= 0.3) & (nu <= 4.5) & htf.identified[i]
            hits += int(np.sum(np.abs(g - r) <= 2 * htf.G_std_noise[i, sel]))
            n += len(g)
        shares.append(np.median(htf.G_std_noise[htf.identified] / htf.G_std[htf.identified]))
    coverage = hits / n
    assert 0.80 <= coverage <= 0.995, coverage
    assert 0.1 < np.median(shares) < 1.0, shares


def test_two_records_beat_either_alone(clean_record, model_htf):
    a, b = noisy(clean_record, 100), noisy(clean_record, 101)
    kw = dict(alpha=1e-4, band_hz=CFG.band, floquet_multipliers=[0.16034901 + 0.83261486j])

    def error(htf):
        return np.median(np.concatenate([np.abs(g - r) for g, _, r in
                                         (values(htf, model_htf, k) for k in range(-2, 3))]))

    ha, _ = estimate_htf(a, 11, **kw)
    hb, _ = estimate_htf(b, 11, **kw)
    hab, info = estimate_htf([a, b], 11, **kw)
    assert info.n_records == 2 and info.n_windows == 2
    assert error(hab) < min(error(ha), error(hb))
    # independent noise: the standard deviation shrinks by sqrt(2) (to the
    # probes' Monte Carlo error, about 1 / (2 sqrt(32)) = 9 % per value)
    ratio = np.median(hab.G_std[hab.identified] / ha.G_std[ha.identified])
    assert 0.6 < ratio < 0.8, ratio


def test_records_of_different_lengths_combine(clean_record):
    # a shorter record reads the common grid by interpolation: noise-free,
    # the joint estimate predicts the long record as well as the long one alone
    r = clean_record
    short = r.window(0.0, 0.6 * r.t[-1])
    kw = dict(alpha=1e-6, band_hz=CFG.band, floquet_multipliers=[0.16034901 + 0.83261486j],
              smoothness="uniform", peak_prior=False)
    alone, _ = estimate_htf(r, 11, **kw)
    joint, info = estimate_htf([r, short], 11, **kw)
    assert info.n_records == 2 and info.df_hz == pytest.approx(alone.omega[1] / (2 * np.pi))
    ea = np.linalg.norm(alone.predict(r.u, fs=r.fs) - r.y) / np.linalg.norm(r.y)
    ej = np.linalg.norm(joint.predict(r.u, fs=r.fs) - r.y) / np.linalg.norm(r.y)
    assert ej < 1.5 * ea + 1e-3, (ea, ej)


def test_records_of_other_period_or_rate_are_refused(clean_record):
    r = clean_record
    other_T = Record(r.t, r.u, r.y, 0.34)
    with pytest.raises(RecordError, match="period 0.34 s, record 0 has 0.33 s"):
        estimate_htf([r, other_T], 11, alpha=1e-6, band_hz=15.0)
    other_fs = Record(r.t[::2], r.u[::2], r.y[::2], r.period)
    with pytest.raises(RecordError, match="sampled at 500 Hz, record 0 at 1000 Hz"):
        estimate_htf([r, other_fs], 11, alpha=1e-6, band_hz=15.0)


def test_auto_alpha_moves_with_the_noise(clean_record):
    # 10^4 times the noise power: GCV smooths harder (on this short n_h = 11
    # record the quiet case's residual is mostly truncation error, so alpha moves
    # 3x; on the 423 s n_h = 21 record it moves 100x, 1e-5 to 1e-3), and the noise
    # level estimated from the residual is the true one to 20 %
    mu = [0.16034901 + 0.83261486j]
    quiet_rec, loud_rec = noisy(clean_record, 7), noisy(clean_record, 7)
    rng = np.random.default_rng(8)
    sigma = np.sqrt(np.mean(clean_record.y ** 2) / SNR)
    quiet_rec = Record(clean_record.t, clean_record.u, clean_record.y
                       + 0.1 * sigma * rng.normal(size=clean_record.y.shape), clean_record.period)
    _, quiet = estimate_htf(quiet_rec, 11, band_hz=CFG.band, floquet_multipliers=mu)
    _, loud = estimate_htf(Record(clean_record.t, clean_record.u, clean_record.y + 10 * (
        loud_rec.y - clean_record.y), clean_record.period), 11, band_hz=CFG.band,
        floquet_multipliers=mu)
    assert loud.alpha > quiet.alpha, (quiet.alpha, loud.alpha)
    # white noise of std 10 sigma has DFT bins of rms 10 sigma sqrt(L)
    L = round(loud.window_s * clean_record.fs)
    assert loud.noise_rms_per_bin == pytest.approx(10 * sigma * np.sqrt(L), rel=0.2)


def test_prediction_std_matches_monte_carlo_of_the_htf():
    # yhat_std from G_std against the spread of predictions by HTFs drawn
    # with complex Gaussian errors of that std, smooth over 20 grid points as
    # a regularised estimate's are: by Parseval the time-mean variance agrees
    # in expectation (200 draws: ~10 %).
    rng = np.random.default_rng(3)
    T, n_h = 0.33, 3
    omega = 2 * np.pi * np.arange(0, 400) * 0.05
    G = (rng.normal(size=(n_h, 400)) + 1j * rng.normal(size=(n_h, 400))) * 1e-3
    S = np.abs(rng.normal(size=(n_h, 400))) * 2e-4
    htf = HTF(np.arange(-1, 2), omega, G, T, np.ones((n_h, 400), bool), G_std=S)
    fs = 100.0
    u = np.sin(2 * np.pi * 1.3 * np.arange(2000) / fs) + 0.3 * rng.normal(size=2000)
    yhat, std = htf.predict(u, fs=fs, return_std=True)
    draws = []
    box = np.ones(20) / np.sqrt(20)

    def smooth_noise():
        z = rng.normal(size=(n_h, 419)) + 1j * rng.normal(size=(n_h, 419))
        return np.array([np.convolve(r, box, mode="valid") for r in z]) / np.sqrt(2)

    for _ in range(200):
        E = S * smooth_noise()
        draws.append(HTF(htf.harmonics, omega, G + E, T, htf.identified).predict(u, fs=fs) - yhat)
    mc = np.mean(np.var(draws, axis=0))
    assert np.mean(std ** 2) == pytest.approx(mc, rel=0.15)


def test_g_std_round_trips_through_the_file(tmp_path, clean_record):
    htf, _ = estimate_htf(clean_record, 5, alpha=1e-6, band_hz=8.0)
    assert np.all(htf.G_std[~htf.identified] == 0) and np.any(htf.G_std > 0)
    back = HTF.load(htf.save(tmp_path / "h.npz"))
    np.testing.assert_array_equal(back.G_std, htf.G_std)


def test_identified_htf_matches_the_model_based_one(clean_record, model_htf):
    from validation.compare import compare_htfs

    htf, _, _ = identify(CFG, record=clean_record)
    cmp_ = compare_htfs(htf, model_htf, band_hz=4.5)
    err = {r.k: r.median_relative_error for r in cmp_.per_harmonic}
    # measured on this 110 s record: median relative error 0.14 % (k = 0),
    # 0.42 % (|k| = 1), 1.0 % (|k| = 2); the bounds are twice that
    assert err[0] < 0.003
    assert max(err[k] for k in (-1, 1)) < 0.009
    assert max(err[k] for k in (-2, 2)) < 0.02
    # the conjugate symmetry of a real system: G_-k(-w) = conj G_k(w)
    assert err[-2] == pytest.approx(err[2], rel=1e-6)
    assert cmp_.harmonic(2).median_relative_error == err[2]


def test_complex_floquet_multiplier_from_data(clean_record, vhop_lc):
    from estimation.multiplier import estimate_floquet_multiplier
    from vhop_casadi.stability import stability

    true = stability(vhop_lc).multipliers[0]  # 0.1603 + 0.8326j, a complex pair
    mu = estimate_floquet_multiplier(clean_record, 11, band_hz=CFG.band)
    assert abs(mu.imag) > 0.5  # the complex branch, not a real multiplier
    true = true if true.imag * mu.imag > 0 else np.conj(true)
    # measured |mu - true| = 0.021 on this 110 s record (the peak width is
    # resolved to about 1 / 110 s); twice that
    assert abs(mu - true) < 0.042, mu


@pytest.mark.parametrize("seed", [3, 4])
def test_multiplier_from_the_peaks_of_a_noisy_multisine(vhop_lc, seed):
    # Issue 16: on steady windows the pole every G_k shares is fitted to the peaks of a
    # pilot estimate. At output SNR 12.5 on the 440 s multisine it lands within 0.001 of
    # the monodromy's multiplier (measured 0.0007 and 0.0005), where the free-response
    # residual gives 0.015 on the same records; 0.005 allows for the seed
    from estimation.multiplier import multiplier_from_peaks
    from vhop_casadi.stability import stability

    cfg = IdentConfig(excitation="multisine")
    rec = identification_record(cfg)
    sigma = np.sqrt(np.mean(rec.y ** 2) / SNR)
    y = rec.y + np.random.default_rng(seed).normal(0, sigma, rec.y.shape)
    mu = multiplier_from_peaks([Record(rec.t, rec.u, y, rec.period, rec.metadata, rec.steady)], 11,
                               band_hz=cfg.band)
    true = stability(vhop_lc).multipliers[0]
    true = true if true.imag * mu.imag > 0 else np.conj(true)
    assert abs(mu - true) < 0.005, mu


def test_peaks_too_sparse_for_their_width_are_not_believed():
    # 60 s: a line every 0.17 Hz against the peak's 0.08 Hz half-width; the estimator
    # then falls back to the free-response residual
    from estimation.multiplier import multiplier_from_peaks

    cfg = IdentConfig(excitation="multisine", duration_s_total=60.0)
    assert multiplier_from_peaks([identification_record(cfg)], 11, band_hz=cfg.band) is None


def test_pole_from_peaks_recovers_an_analytic_pole():
    # G_k = sum over m of a residue per (k, m) on the poles lambda + j m wp and their mirror
    # images, plus a straight background, with 1 % noise: lambda comes back to 0.2 %
    from estimation.multiplier import pole_from_peaks

    T, rng = 0.33, np.random.default_rng(0)
    wp = 2 * np.pi / T
    lam = -0.5 + 2j * np.pi * 0.6658
    omega = 2 * np.pi * np.arange(0, 2500) * 0.0024
    harmonics = np.arange(-3, 4)
    G = np.zeros((len(harmonics), len(omega)), complex)
    for i, k in enumerate(harmonics):
        for m in range(-4, 5):
            for pole in (lam + 1j * m * wp, np.conj(lam) + 1j * m * wp):
                r = rng.normal() + 1j * rng.normal()
                G[i] += r / (1j * omega - pole)
        G[i] += rng.normal() + 1e-3 * omega
    scale = np.median(np.abs(G))
    G += 0.01 * scale * (rng.standard_normal(G.shape) + 1j * rng.standard_normal(G.shape))
    identified = np.abs(omega[None, :] - harmonics[:, None] * wp) <= 2 * np.pi * 5.1
    found = pole_from_peaks(omega, G, identified, harmonics, T)
    assert abs(found - lam) < 2e-3 * abs(lam), found


def test_factored_residue_band_covers_harmonic_balance():
    # the residue path (the multiplier from the record, its residues factored c_m b_(k-m))
    # over 10 seeds at output SNR 12.5 on the scalar LTP system, whose HTF harmonic
    # balance gives: the 2-sigma band covers 80-99.5 % of G_k, |k| <= 2, input 0.3-4.5 Hz
    # (measured 93.9 %). G_std leaves out the error of the held factor b, fitted to the
    # free residues; here that leaves the band within range.
    import ltp_reference as L
    from estimation import chirp_train

    c = chirp_train(period=L.T, f1_hz=5.0, n_copies=7)
    y = L.simulate(c.t, c.u)
    nu = 2 * np.pi * np.linspace(0.3, 4.5, 300)
    hits = n = 0
    for seed in range(10):
        rng = np.random.default_rng(seed)
        rec = Record(c.t, c.u, y + rng.normal(0, np.sqrt(np.mean(y ** 2) / SNR), len(y)), L.T)
        htf, info = estimate_htf(rec, 5, band_hz=5.0, floquet_multipliers="auto", shrink=False)
        assert 0 < info.n_residue_unknowns < info.n_residues
        for k in range(-2, 3):
            for sign in (1, -1):
                w = sign * nu + k * L.WP
                w = w[w >= 0]
                err = np.abs(htf.evaluate(k, w) - L.htf_harmonic_balance(k, w))
                hits += int(np.sum(err <= 2 * htf.evaluate_std(k, w)))
                n += len(w)
    assert 0.80 <= hits / n <= 0.995, hits / n


def test_g_std_is_the_exact_diagonal_of_the_covariance_on_a_small_problem():
    # the estimate is theta = K^-1 A^H Y; with the noise variances s2 per bin the covariance
    # is K^-1 A^H S A K^-1. On a problem of 142 rows its diagonal is computed exactly, one
    # unit right-hand side per row, and G_std (32 random probes) must match it: a variance
    # from 32 complex probes has a relative spread of 1/sqrt(32) = 0.18 per value, and the
    # median over the 243 values of 8 seeds fell in 0.979-1.015 (5-95 % of the values in
    # 0.85-1.17). A G_std 1.5 times too small (median 0.67) fails, where a coverage band of
    # 80-99.5 % would pass it.
    import ltp_reference as L
    from estimation import Record, chirp_train
    from estimation.problem import HTFProblem
    from estimation.uncertainty import grid_variance, uncertainty

    c = chirp_train(period=L.T, f1_hz=3.0, duration_s=5.0, n_copies=4, fs=100.0)
    y = L.simulate(c.t, c.u) + np.random.default_rng(3).normal(0, 0.01, len(c.t))
    prob = HTFProblem([Record(c.t, c.u, y, L.T)], 3, 4.0)
    alpha = 1e-5
    theta, cr = prob.solve(alpha)
    unc = uncertainty(prob, alpha, theta, cr, n_probes=32, seed=0)
    th, ch = prob.solve(alpha, prob.rhs(np.eye(prob.n_rows, dtype=complex)))
    exact = np.sqrt(grid_variance(prob, np.abs(prob.values(th, ch)) ** 2 @ unc.total_variance))
    ok = prob.active & (exact > 0)
    ratio = unc.G_std[ok] / exact[ok]
    assert prob.n_rows == 142 and ok.sum() > 200
    assert 0.93 < np.median(ratio) < 1.07
    assert np.percentile(ratio, 5) > 0.75 and np.percentile(ratio, 95) < 1.3
