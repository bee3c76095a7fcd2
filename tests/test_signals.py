import numpy as np
import pytest

from estimation.signals import chirp, chirp_train, sinusoid, step

T = 0.33


def test_chirp_is_the_papers_signal():
    # f1 = 5 Hz, D = 20 s gives the paper's 0.1 sin(0.25 pi t^2) (eq. 18)
    t = np.linspace(0, 19.99, 2000)
    np.testing.assert_allclose(chirp(t, 5.0, 20.0), 0.1 * np.sin(0.25 * np.pi * t ** 2), atol=1e-15)
    assert chirp(np.array([-0.1, 20.0]), 5.0, 20.0).tolist() == [0.0, 0.0]


def test_jump_free_layout_phases_and_length():
    c = chirp_train(period=T)
    np.testing.assert_allclose(c.phases, np.arange(21) / 21, atol=1e-12)
    # the shortest pause is 0.44 T
    pause = c.starts_s[1] - c.starts_s[0] - 20.0
    assert pause / T == pytest.approx(0.4416, abs=1e-3)
    # 21 slots of D + pause are a whole number of periods
    n_per = c.duration_s / T
    assert abs(n_per - round(n_per)) < 1e-6
    # no jumps: the largest step is the chirp's slope times dt (2 pi f1 A / fs)
    assert np.max(np.abs(np.diff(c.u))) < 2 * np.pi * 5 * 0.1 / 1000 * 1.01


def test_paper_layout_is_eq_19():
    c = chirp_train(period=T, layout="paper")
    assert c.duration_s == pytest.approx(420.0)
    i = np.arange(21)
    np.testing.assert_allclose(c.starts_s, 20.0 * i)
    np.testing.assert_allclose(c.origins_s, 20.0 * i - i * T / 21)
    # inside slot 2 the local time is t - (D - T/21)
    t = c.t[25000]
    assert c.u[25000] == pytest.approx(0.1 * np.sin(0.25 * np.pi * (t - (20 - T / 21)) ** 2), abs=1e-12)
    assert np.max(np.abs(np.diff(c.u))) > 0.01  # the jumps at slot edges


def test_options_taper_sign_gap():
    c = chirp_train(period=T, taper_s=0.5, alternate_sign=True, gap_s=5.0)
    assert np.all(np.diff(c.starts_s) - 20.0 >= 5.0)
    np.testing.assert_allclose(c.phases, np.arange(21) / 21, atol=1e-9)
    i1 = int(round(c.starts_s[1] * 1000))
    # copy 2 is copy 1 negated (same start phase modulo the grid)
    seg0 = c.u[:20000]
    seg1 = c.u[i1:i1 + 20000]
    assert np.corrcoef(seg0, seg1)[0, 1] < -0.99
    # taper: the copy starts and ends at zero with zero slope
    assert abs(c.u[1]) < 1e-6 and abs(c.u[19999]) < 1e-5


@pytest.mark.parametrize("kw, msg", [
    (dict(period=0.0), "period=0.0"), (dict(period=T, f1_hz=600.0), "Nyquist"),
    (dict(period=T, layout="zigzag"), "layout="), (dict(period=T, gap_s=-1.0), "gap_s=-1.0"),
    (dict(period=T, layout="paper", gap_s=1.0), "paper layout has no gaps"),
    (dict(period=T, n_copies=0), "n_copies=0"), (dict(period=T, taper_s=11.0), "taper_s="),
])
def test_bad_designs_are_refused(kw, msg):
    with pytest.raises(ValueError, match=msg):
        chirp_train(**kw)


def test_sinusoid_and_step():
    t = np.arange(10) / 10
    np.testing.assert_allclose(sinusoid(t, 1.0, 0.1), 0.1 * np.sin(2 * np.pi * t))
    assert step(t, 0.45, 0.01).tolist() == [0.0] * 5 + [0.01] * 5
    with pytest.raises(ValueError, match="f_hz=0"):
        sinusoid(t, 0)


