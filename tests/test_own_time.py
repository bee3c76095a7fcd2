"""Hoppers that keep their own time (SPEC 14): the drive restarted at touchdown, its orbit with
the period unknown, the trivial multiplier and the phase response curve, each against the
clock-driven orbit or the independent reference simulator."""
import json

import numpy as np
import pytest

from reference_vhop import own_time_touchdowns
from vhop_casadi.bouncing_ball import ball_model
from vhop_casadi.design import sweep
from vhop_casadi.limit_cycle import find_limit_cycle
from vhop_casadi.own_time import own_time, phase_response, reset_phase
from vhop_casadi.stability import stability
from vhop_casadi.vhop import VhopParams, vhop_model

pytestmark = pytest.mark.xdist_group("own_time")


@pytest.fixture(scope="module")
def orbits():
    clocked = find_limit_cycle(vhop_model())
    own = find_limit_cycle(vhop_model(VhopParams(clock="touchdown")))
    return clocked, own


def test_the_orbit_is_the_clock_driven_one_cut_at_touchdown(orbits):
    # the default phi_td keeps the clock-driven orbit: found with the period unknown, it is
    # that orbit shifted to start at its touchdown
    clocked, own = orbits
    t_td = dict(clocked.events)["touchdown"]
    assert abs(own.period - clocked.period) < 1e-9
    assert own.modes[0] == "stance" and [k for k, _ in own.events] == ["liftoff"]
    x_td = clocked.state_at(t_td + 1e-12)[0]  # just after the touchdown's reset (1e-12 s on)
    np.testing.assert_allclose(own.state0[:4], x_td, rtol=0, atol=1e-9)
    lift = dict(clocked.events)["liftoff"] + clocked.period - t_td
    assert abs(dict(own.events)["liftoff"] - lift) < 1e-9
    # the drive's states are the clock's phase: cos(wp t_td), sin(wp t_td)
    wp = clocked.model.omega_p
    np.testing.assert_allclose(own.state0[4:], [np.cos(wp * t_td), np.sin(wp * t_td)], atol=1e-12)


def test_one_multiplier_is_one_and_the_others_are_the_touchdown_maps(orbits):
    # the others against central differences of the reference simulator's
    # touchdown-to-touchdown map of (h, hd)
    _, own = orbits
    st = stability(own)
    assert abs(st.trivial_multiplier - 1) < 1e-8
    phi = own.model.metadata["reset_phase"]
    z0 = own.state0[[0, 2]]

    def touchdown_map(z):
        return own_time_touchdowns([z[0], 0.0, z[1], 0.0], "stance", 0.0, 0.0, phi, 1)[1][0]

    assert np.max(np.abs(touchdown_map(z0) - z0)) < 1e-9  # the reference's orbit too
    e = 1e-6
    J = np.column_stack([(touchdown_map(z0 + e * d) - touchdown_map(z0 - e * d)) / (2 * e)
                         for d in np.eye(2)])
    expected = np.sort(np.abs(np.linalg.eigvals(J)))[::-1]
    mu = st.nontrivial_multipliers
    np.testing.assert_allclose(np.abs(mu[:2]), expected, rtol=0, atol=1e-6)
    assert np.all(np.abs(mu[2:]) < 1e-12)  # the toe pinned, the drive restarted
    assert st.stable and st.spectral_radius == pytest.approx(expected[0], abs=1e-6)


def test_the_phase_response_is_the_impulses_of_the_reference_simulator(orbits):
    # the iPRC times B against the advance of the 10th touchdown after an impulse of +-1e-4
    # N s (central differences; what is left of the transient by then is 0.41^10 = 1e-4 of
    # it: measured within 1e-6 of the largest value, the 2 % asked leaves room)
    _, own = orbits
    prc = phase_response(own, 400)
    z = prc.phase_shift_s_per_Ns
    assert len(z) == 400 and prc.time_since_reset_s[-1] < own.period
    phi = own.model.metadata["reset_phase"]
    scale = np.max(np.abs(z))
    for i in (5, 60, 150, 380, 396):  # stance (both sides of the sign change), flight, late flight
        tau = prc.time_since_reset_s[i]
        x, mode = own.state_at(tau)
        ahead = own_time_touchdowns(x[:4], mode, tau, 0.0, phi, 10, impulse=1e-4)[0][-1]
        behind = own_time_touchdowns(x[:4], mode, tau, 0.0, phi, 10, impulse=-1e-4)[0][-1]
        assert abs((behind - ahead) / 2e-4 - z[i]) < 0.02 * scale
    # the normalisation: Z^T f = 1 along the orbit (a kick along the flow advances by its time)
    x, mode = own.state_at(prc.time_since_reset_s[200])
    f = np.asarray(own.model.mode(mode).flow(x, 0.0, [1.0, 0.0]), dtype=float).ravel()
    assert prc.Z[200] @ f == pytest.approx(1.0, abs=1e-8)


