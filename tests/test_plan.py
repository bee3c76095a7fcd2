"""A plan before the experiment and a design shaped to the noise (SPEC 13), on the synthetic
LTP system of ``ltp_reference``: its HTF is known (harmonic balance), and so is the noise
spectrum (white, or AR(1) with a corner near 0.8 Hz)."""
import numpy as np
import pytest
import scipy.signal

import ltp_reference as L
from estimation import Record, estimate_htf
from estimation.excitation import design_input, make_excitation, match_design
from estimation.options import EstimatorOptions
from estimation.plan import coloured_noise, noise_shape, noise_spectrum, plan

FS = 1000.0
SIGMA = 2e-3  # noise rms; the response's is about 0.05 at the designs' 0.07 rms
RHO = np.exp(-2 * np.pi * 0.8 / FS)  # AR(1): corner near 0.8 Hz
DURATION = 120.0


def noise(kind, n, seed):
    e = np.random.default_rng(seed).standard_normal(n)
    if kind == "ar1":
        e = scipy.signal.lfilter([1.0], [1.0, -RHO], e)
    return e / np.std(e) * SIGMA


def quiet(kind, seed=11):
    n = int(60 * FS)
    return Record(np.arange(n) / FS, np.zeros(n), noise(kind, n, seed), L.T)


def experiment(design, kind, seed):
    u = design_input(design)
    y = L.simulate(np.arange(len(u)) / FS, u) + noise(kind, len(u), seed)
    return match_design(Record.from_arrays(u, y, fs=FS, period=L.T), design)


@pytest.fixture(scope="module")
def flat():
    return make_excitation("multisine", period=L.T, fs=FS, duration_s=DURATION, f_max_hz=3.0).design


@pytest.fixture(scope="module")
def pilot(flat):
    """A first estimate of the system (noise-free, the flat design)."""
    u = design_input(flat)
    y = L.simulate(np.arange(len(u)) / FS, u)
    rec = match_design(Record.from_arrays(u, y, fs=FS, period=L.T), flat)
    return estimate_htf(rec, 15, floquet_multipliers=None)[0]


def median_g0_std(htf):
    k0 = htf.n_harmonics // 2
    sel = htf.identified[k0] & (htf.f_hz >= 0.3) & (htf.f_hz <= 2.5)
    return float(np.median(htf.G_std[k0, sel]))


def test_the_planned_noise_has_the_quiet_spectrum():
    # AR(1): S(f) = 2 s^2 (1 - rho^2) / (fs |1 - rho e^{-j 2 pi f / fs}|^2), one-sided
    y = coloured_noise(*noise_spectrum(noise("ar1", int(120 * FS), 3), FS), int(400 * FS), FS, 4)
    f, S = scipy.signal.welch(y, fs=FS, nperseg=int(20 * FS))
    exact = 2 * SIGMA ** 2 * (1 - RHO ** 2) / (FS * np.abs(1 - RHO * np.exp(-2j * np.pi * f / FS)) ** 2)
    band = (f > 0.1) & (f < 20)
    # 40 segments: each Welch value scatters ~16 %; the median ratio much less
    assert np.median(S[band] / exact[band]) == pytest.approx(1.0, abs=0.05)
    assert np.std(y) == pytest.approx(SIGMA, rel=0.05)


@pytest.mark.parametrize("kind", ["white", "ar1"])
def test_the_plan_gives_the_estimates_g_std(flat, pilot, kind):
    # n_h and alpha fixed: what is tested is G_std's equations, not the choices of n_h and
    # alpha from the data (on this smooth system GCV's alpha moves G_std 3-fold between
    # noise draws); the estimate's median over three draws (each scatters by 20 %)
    opts = EstimatorOptions(alpha=1.0, floquet_multipliers="auto")
    planned, info = plan(flat, quiet(kind), pilot, n_harmonics=9, options=opts)
    got = np.median([median_g0_std(estimate_htf(experiment(flat, kind, seed=s), 9, opts)[0])
                     for s in (21, 22, 23)])
    assert 1 / 1.5 < median_g0_std(planned) / got < 1.5
    assert info["draws"] == 3 and set(info["e_rms_percent"]) >= {0.2, 1.0, 4.0}


