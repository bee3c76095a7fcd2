"""Feedback around an LTP system: the closed loop's simulation and multipliers, the harmonic
Nyquist criterion and the closed loop's HTF, against systems whose answer is known."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

import ltp_reference as hill
import reference_vhop as ref
from estimation.closed_loop import (DigitalGain, closed_loop_htf, critical_gains,
                                    unstable_exponents)
from estimation.htf import HTF
from vhop_casadi.feedback import ClosedLoop, OutputFeedback

P_GRID = 16  # grid points per wp: nu = 0 and wp/2 are on the grid


def htf_from(values, N, W_lines, period, omega_min_lines=None):
    """An HTF on the grid of step wp/P_GRID over ``[-W, W]`` lines of wp (``[0, W]`` when
    ``omega_min_lines == 0``), ``values(k, omega)`` giving ``G_k``."""
    wp = 2 * np.pi / period
    lo = -W_lines if omega_min_lines is None else omega_min_lines
    omega = wp / P_GRID * np.arange(lo * P_GRID, W_lines * P_GRID + 1)
    G = np.array([values(k, omega) for k in range(-N, N + 1)])
    return HTF(np.arange(-N, N + 1), omega, G, period, np.ones(G.shape, bool))


# the Hill equation of ltp_reference: xdot = -(a0 + a1 cos) x + (b0 + b1 sin) u. Under u = -K x
# its multiplier is exp(-(a0 + K b0) T): +1 at K = -a0/b0, exactly.
@pytest.fixture(scope="module")
def hill_htf():
    return htf_from(lambda k, w: hill.htf_harmonic_balance(k, w), 8, 12, hill.T)


def test_hill_equation_loses_stability_at_the_analytic_gain(hill_htf):
    (cg,) = critical_gains(hill_htf)  # K > 0 only adds damping: one crossing
    assert cg.multiplier == 1 and cg.nu_hz == 0
    assert cg.gain == pytest.approx(-hill.A0 / hill.B0, rel=1e-8)
    # the number of unstable exponents: the analytic multiplier is exp(-(a0 + K b0) T)
    assert [unstable_exponents(hill_htf, K) for K in (-3.0, -2.1, -1.9, 0.0, 5.0)] == [1, 1, 0, 0, 0]


def test_closed_loop_htf_is_the_harmonic_balance_of_the_closed_loop(hill_htf):
    K = 1.5
    cl = closed_loop_htf(hill_htf, K)
    # the closed loop is the same family: a(t) + K b(t) in place of a(t)
    a0, a1 = hill.A0 + K * hill.B0, hill.A1
    n_t = 40
    n = np.arange(-n_t, n_t + 1)
    for k in (0, 1, -2):
        w = cl.omega[np.abs(cl.omega) < 5 * hill.WP][::7]
        expect = np.empty(len(w), complex)
        for j, wj in enumerate(w):
            nu = wj - k * hill.WP
            M = np.diag(1j * (nu + n * hill.WP) + a0).astype(complex)
            M += np.diag(np.full(2 * n_t, a1 / 2), 1) + np.diag(np.full(2 * n_t, a1 / 2), -1)
            # the K b1 sin(wp t) term: sin = (e^{j} - e^{-j}) / 2j
            M += np.diag(np.full(2 * n_t, -K * hill.B1 / 2j), 1)
            M += np.diag(np.full(2 * n_t, K * hill.B1 / 2j), -1)
            b = np.zeros(2 * n_t + 1, complex)
            b[n_t], b[n_t + 1], b[n_t - 1] = hill.B0, hill.B1 / 2j, -hill.B1 / 2j
            expect[j] = np.linalg.solve(M, b)[n_t + k]
        np.testing.assert_allclose(cl.evaluate(k, w), expect, atol=1e-9 * np.max(np.abs(expect)))
    with pytest.raises(ValueError, match="1 unstable Floquet exponent"):
        closed_loop_htf(hill_htf, -3.0)


# a damped Mathieu equation x'' + c x' + (w0^2 + eps cos(wp t)) x = u: under u = -K x, a
# multiplier leaves through -1 (the parametric resonance) for K > 0 and through +1 for K < 0
C_M, W0SQ, EPS_M, T_M = 0.3, 4.0, 3.0, 1.0


def mathieu_htf(N=8, W_lines=12, n_t=30):
    wp = 2 * np.pi / T_M
    n = np.arange(-n_t, n_t + 1)

    def values(k, omega):
        out = np.empty(len(omega), complex)
        for j, w in enumerate(omega):
            s = 1j * (w - k * wp + n * wp)
            M = np.diag(s ** 2 + C_M * s + W0SQ) + np.diag(np.full(2 * n_t, EPS_M / 2), 1) \
                + np.diag(np.full(2 * n_t, EPS_M / 2), -1)
            e = np.zeros(2 * n_t + 1)
            e[n_t] = 1.0
            out[j] = np.linalg.solve(M, e)[n_t + k]
        return out

    return htf_from(values, N, W_lines, T_M)


def mathieu_monodromy(K):
    def f(t, z):
        return [z[1], -C_M * z[1] - (W0SQ + K + EPS_M * np.cos(2 * np.pi * t / T_M)) * z[0]]

    cols = [solve_ivp(f, (0, T_M), e, rtol=1e-12, atol=1e-14).y[:, -1] for e in np.eye(2)]
    return np.array(cols).T


def test_mathieu_critical_gains_match_its_floquet_multipliers():
    cgs = critical_gains(mathieu_htf())
    by = {c.multiplier.real: c.gain for c in cgs}
    # independent: the monodromy by integration, det(M -+ I) = 0 by Brent's method
    K_minus = brentq(lambda K: np.linalg.det(mathieu_monodromy(K) + np.eye(2)), 0.0, 5.5,
                     xtol=1e-12)
    K_plus = brentq(lambda K: np.linalg.det(mathieu_monodromy(K) - np.eye(2)), -20.0, 0.0,
                    xtol=1e-12)
    assert sorted(by) == [-1.0, 1.0]
    assert by[-1.0] == pytest.approx(K_minus, rel=1e-7)
    assert by[1.0] == pytest.approx(K_plus, rel=1e-7)


def test_gain_interval_is_the_spread_of_noisy_htfs(hill_htf):
    # the HTF on w >= 0 (its mirror by symmetry, as an estimate has it) with a G_std of 0.5 %
    # of |G_0(0)|: the first-order 2-sigma interval against 400 perturbed HTFs
    h = htf_from(lambda k, w: hill.htf_harmonic_balance(k, w), 8, 12, hill.T, omega_min_lines=0)
    sigma = 0.005 * abs(h.evaluate(0, np.array([0.0]))[0])
    h.G_std = np.full(h.G.shape, sigma)
    (cg,) = critical_gains(h)
    rng = np.random.default_rng(3)
    gains = []
    for _ in range(400):
        noise = sigma * (rng.standard_normal(h.G.shape) + 1j * rng.standard_normal(h.G.shape)) / np.sqrt(2)
        noise[:, 0] = np.conj(noise[::-1, 0])  # at w = 0 the errors of G_k, G_-k are mirrors
        noisy = HTF(h.harmonics, h.omega, h.G + noise, h.period, h.identified, G_std=h.G_std)
        gains.append(min(c.gain for c in critical_gains(noisy) if c.multiplier == 1))
    lo, hi = cg.interval
    gains = np.array(gains)
    # first order, the entries' errors independent: on the harmonic matrix itself (errors drawn
    # per entry, mirrored) its sigma matches 400 draws to 1 %; drawn on the HTF's grid, the
    # gains spread 0.72 times as much (measured): the interval errs on the safe side
    assert 0.6 < np.std(gains) / (0.5 * (hi - lo) / 2) < 1.05
    assert np.mean((gains > lo) & (gains < hi)) > 0.95
    assert np.mean(gains) == pytest.approx(cg.gain, abs=0.2 * (hi - lo))


def test_vhop_closed_loop_multipliers_match_the_reference_simulator(vhop_lc):
    # u[n] = -K y[n-1], first-order hold, 1 kHz; the reference: scipy's DOP853 stepped sample by
    # sample, its period map by central differences (eps 1e-6: error ~1e-9 on both)
    for K in (300.0, 450.0, -500.0, -690.0):  # two of either sign, two near the crossings
        cl = ClosedLoop(vhop_lc, OutputFeedback(K, 1), 1000.0)
        z0 = np.r_[vhop_lc.state0, 0.0]
        J = np.zeros((5, 5))
        for i in (0, 2, 4):  # the toe is pinned in stance
            e = np.zeros(5)
            e[i] = 1e-6
            J[:, i] = (ref.closed_loop_period_map(z0 + e, K, cl.y_orbit)
                       - ref.closed_loop_period_map(z0 - e, K, cl.y_orbit)) / 2e-6
        mu_ref = np.sort_complex(np.linalg.eigvals(J))
        np.testing.assert_allclose(np.sort_complex(cl.multipliers()), mu_ref, atol=1e-6)


def test_digital_gain_is_validated():
    with pytest.raises(ValueError, match="delay_samples=-1"):
        DigitalGain(1.0, -1, 1000.0)
    with pytest.raises(ValueError, match="fs=None"):
        DigitalGain(1.0, 1, None)
    with pytest.raises(ValueError, match="delay_samples=0 must be an integer >= 1"):
        OutputFeedback(1.0, 0)


@pytest.fixture(scope="module")
def vhop_model_htf(vhop_lc):
    # n_h 41 over a 60 Hz input band, on a grid of wp / 64: the lines at nu = 0 and wp/2 are
    # grid points (the default 0.005 Hz grid interpolates them: 0.1 % on the gains)
    from validation.theory_htf import theory_htf

    return theory_htf(vhop_lc, 41, band_hz=60.0, df_hz=1 / (64 * vhop_lc.period))


def test_vhop_critical_gains_from_the_model_htf_match_the_simulated_loop(vhop_model_htf, capsys):
    import json

    from validation.cli import main

    # the simulator's: its closed-loop multipliers (checked against the reference above) over
    # a grid of gains, each crossing located by Brent's method to 1e-6
    assert main(["limit-cycle", "--feedback-sweep", "K=-1000:1000:5", "--json"]) == 0
    sweep = json.loads(capsys.readouterr().out)
    assert [r["stable"] for r in sweep["rows"]] == [False, True, True, False, False]
    sim = {c["multiplier"]: c["gain"] for c in sweep["critical_gains"]}
    assert sim[1.0] == pytest.approx(463.44, abs=0.01) and sim[-1.0] == pytest.approx(-703.31, abs=0.01)
    cgs = critical_gains(vhop_model_htf, DigitalGain(1.0, 1, 1000.0))
    by = {c.multiplier.real: c.gain for c in cgs}
    # measured 0.003 % on both (no delay modelled: 0.14 %; no hold: 0.02 %)
    assert by[1.0] == pytest.approx(sim[1.0], rel=5e-4)
    assert by[-1.0] == pytest.approx(sim[-1.0], rel=5e-4)
    assert [unstable_exponents(vhop_model_htf, DigitalGain(K, 1, 1000.0))
            for K in (-720.0, -690.0, 450.0, 480.0)] == [1, 0, 0, 1]


def test_vhop_closed_loop_response_from_the_model_htf(vhop_lc, vhop_model_htf):
    # 0.1 N reference sinusoid at 1 Hz, K at 60 % of the +1 gain: the closed loop's HTF
    # against the simulated closed loop, over 10 s after 30 s of settling (the slowest
    # closed-loop multiplier, 0.85 per period, leaves 1e-10 of the start)
    K = 0.6 * 463.44
    cl_htf = vhop_model_htf.feedback(K, delay_samples=1, fs=1000.0)
    cl = ClosedLoop(vhop_lc, OutputFeedback(K, 1), 1000.0)
    n = 40 * 1000
    t = np.arange(n) / 1000.0
    r = 0.1 * np.sin(2 * np.pi * t)
    y = cl.output_deviation(cl.simulate(n, r))
    yhat = cl_htf.predict(r, fs=1000.0)
    from estimation.metrics import e_rms

    # measured 0.055 % (n_h 81, 130 Hz on a 0.005 Hz grid: 0.01 %; grid wp / 16: 5 %, the
    # closed loop's HTF interpolated between lines 0.19 Hz apart)
    assert e_rms(y[t >= 30], yhat[t >= 30]) < 0.2


def test_closed_loop_cli(tmp_path, hill_htf, capsys):
    import json

    from validation.cli import main

    path = tmp_path / "hill.npz"
    hill_htf.save(path)
    assert main(["closed-loop", "--htf", str(path), "--critical-gains", "--gain", "-3",
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["unstable_exponents"] == 1 and not out["stable"]
    (cg,) = out["critical_gains"]
    assert cg["gain"] == pytest.approx(-2.0, rel=1e-8) and cg["multiplier"] == 1.0
    for argv, why in ((["--gain", "1", "--delay-samples", "1"], "--delay-samples does not apply "
                       "without --fs"),
                      (["--critical-gains", "--out", str(tmp_path / "c.npz")],
                       "--out does not apply without --gain")):
        with pytest.raises(SystemExit):
            main(["closed-loop", "--htf", str(path)] + argv)
        assert why in capsys.readouterr().err
    assert main(["closed-loop", "--htf", str(path), "--gain", "1", "--out",
                 str(tmp_path / "c.npz")]) == 0
    cl = HTF.load(tmp_path / "c.npz")
    np.testing.assert_allclose(cl.G, closed_loop_htf(hill_htf, 1.0).G)


def test_narrow_band_is_refused(vhop_lc):
    from validation.theory_htf import theory_htf

    # the model's HTF cut to inputs below 4.5 / 10 Hz: its +1 gain is off by 177 / 19 %
    # (measured); halving the band moves it by more than 5 % (10 Hz: 130 %), or no line goes
    for band in (4.5, 10.0):
        narrow = theory_htf(vhop_lc, 21, band_hz=band, df_hz=1 / (16 * vhop_lc.period))
        with pytest.raises(ValueError, match="input band .* is too narrow to say"):
            critical_gains(narrow, DigitalGain(1.0, 1, 1000.0))


def test_limit_cycle_cli_closed_loop(vhop_lc, capsys):
    import json

    from validation.cli import main

    assert main(["limit-cycle", "--feedback-gain", "300", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)["closed_loop"]
    mu = np.array([complex(a, b) for a, b in out["floquet_multipliers"]])
    expect = ClosedLoop(vhop_lc, OutputFeedback(300.0, 1), 1000.0).multipliers()
    np.testing.assert_allclose(np.sort_complex(mu), np.sort_complex(expect), atol=1e-9)
    with pytest.raises(SystemExit):
        main(["limit-cycle", "--feedback-delay-samples", "2"])
    assert "--feedback-delay-samples does not apply without" in capsys.readouterr().err


def test_python_control_controllers_match_the_digital_gain(hill_htf):
    control = pytest.importorskip("control")
    fs = 50.0
    # z^-1 at dt = 1/fs is the delay of one sample exactly (no hold): the same loop
    delay = control.tf([2.0], [1.0, 0.0], 1 / fs)
    a = closed_loop_htf(hill_htf, delay)
    b = closed_loop_htf(hill_htf, DigitalGain(2.0, 1, fs, hold=False))
    np.testing.assert_allclose(a.G, b.G, atol=1e-12)
    # a continuous state-space gain is the number
    ss = control.ss([], [], [], [[1.5]])
    np.testing.assert_allclose(closed_loop_htf(hill_htf, ss).G, closed_loop_htf(hill_htf, 1.5).G,
                               atol=1e-14)
    with pytest.raises(TypeError, match="must be a number, a DigitalGain"):
        closed_loop_htf(hill_htf, "1.5")