def test_any_model_keeps_its_own_time_the_same_way():
    # the ball whose table restarts at each impact, at the clock-driven orbit's impact phase:
    # the same orbit and period, and the trivial multiplier
    lc = find_limit_cycle(ball_model())
    own = find_limit_cycle(own_time(ball_model(), "impact", reset_phase(lc, "impact")))
    st = stability(own)
    assert abs(own.period - lc.period) < 1e-9
    assert abs(st.trivial_multiplier - 1) < 1e-8 and st.spectral_radius < 1
    with pytest.raises(ValueError, match="must be one of the model's"):
        own_time(ball_model(), "touchdown", 0.0)


def test_a_sweep_does_not_take_the_trivial_multiplier_for_a_fold(orbits):
    # the phase of the controller is fixed over the family; at 75 N the row is the orbit
    _, own = orbits
    result = sweep(VhopParams(clock="touchdown"), "a", [70.0, 75.0, 80.0])
    assert not result.bifurcations and all(r.hopping and r.stable for r in result.rows)
    np.testing.assert_allclose(result.rows[1].spectral_radius, stability(own).spectral_radius,
                               rtol=1e-9)
    assert result.rows[0].report.period < own.period < result.rows[2].report.period


def test_limit_cycle_cli_prints_the_prc_and_refuses_what_does_not_apply(capsys):
    from validation.cli import main

    assert main(["limit-cycle", "--clock", "touchdown", "--prc", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    prc = out["prc"]
    assert len(prc["time_since_touchdown_s"]) >= 200
    assert abs(complex(*out["trivial_multiplier"]) - 1) < 1e-8
    assert len(out["floquet_multipliers"]) == 5 and out["stable"]
    for argv, what in ((["--prc"], "--prc does not apply with --clock time"),
                       (["--clock", "touchdown", "--feedback-gain", "100"], "--feedback-gain"),
                       (["--phi-td", "1.0"], "phi_td=1.0")):
        with pytest.raises(SystemExit):
            main(["limit-cycle", *argv])
        assert what in capsys.readouterr().err


@pytest.fixture(scope="module")
def own_theory(orbits):
    from validation.theory_htf import theory_htf
    return theory_htf(orbits[1], 31, band_hz=5.0, df_hz=0.005)


def test_the_marginal_mode_is_the_phase_response_and_the_htf_poles(orbits, own_theory):
    # b_l (the forced period's projection on the left eigenvector) against the Fourier
    # coefficients of the iPRC times B from the adjoint (phase_response, 2^15 points: the
    # rectangle rule across the liftoff's jump leaves ~1e-4 of the largest); the residues
    # c_m b_(k-m) against the limit (s - p) H_k(s) of the periodic solve at 1e-4 wp from
    # the pole (the regular part's share there ~1e-4 of them)
    from validation.theory_htf import TheoryHTF
    from vhop_casadi.linearize import orbit_linearization
    _, own = orbits
    mm = own_theory.marginal
    L = len(mm.b) // 2
    n = 2 ** 15
    b_prc = np.fft.fft(phase_response(own, n).phase_shift_s_per_Ns) / n
    ls = np.arange(-3, 4)
    np.testing.assert_allclose(mm.b[ls + L], b_prc[ls % n], rtol=0, atol=1e-3 * np.max(np.abs(mm.b)))
    th = TheoryHTF(orbit_linearization(own, 1e-4))
    wp = own.model.omega_p
    for l in (1, -2):
        s = np.array([-1j * l * wp + 1e-4j * wp])
        H = th.harmonics(s, 7)
        for k in (-1, 0, 2):
            r = mm.residue(k, k - l)
            assert abs((s[0] + 1j * l * wp) * H[0, k + 3] - r) < 2e-3 * np.max(np.abs(mm.c)) * np.max(np.abs(mm.b))


def test_the_model_based_htf_predicts_the_own_time_hopper(own_theory, tmp_path):
    # 0.1 N sinusoids, steady state over [20, 86) s from a start on the orbit, the T-periodic
    # part of both outputs left out (SPEC 14): within 1 % (measured 0.010 / 0.039 / 0.17 %);
    # the time-domain prediction (the phase integrated) of the same record within 1 %
    # (measured 0.24 % at 1 Hz), and the saved file keeps the poles
    from estimation.htf import HTF
    from estimation.metrics import e_rms, periodic_part_removed
    from validation.experiments import _sinusoid_test, sinusoid_test
    params = VhopParams(clock="touchdown")
    for f, limit in ((0.2, 0.05), (0.5, 0.2), (1.0, 1.0)):
        assert sinusoid_test(own_theory, f, params=params).e_rms_percent < limit
    own_theory.save(tmp_path / "own.npz")
    back = HTF.load(tmp_path / "own.npz")
    np.testing.assert_array_equal(back.marginal.b, own_theory.marginal.b)
    t, u, y, (a, b) = _sinusoid_test(1.0, 0.1, params, 1000.0, 20.0, 10.0)
    yhat = back.predict(np.asarray(u), fs=1000.0)
    ia, n = int(round(a * 1000)), int(round((b - a) * 1000))
    per = params.period * 1000
    assert e_rms(periodic_part_removed(y[ia:ia + n], per),
                 periodic_part_removed(yhat[ia:ia + n], per)) < 1.0
    # without its poles the grid alone misses the response
    bare = HTF(back.harmonics, back.omega, back.G, back.period, back.identified)
    assert sinusoid_test(bare, 0.5, params=params).e_rms_percent > 20


def test_the_model_based_htf_against_the_reference_simulator(orbits, own_theory):
    # SPEC 14's protocol judged by the independent simulator: a 0.5 Hz, 0.1 N sinusoid from a
    # start on the orbit just after touchdown, steady state over [20, 86) s, the T-periodic
    # part left out of both (measured 0.044 %; 0.010 / 0.31 % at 0.2 / 1 Hz). That part holds
    # the unforced orbit too: the reference's, simulated over the same 86 s, leaves 4e-10 m rms
    # once it is taken off (its phase drifts by the integrator's error alone), so the forced
    # height stands for the deviation without a second 40 s simulation
    from estimation.metrics import e_rms, periodic_part_removed
    from reference_vhop import own_time_heights
    _, own = orbits
    phi = own.model.metadata["reset_phase"]
    t = np.arange(86000) / 1000.0
    h = own_time_heights(own.state0[:4], phi, lambda s: 0.1 * np.sin(2 * np.pi * 0.5 * s), t)
    yhat = own_theory.steady_sinusoid(0.5, t, amplitude=0.1)
    w = slice(20000, 20000 + 200 * 330)
    assert e_rms(periodic_part_removed(h[w], 330), periodic_part_removed(yhat[w], 330)) < 0.2


def test_a_smooth_oscillator_against_harmonic_balance():
    # the Hopf normal form z' = (1 + j w0) z - |z|^2 z + u (u on x, output x): its own time
    # (no clock at all), cut where y rises through 0. Known in closed form: the period
    # 2 pi / w0, the multipliers 1 and exp(-2 T), the PRC -sin(theta) / w0, and by harmonic
    # balance of r = 1 + rho, theta = w0 t + psi (rho' = -2 rho + cos(theta) u, psi' =
    # -sin(theta) u, dx = rho cos(theta) - psi sin(theta)) the HTF, poles at j m w0
    # included. Measured: PRC 3e-11, HTF 4e-6 relative (the grid method's second-order steps
    # of 5e-4 s; 1.7e-5 at 1e-3 s, 1e-7 at 1e-4 s)
    import casadi as ca
    from validation.theory_htf import theory_htf
    from vhop_casadi.hybrid import HybridModel, Mode, Transition, symbols
    w0 = 2 * np.pi
    x, uc, c = symbols(2)
    r2 = x[0] ** 2 + x[1] ** 2
    args, names = [x, uc, c], ["x", "uc", "c"]
    f = ca.Function("f", args, [ca.vertcat(x[0] - w0 * x[1] - r2 * x[0] + uc,
                                           w0 * x[0] + x[1] - r2 * x[1])], names, ["xdot"])
    same = ca.Function("r", [x], [x], ["x"], ["x_plus"])
    # two half planes, so that an identity reset does not fire its own guard again
    model = HybridModel(
        "hopf", ("x", "y"), (Mode("upper", f), Mode("lower", f)),
        (Transition("section", "lower", "upper", ca.Function("g", args, [-x[1]], names, ["g"]), same),
         Transition("half", "upper", "lower", ca.Function("h", args, [x[1]], names, ["g"]), same)),
        ca.Function("y", [x], [x[0]], ["x"], ["y"]), period=0.9,
        initial_state=(np.array([0.5, -0.1]), "lower"), clock_reset="section")
    lc = find_limit_cycle(model, n_periods=12)  # the guess's simulation: e^-2 a period
    st = stability(lc)
    assert abs(lc.period - 2 * np.pi / w0) < 1e-9
    np.testing.assert_allclose(lc.state0, [1.0, 0.0], atol=1e-9)
    assert abs(st.trivial_multiplier - 1) < 1e-8
    assert abs(st.nontrivial_multipliers[0] - np.exp(-2 * lc.period)) < 1e-8
    prc = phase_response(lc, 200)
    theta = w0 * prc.time_since_reset_s
    np.testing.assert_allclose(prc.phase_shift_s_per_Ns, -np.sin(theta) / w0, rtol=0, atol=1e-8)
    htf = theory_htf(lc, 5, band_hz=0.45, df_hz=0.01, max_step=5e-4)

    def balance(k, nu):
        s, out = 1j * nu, 0j
        for a in (1, -1):  # rho and psi at s + j a w0; cos and sin at j b w0
            rho = 1 / (2 * (s + a * 1j * w0 + 2))
            psi = -a / (2j * (s + a * 1j * w0))
            for b in (1, -1):
                if a + b == k:
                    out += rho / 2 - psi * b / 2j
        return out

    worst = 0.0
    for k in (-2, 0, 2):
        for nu_hz in (0.1, 0.3, -0.2):
            g = htf.evaluate(k, np.array([2 * np.pi * nu_hz + k * w0]))[0]
            expected = balance(k, 2 * np.pi * nu_hz)
            worst = max(worst, abs(g - expected) / abs(expected))
    assert worst < 2e-5, worst