def relative_g0_std(htf, pilot, bands):
    """The planned G_std of G_0 over the pilot's |G_0|, rms in each (lo, hi) band (Hz)."""
    k0 = htf.n_harmonics // 2
    out = []
    for lo, hi in bands:
        sel = htf.identified[k0] & (htf.f_hz >= lo) & (htf.f_hz < hi)
        r = htf.G_std[k0, sel] / np.abs(pilot.evaluate(0, htf.omega[sel]))
        out.append(float(np.sqrt(np.mean(r ** 2))))
    return np.array(out)


def test_a_design_shaped_to_the_noise_evens_out_the_planned_error(flat, pilot):
    # the shape aims at the same G_std / |G_0| over the band; the flat design's rises
    # where the noise is high against |G_0| (AR(1) noise on this low-pass system: at the
    # top, 1.8-fold over 0.2-2.6 Hz). The lines share their outputs with other harmonics,
    # so the planned spread falls to 1.4-fold, not to 1 (on the VHOP, whose noise and |G_0|
    # do not cancel, the worst E_rms over 0.2-2 Hz falls to 0.3-0.5 of the flat design's)
    def make(shape):
        return make_excitation("multisine", period=L.T, fs=FS, duration_s=DURATION, f_max_hz=3.0,
                               shape=shape).design

    shaped = make(noise_shape(quiet("ar1"), 3.0, pilot))
    assert np.std(design_input(shaped)) == pytest.approx(np.std(design_input(flat)), rel=0.02)
    opts = EstimatorOptions(alpha=1e-4, floquet_multipliers=None)  # the lines' own G_std
    bands = [(a, a + 0.3) for a in np.arange(0.2, 2.5, 0.3)]
    levels = {}
    for name, design in (("flat", flat), ("shaped", shaped)):
        planned, _ = plan(design, quiet("ar1"), pilot, n_harmonics=9, options=opts)
        levels[name] = relative_g0_std(planned, pilot, bands)
    flat_spread = levels["flat"].max() / levels["flat"].min()
    shaped_spread = levels["shaped"].max() / levels["shaped"].min()
    assert flat_spread > 1.5 and shaped_spread < 0.85 * flat_spread


def test_a_shaped_design_regenerates_its_input(pilot):
    shape = noise_shape(quiet("ar1"), 3.0, pilot)
    ex = make_excitation("multisine", period=L.T, fs=FS, duration_s=60.0, f_max_hz=3.0, shape=shape)
    np.testing.assert_array_equal(design_input(ex.design), ex.u)
    # the line amplitudes follow the shape
    a, b = (int(round(x * FS)) for x in ex.design["steady_windows_s"][0])
    X = np.abs(np.fft.rfft(ex.u[a:b]))
    lines = np.asarray(ex.design["lines"])
    g = np.interp(lines / ex.design["block_s"], *shape)
    np.testing.assert_allclose(X[lines] / X[lines].max(), g / g.max(), rtol=1e-9)


def test_the_commands_plan_and_shape(tmp_path, capsys):
    from estimation import HTF
    from vhop_cli import main as vhop

    q = quiet("ar1")
    np.savetxt(tmp_path / "quiet.csv", np.c_[q.t, q.y], delimiter=",", header="t,y", comments="",
               fmt="%.17g")
    common = ["excite", "--excitation", "multisine", "--period", str(L.T), "--fs", "1000",
              "--duration-s", "40", "--f-max-hz", "3"]
    assert vhop(common + ["--out", str(tmp_path / "u.csv")]) == 0
    assert vhop(common + ["--noise", str(tmp_path / "quiet.csv"), "--out", str(tmp_path / "s.csv")]) == 0
    import json
    shaped = json.loads((tmp_path / "s.json").read_text())
    assert shaped["settings"]["shape"] is not None
    capsys.readouterr()
    assert vhop(["plan", "--design", str(tmp_path / "u.json"), "--noise", str(tmp_path / "quiet.csv"),
                 "--out", str(tmp_path / "p.npz"), "--json"]) == 0
    info = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert info["pilot"] is False and info["draws"] == 3
    planned = HTF.load(tmp_path / "p.npz")
    assert planned.G_std is not None and np.all(np.isfinite(planned.G_std[planned.identified]))
    capsys.readouterr()
    with pytest.raises(SystemExit):
        vhop(common + ["--htf", str(tmp_path / "p.npz"), "--out", str(tmp_path / "x.csv")])
    assert "--htf goes with --noise" in capsys.readouterr().err