def test_multisine_puts_each_output_line_on_one_input_line():
    # Checked on the DFT grid of one steady block, independently of the design
    # code: find the excited input lines from the signal, then every output line
    # q + k K (of +q and of -q, |k| <= 40) must be reached once.
    from estimation import multisine

    ms = multisine(period=0.33, duration_s=440.0, f_max_hz=4.5, seed=1)
    a, b = ms.steady_windows_s[0]
    fs = ms.settings["fs"]
    block = ms.u[int(round(a * fs)):int(round(b * fs))]
    U = np.abs(np.fft.rfft(block))
    q = np.flatnonzero(U > 1e-6 * U.max())
    K = ms.periods_per_block
    assert np.array_equal(q, ms.lines) and np.all(q % 2 == 1)
    k = np.arange(-40, 41)
    out = np.concatenate([(q[:, None] + k[None, :] * K).ravel(), (-q[:, None] + k[None, :] * K).ravel()])
    assert len(np.unique(out)) == len(out)
    # K / 4 odd lines fit a block (one per residue pair), all below 4.5 Hz; one in 8 is a
    # detection line, unexcited
    assert len(q) + len(ms.detection_lines) == K // 4 and ms.f_hz.max() <= 4.5
    assert len(ms.detection_lines) == K // 4 // 8 and not np.any(np.isin(ms.detection_lines, q))
    assert np.all(U[ms.detection_lines] < 1e-9 * U.max())
    # the lead-in repeats the block's end: the record is periodic from t = 0 on
    n_lead = int(round(a * fs))
    np.testing.assert_array_equal(ms.u[:n_lead], block[-n_lead:])
    assert len(ms.u) / fs <= 440.0
    assert np.sqrt(np.mean(block ** 2)) == pytest.approx(0.1 / np.sqrt(2), rel=1e-9)
    assert np.max(np.abs(ms.u)) <= 0.2


def test_wide_multisine_is_even_below_dense_hz_and_log_spaced_above():
    from estimation import multisine

    ms = multisine(period=0.33, duration_s=440.0, f_max_hz=80.0, dense_hz=5.0, dense_fraction=0.5)
    K = ms.periods_per_block
    every = np.sort(np.concatenate([ms.lines, ms.detection_lines]))
    f = every / ms.block_s
    # the budget is the same K / 4 lines, half of them below 5 Hz
    assert len(every) == K // 4 and f.max() <= 80.0 and f.max() > 75.0
    assert abs(np.sum(f <= 5.0) - K // 8) <= 1
    # above: a constant ratio from line to line, (80 / 5)^(1 / (K / 8)), to within the
    # line grid's rounding (one bin, 1 / 420 Hz) and the odd-line, distinct-residue choice
    hi = f[f > 5.0]
    ratio = (80.0 / 5.0) ** (1.0 / (K // 8))
    assert np.median(hi[1:] / hi[:-1]) == pytest.approx(ratio, rel=2e-3)
    # still one input line per output line for |k| <= 40
    k = np.arange(-40, 41)
    out = np.concatenate([(every[:, None] + k * K).ravel(), (-every[:, None] + k * K).ravel()])
    assert len(np.unique(out)) == len(out)


@pytest.mark.parametrize("kw, msg", [(dict(duration_s=10.0), "at least 4 are needed"),
                                     (dict(dense_hz=6.0), "dense_hz=6.0 must be None or in"),
                                     (dict(fs=1001.0), "must be whole"),
                                     (dict(rms=-1.0), "rms=-1.0")])
def test_multisine_bad_arguments(kw, msg):
    from estimation import multisine

    with pytest.raises(ValueError, match=msg):
        multisine(period=0.33, **kw)


def test_multisine_lead_in_longer_than_a_block_is_periodic():
    from estimation import multisine

    ms = multisine(period=0.33, duration_s=100.0, realisations=2, periods=2)
    fs = ms.settings["fs"]
    n_b = int(round(ms.block_s * fs))
    assert ms.lead_in_s > ms.block_s and len(ms.u) / fs <= 100.0
    for m in range(2):
        a = int(round(ms.steady_windows_s[2 * m][0] * fs))
        lead = int(round(ms.lead_in_s * fs))
        # the record is periodic with the block from each realisation's start on
        seg = ms.u[a - lead:a + 2 * n_b]
        np.testing.assert_array_equal(seg[:-n_b], seg[n_b:])
