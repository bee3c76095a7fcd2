import casadi as ca
import numpy as np
import pytest

import ltp_reference as L
from estimation.signals import sinusoid
from vhop_casadi import HybridModel, Mode
from vhop_casadi.limit_cycle import LimitCycle
from vhop_casadi.linearize import orbit_linearization
from vhop_casadi.stability import stability
from validation.theory_htf import TheoryHTF, theory_htf
from validation.vhop_data import vhop_response


def _ltp_orbit():
    """The scalar LTP test system as a one-mode hybrid model; its orbit is x = 0."""
    x = ca.SX.sym("x")
    uc = ca.SX.sym("uc")
    c = ca.SX.sym("c", 2)
    flow = -(L.A0 + L.A1 * c[0]) * x + (L.B0 + L.B1 * c[1]) * uc
    model = HybridModel(name="ltp", state_names=("x",),
                        modes=(Mode("ltp", ca.Function("f", [x, uc, c], [flow])),),
                        transitions=(), output=ca.Function("y", [x], [x]), period=L.T)
    return LimitCycle(model, np.zeros(1), ["ltp"], [], np.zeros((1, 1)), 0.0, np.zeros((0, 1)))


def test_matches_harmonic_balance_without_events():
    th = TheoryHTF(orbit_linearization(_ltp_orbit(), max_step=2.5e-5))
    nu = 2 * np.pi * np.array([-4.0, -0.3, 0.0, 0.7, 2.9, 5.0])
    H = th.harmonics(1j * nu, 7)
    for i, k in enumerate(range(-3, 4)):
        ref = L.htf_harmonic_balance(k, nu + k * L.WP)
        # 1e-6 relative; the midpoint (Magnus) steps and the
        # linear-in-time Filon rule err by ~(h wp)^2 / 12 ~ 1e-7 at h = 25 us
        np.testing.assert_allclose(H[:, i], ref, rtol=1e-6, atol=1e-6 * np.abs(ref).max())


