"""Noise, distortion and truncation apart, and the harmonics from the data, on the synthetic
LTP system of ``ltp_reference`` (known HTF by harmonic balance)."""
import numpy as np
import pytest

import ltp_reference as L
from estimation import Record, estimate_htf, multisine
from estimation.harmonics import line_significance

FS = 1000.0


def _record(ms, y, noise_std=0.0, seed=0, cubic=0.0):
    y = y + cubic * y ** 3
    if noise_std:
        y = y + np.random.default_rng(seed).normal(0.0, noise_std, y.shape)
    return Record(ms.t, ms.u, y, L.T, {"steady_windows_s": ms.steady_windows_s,
                                       "steady_realisations": ms.steady_realisations})


@pytest.fixture(scope="module")
def design():
    """An M = 2, P = 2 odd multisine 0-3 Hz and the system's exact response to it."""
    ms = multisine(period=L.T, duration_s=120.0, f_max_hz=3.0, rms=1.0, fs=FS, lead_in_s=5.0,
                   realisations=2, periods=2)
    return ms, L.simulate(ms.t, ms.u)


def test_design_repeats_each_realisation(design):
    ms, _ = design
    assert ms.realisations == 2 and ms.periods == 2 and len(ms.steady_windows_s) == 4
    assert ms.steady_realisations == [0, 0, 1, 1] and ms.t[-1] < 120.0
    blocks = [ms.u[int(round(a * FS)):int(round(b * FS))] for a, b in ms.steady_windows_s]
    np.testing.assert_array_equal(blocks[0], blocks[1])
    assert np.max(np.abs(blocks[0] - blocks[2])) > 0.1  # other phases


def test_noise_level_from_block_differences(design):
    # White noise of std s gives E|Y|^2 = L s^2 per bin: a line amplitude 2 s / sqrt(L).
    ms, y = design
    s = 2e-3
    htf, info = estimate_htf(_record(ms, y, s, seed=1), 9, floquet_multipliers=None)
    lines = htf.lines
    L_block = ms.block_s * FS
    expected = 2 * s / np.sqrt(L_block)
    band = lines.f_hz < 3.0
    # ~100 lines per 0.25 Hz band x 2 realisations, P - 1 = 1 dof each: ~7 % scatter per band
    assert np.median(lines.noise[band]) == pytest.approx(expected, rel=0.1)
    assert "block-to-block" in info.separation
    # no distortion added: the nonlinear part is small against the noise part
    k0 = htf.n_harmonics // 2
    sel = htf.identified[k0]
    assert np.median(htf.G_std_nonlinear[k0, sel]) < 0.5 * np.median(htf.G_std_noise[k0, sel])
    np.testing.assert_allclose(htf.G_std ** 2, htf.G_std_noise ** 2 + htf.G_std_nonlinear ** 2,
                               rtol=1e-9, atol=1e-30)


def test_distortion_exceeds_noise_where_added(design):
    # A cubic output distortion (odd order: it lands on the detection lines) and little noise
    ms, y = design
    htf, info = estimate_htf(_record(ms, y, 1e-6, seed=2, cubic=20.0), 9, floquet_multipliers=None)
    k0 = htf.n_harmonics // 2
    sel = htf.identified[k0]
    more = np.mean(htf.G_std_nonlinear[k0, sel] > htf.G_std_noise[k0, sel])
    assert more > 0.8
    assert info.limit.startswith("limited by odd distortion")


def test_one_block_per_realisation_says_what_it_cannot_separate():
    ms = multisine(period=L.T, duration_s=60.0, f_max_hz=3.0, rms=1.0, fs=FS, lead_in_s=5.0)
    y = L.simulate(ms.t, ms.u)
    htf, info = estimate_htf(_record(ms, y, 1e-3), 9, floquet_multipliers=None)
    assert htf.G_std_noise is None and htf.G_std_nonlinear is None
    assert "not apart" in info.separation and "noise and odd distortion" in info.limit


def test_coverage_of_the_known_htf_over_seeds(design):
    # 2-sigma bands of |k| <= 1 against the harmonic-balance HTF, 10 noise seeds
    ms, y = design
    s = 2e-3
    inside, total = 0, 0
    for seed in range(10):
        htf, _ = estimate_htf(_record(ms, y, s, seed=seed), 5, floquet_multipliers=None,
                              n_probes=16)
        for k in (-1, 0, 1):
            i = k + htf.n_harmonics // 2
            sel = htf.identified[i] & (np.abs(htf.f_hz - k / L.T) < 2.5)
            w = htf.omega[sel][::25]
            g = L.htf_harmonic_balance(k, w, n_trunc=12)
            err = np.abs(htf.evaluate(k, w) - g)
            inside += int(np.sum(err < 2 * htf.evaluate_std(k, w)))
            total += len(w)
    # a complex Gaussian error lies within 2 sigma (|e| < 2 sqrt(E|e|^2)) with probability
    # 1 - e^-4 = 98 %; the penalty's bias lowers it, so accept 80-99.5 %
    assert 0.80 <= inside / total <= 0.995


def test_harmonics_from_the_data(design):
    # The known HTF says how far each harmonic's lines stand above noise of std s:
    # |G_k|^2 |U|^2 against L s^2. auto keeps the harmonics well above and drops those
    # well below.
    ms, y = design
    a, b = ms.steady_windows_s[0]
    U = np.fft.rfft(ms.u[int(a * FS):int(b * FS)])
    q = ms.lines
    L_block = len(ms.u[int(a * FS):int(b * FS)])
    w = 2 * np.pi * q / ms.block_s
    s = 1e-4
    snr = [np.mean(np.abs(L.htf_harmonic_balance(k, w + k * L.WP, n_trunc=16) * U[q]) ** 2)
           / (L_block * s ** 2) for k in range(8)]
    clear = max(k for k in range(8) if snr[k] > 3.0)  # >> the 4-sigma threshold (~0.3)
    below = min(k for k in range(8) if snr[k] < 0.01)
    rec = _record(ms, y, s, seed=4)
    N, ratios = line_significance([rec], 41, 3.1)
    assert clear <= N < below
    htf, info = estimate_htf(rec, "auto", floquet_multipliers=None, n_harmonics_max=41)
    assert htf.n_harmonics == 2 * N + 1 and info.n_harmonics_auto["method"] == "lines"
    # without noise the floor is what the 5 s lead-in leaves of the start-up transient
    # (e^-10): more harmonics stand above it than above the noise
    N0, _ = line_significance([_record(ms, y)], 21, 3.1)
    assert N0 > N


def test_n_harmonics_auto_refuses_bad_values(design):
    ms, y = design
    with pytest.raises(ValueError, match="n_harmonics='many'"):
        estimate_htf(_record(ms, y), "many")
    with pytest.raises(ValueError, match="n_harmonics_max=4"):
        estimate_htf(_record(ms, y), "auto", n_harmonics_max=4)
