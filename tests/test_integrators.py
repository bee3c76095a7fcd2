"""The closed-form flow of an affine mode against scipy's expm, the ODE and CVODES."""
import casadi as ca
import numpy as np
import scipy.linalg

from vhop_casadi.hybrid import affine_mode
from vhop_casadi.integrators import affine_segment_flow, segment_integrator


def augmented_expm_flow(model, mode, x0, p):
    """``x(t_a + dt)`` by scipy's expm of the segment's linear system (an independent path)."""
    aff = affine_mode(model.mode(mode), model.n_x)
    n, wp = model.n_x, model.omega_p
    t_a, dt, u_a, sigma = p
    # z = [x, cos, sin, 1, sigma tau] with tau = t - t_a: uc = u_a + sigma tau
    M = np.zeros((n + 4, n + 4))
    M[:n, :n], M[:n, n:n + 2] = aff.A, aff.B_c
    M[:n, n + 2] = aff.f0 + aff.b_u * u_a
    M[:n, n + 3] = aff.b_u
    M[n, n + 1], M[n + 1, n] = -wp, wp
    M[n + 3, n + 2] = sigma
    z0 = np.r_[x0, np.cos(wp * t_a), np.sin(wp * t_a), 1.0, 0.0]
    return (scipy.linalg.expm(M * dt) @ z0)[:n]


def test_closed_form_flow_is_the_exponential_of_the_segment(vhop, vhop_lc):
    # each orbit segment, with and without an input ramp, and a longer stretch than any
    # segment: to 1e-12 of the largest state (CVODES at tol 1e-14 is 1e-12-6e-11 off)
    for j, mode in enumerate(vhop_lc.modes):
        ta, tb = vhop_lc.segment_bounds[j]
        F = affine_segment_flow(vhop, mode, 2 * vhop.period)
        x0 = vhop_lc.segment_states[j]
        for p in ([ta, tb - ta, 0.0, 0.0], [ta, tb - ta, 0.01, 0.3], [ta + 0.01, 0.2, -0.02, 1.0]):
            got = np.asarray(F(x0=x0, p=p)["xf"]).ravel()
            ref = augmented_expm_flow(vhop, mode, x0, p)
            assert np.max(np.abs(got - ref)) < 1e-12 * np.max(np.abs(ref))


def test_closed_form_derivatives_are_the_flow_s(vhop, vhop_lc):
    # d xf / d x0 = expm(A dt), and d xf / d dt = the mode's own xdot at the segment's end
    mode = vhop_lc.modes[1]
    ta, tb = vhop_lc.segment_bounds[1]
    F = affine_segment_flow(vhop, mode, 2 * vhop.period)
    x, p = ca.SX.sym("x", vhop.n_x), ca.SX.sym("p", 4)
    xf = F(x0=x, p=p)["xf"]
    J = ca.Function("J", [x, p], [ca.jacobian(xf, x), ca.jacobian(xf, p[1]), xf])
    Jx, Jt, end = (np.asarray(v, dtype=float) for v in J(vhop_lc.segment_states[1], [ta, tb - ta, 0, 0]))
    aff = affine_mode(vhop.mode(mode), vhop.n_x)
    np.testing.assert_allclose(Jx, scipy.linalg.expm(aff.A * (tb - ta)), rtol=0, atol=1e-11)
    xdot = np.asarray(vhop.mode(mode).flow(end, 0.0, vhop.clock(tb)), dtype=float).ravel()
    np.testing.assert_allclose(Jt.ravel(), xdot, rtol=0, atol=1e-10 * np.max(np.abs(xdot)))


def test_closed_form_flow_agrees_with_cvodes(vhop, vhop_lc):
    for j, mode in enumerate(vhop_lc.modes):
        ta, tb = vhop_lc.segment_bounds[j]
        p = [ta, tb - ta, 0.0, 0.0]
        a = np.asarray(affine_segment_flow(vhop, mode, vhop.period)(x0=vhop_lc.segment_states[j], p=p)["xf"])
        b = np.asarray(segment_integrator(vhop, mode, tol=1e-13)(x0=vhop_lc.segment_states[j], p=p)["xf"])
        assert np.max(np.abs(a - b)) < 1e-9 * np.max(np.abs(b))