def _steady_state(th, f_hz, amplitude, t, n_h):
    """``a sin(2 pi f t)`` through the model HTF, evaluated exactly at +-f."""
    w = 2 * np.pi * f_hz
    wp = 2 * np.pi / th.lin.period
    k = np.arange(-(n_h // 2), n_h // 2 + 1)
    Hp, Hm = th.harmonics(np.array([1j * w, -1j * w]), n_h)
    e = (Hp[None] * np.exp(1j * (w + k * wp)[None] * t[:, None])
         - Hm[None] * np.exp(1j * (-w + k * wp)[None] * t[:, None]))
    return (amplitude / 2j * e.sum(1)).real


@pytest.fixture(scope="module")
def vhop_theory(vhop_lc):
    return TheoryHTF(orbit_linearization(vhop_lc))


@pytest.mark.parametrize("f_hz", [0.5, 1.0, 2.0, 7.0])
def test_predicts_small_sinusoid_of_nonlinear_vhop(vhop_theory, f_hz):
    fs = 1000.0
    t = np.arange(int(53 * fs)) / fs
    win = slice(20000, 53000)  # 33 s: whole periods of 0.33 s and of 1/f
    d = {}
    for a in (1e-3, 1e-2, 1e-1):
        y, _ = vhop_response(sinusoid(t, f_hz, a), fs=fs)
        d[a] = y[win] / a - _steady_state(vhop_theory, f_hz, 1.0, t[win], 41)
        if a == 1e-3:
            e_rms = 100 * np.sqrt(np.mean((d[a] * a) ** 2) / np.mean(y[win] ** 2))
            assert e_rms < 1.0  # issue 5
    # The part of the error that depends on amplitude is the quadratic
    # response, so it grows linearly: d(0.1) - d(0.01) = 10 (d(0.01) - d(0.001)).
    # (What does not depend on it, harmonics above |k| = 20, cancels.)
    ratio = np.linalg.norm(d[1e-1] - d[1e-2]) / np.linalg.norm(d[1e-2] - d[1e-3])
    assert ratio == pytest.approx(10.0, rel=0.1)


def test_poles_are_floquet_exponents(vhop_lc, vhop_theory):
    # one exponent of the slow pair
    lam = stability(vhop_lc).floquet_exponents(vhop_lc.period)[0]
    # locate the pole of H_0 near lam by secant iterations on 1 / H_0(s)
    s0, s1 = lam + 0.3 + 0.2j, lam - 0.2 + 0.1j
    g0, g1 = (1 / vhop_theory.harmonics(np.array([s]), 1)[0, 0] for s in (s0, s1))
    for _ in range(30):
        s2 = s1 - g1 * (s1 - s0) / (g1 - g0)
        if abs(s2 - s1) < 1e-12:
            break
        s0, g0 = s1, g1
        try:
            s1, g1 = s2, 1 / vhop_theory.harmonics(np.array([s2]), 1)[0, 0]
        except np.linalg.LinAlgError:  # landed on the pole itself
            break
    assert s2 == pytest.approx(lam, abs=1e-8)


def test_theory_htf_grid_and_validation(vhop_lc):
    htf = theory_htf(vhop_lc, 3, band_hz=1.0, df_hz=0.05)
    f = htf.f_hz
    assert np.allclose(np.diff(f), 0.05)
    assert f[0] <= -(1.0 + 1 / 0.33) and f[-1] >= 1.0 + 1 / 0.33
    # identified exactly where |w - k wp| <= band
    for i, k in enumerate((-1, 0, 1)):
        np.testing.assert_array_equal(htf.identified[i], np.abs(f - k / 0.33) <= 1.0 + 1e-12)
    with pytest.raises(ValueError, match="odd integer"):
        theory_htf(vhop_lc, 4, band_hz=1.0, df_hz=0.05)
    with pytest.raises(ValueError, match="band_hz=0"):
        theory_htf(vhop_lc, 3, band_hz=0, df_hz=0.05)
    with pytest.raises(ValueError, match="df_hz=-1"):
        theory_htf(vhop_lc, 3, band_hz=1.0, df_hz=-1)


def test_closed_form_is_the_limit_of_the_grid_method(vhop_lc):
    from validation.theory_htf import AffineTheoryHTF

    af = AffineTheoryHTF(vhop_lc)
    coarse = TheoryHTF(orbit_linearization(vhop_lc, max_step=1e-4))
    fine = TheoryHTF(orbit_linearization(vhop_lc, max_step=2.5e-5))
    nu = 2 * np.pi * np.linspace(-5, 5, 40)  # nu = 0 excluded: see the next test
    for k in (0, 1, 3, 8):
        exact = af.values(1j * nu, k)
        e_coarse = np.abs(coarse.harmonics(1j * nu, 17, only=[k])[:, 0] - exact).max()
        e_fine = np.abs(fine.harmonics(1j * nu, 17, only=[k])[:, 0] - exact).max()
        peak = np.abs(exact).max()
        # the grid's Filon rule errs by ~(w h)^2 / 12: 4x smaller steps, ~16x smaller error
        assert e_fine < 1e-5 * peak, (k, e_fine / peak)
        assert e_fine < e_coarse / 8, (k, e_coarse / peak, e_fine / peak)


def test_theory_htf_methods_agree_and_nu_zero_is_filled(vhop_lc):
    a = theory_htf(vhop_lc, 5, band_hz=2.0, df_hz=0.05)
    b = theory_htf(vhop_lc, 5, band_hz=2.0, df_hz=0.05, method="grid")
    assert a.metadata["method"] == "closed-form" and b.metadata["method"] == "grid"
    np.testing.assert_array_equal(a.identified, b.identified)
    for i in range(5):
        assert np.abs(a.G[i] - b.G[i]).max() < 2e-5 * np.abs(b.G[i]).max()
    # nu = 0 (k = 0, w = 0) goes to the grid method and is filled, not NaN
    assert np.all(np.isfinite(a.G))
    with pytest.raises(ValueError, match="method='simplex' must be one of"):
        theory_htf(vhop_lc, 5, band_hz=2.0, df_hz=0.05, method="simplex")
