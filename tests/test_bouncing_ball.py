"""The bouncing ball on a vibrating table against its closed form and an independent impact map."""
import numpy as np
import pytest

from vhop_casadi import (BallParams, HybridModel, ball_model, continue_orbit, find_limit_cycle,
                         impact_phase, stability)


def impact_map(params, t_i, w):
    """Next impact ``(t, w)`` from one at time ``t_i`` (s) with relative velocity ``w`` (m/s)
    after it: the ball's parabola against the table's sinusoid, numpy only."""
    A, om, g, e = params.A, params.omega_p, params.g, params.e
    v = w + A * om * np.cos(om * t_i)  # absolute velocity after the impact

    def gap(tau):
        return A * np.sin(om * t_i) + v * tau - g * tau ** 2 / 2 - A * np.sin(om * (t_i + tau))

    tau = np.linspace(1e-9, 4 * params.period, 400001)
    k = np.flatnonzero((gap(tau[:-1]) > 0) & (gap(tau[1:]) <= 0))[0]
    lo, hi = tau[k], tau[k + 1]
    for _ in range(200):  # bisection to the last bit
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        lo, hi = (mid, hi) if gap(mid) > 0 else (lo, mid)
    t = t_i + 0.5 * (lo + hi)
    return t, -e * (v - g * (t - t_i) - A * om * np.cos(om * t))


def map_jacobian(params, t_i, w, n_iter=1, eps=1e-6):
    def f(z):
        t, ww = z
        for _ in range(n_iter):
            t, ww = impact_map(params, t, ww)
        return np.array([t - n_iter * params.period, ww])

    z0 = np.array([t_i, w])
    J = np.zeros((2, 2))
    for i in range(2):
        dz = np.zeros(2)
        dz[i] = eps
        J[:, i] = (f(z0 + dz) - f(z0 - dz)) / (2 * eps)
    return J


def test_period_one_orbit_matches_the_closed_form():
    p = BallParams()
    lc = find_limit_cycle(ball_model(p))  # from the model's drop
    (kind, t_i), = lc.events
    assert kind == "impact" and lc.residual < 1e-10
    assert p.omega_p * t_i == pytest.approx(impact_phase(p), abs=1e-9)
    # against the independent impact map: a fixed point, and its Jacobian's eigenvalues
    # are the Floquet multipliers (the impact and stroboscopic maps are conjugate).
    # Central differences with eps 1e-6: truncation ~eps^2, rounding ~1e-16 / eps.
    w = lc.segment_states[1, 1]
    t_next, w_next = impact_map(p, t_i, w)
    assert t_next - p.period == pytest.approx(t_i, abs=1e-9) and w_next == pytest.approx(w, abs=1e-9)
    mu = np.linalg.eigvals(map_jacobian(p, t_i, w))
    st = stability(lc)
    np.testing.assert_allclose(np.sort_complex(mu), np.sort_complex(st.multipliers), atol=1e-6)
    # |mu|^2 = det = e^2: the flight preserves area, each impact scales it by e^2
    assert np.prod(np.abs(st.multipliers)) == pytest.approx(p.e ** 2, rel=1e-9)


def test_continuation_in_the_table_amplitude():
    def family(A):
        return ball_model(BallParams(A=A))

    lc = find_limit_cycle(family(0.08))
    up = continue_orbit(family, np.linspace(0.08, 0.1, 5), guess=lc)
    kinds = [b.kind for b in up.bifurcations]
    assert kinds == ["period-doubling"]
    pd = up.bifurcations[0]
    # the independent map's eigenvalue at the located value is -1 (location to 1e-4 of the
    # range: 2e-6 m, and d mu / dA ~ 70 / m there)
    p = BallParams(A=pd.value)
    lc_pd = find_limit_cycle(family(pd.value), guess=lc)
    mu = np.linalg.eigvals(map_jacobian(p, lc_pd.events[0][1], lc_pd.segment_states[1, 1]))
    assert np.min(mu.real) == pytest.approx(-1, abs=1e-3)
    # past it the period-2 orbit: two impacts, residual, multipliers of the map's 2nd iterate
    last = up.rows[-1]
    assert last.periods == 2 and last.stable
    # (a drop chatters here: start beside the unstable period-1 orbit)
    lc1 = find_limit_cycle(family(0.1), guess=lc_pd)
    lc2 = find_limit_cycle(family(0.1), lc1.state0 + [1e-3, 0.0], "flight", periods=2)
    assert [k for k, _ in lc2.events] == ["impact", "impact"] and lc2.residual < 1e-10
    J2 = map_jacobian(BallParams(A=0.1), lc2.events[0][1], lc2.segment_states[1, 1], n_iter=2)
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(J2)),
                               np.sort_complex(stability(lc2).multipliers), atol=1e-6)
    # downwards the orbit ends where it meets the unstable one (phase -phi): a fold at
    # cos(phi) = 1, A = (1 - e) g T / (2 (1 + e) wp)
    down = continue_orbit(family, np.linspace(0.08, 0.06, 5), guess=lc)
    (fold,) = down.bifurcations
    p = BallParams()
    a_min = (1 - p.e) * p.g * p.period / (2 * (1 + p.e) * p.omega_p)
    assert fold.kind == "fold" and fold.value == pytest.approx(a_min, abs=1e-3 * 0.02)
    assert fold.beyond == "not found"


def test_bad_inputs_are_refused():
    with pytest.raises(ValueError, match="e=1.5"):
        BallParams(e=1.5)
    with pytest.raises(ValueError, match="A=0.01 m is too small"):
        impact_phase(BallParams(A=0.01))
    with pytest.raises(TypeError, match="must return a HybridModel"):
        continue_orbit(lambda A: BallParams(A=A), [0.08, 0.09])
    assert isinstance(ball_model(), HybridModel)



def test_bifurcation_curves_of_the_ball_against_closed_form_and_impact_map():
    from scipy.optimize import brentq

    from vhop_casadi.bifurcation_curve import continue_bifurcation

    def family(A, T):
        return ball_model(BallParams(A=A, period=T))

    Ts = [0.4, 0.5, 0.6]
    # the fold: cos(phi) = 1, A_min = (1 - e) g T / (2 (1 + e) wp); measured within 5e-10
    fold = continue_bifurcation(family, "fold", (0.08, 0.5), Ts)
    assert [p.value2 for p in fold.points] == Ts and not fold.failed
    for p in fold.points:
        q = BallParams(period=p.value2)
        a_min = (1 - q.e) * q.g * q.period / (2 * (1 + q.e) * q.omega_p)
        assert p.value == pytest.approx(a_min, rel=1e-6)
    # the period-doubling: the independent impact map's Jacobian at the closed-form orbit
    # has an eigenvalue -1, det(I + J) = 0, solved by Brent in A
    pd = continue_bifurcation(family, "period-doubling", (0.09, 0.5), Ts)
    assert [p.value2 for p in pd.points] == Ts

    def det_plus_one(A, T):
        q = BallParams(A=A, period=T)
        phi = impact_phase(q)
        w = q.g * T / 2 - A * q.omega_p * np.cos(phi)  # relative velocity after the impact
        return np.linalg.det(np.eye(2) + map_jacobian(q, phi / q.omega_p, w))

    for p in pd.points:
        q = BallParams(period=p.value2)
        a_min = (1 - q.e) * q.g * q.period / (2 * (1 + q.e) * q.omega_p)
        ref = brentq(det_plus_one, 1.01 * a_min, 3 * a_min, args=(p.value2,), xtol=1e-12)
        assert p.value == pytest.approx(ref, rel=1e-4)
        assert p.multiplier.real == pytest.approx(-1, abs=1e-8) and p.residual < 1e-10


def test_arclength_round_the_ball_fold_reaches_the_unstable_orbit_of_the_closed_form():
    # past the fold at A_min (where the impact phase is 0: the fold sits on the clock's cut,
    # which the branch is re-cut away from) the branch beyond is the orbit with impact
    # phase -phi, the table falling: wp t_i = 2 pi - phi of impact_phase (measured to 5e-12),
    # with a real multiplier above 1
    def family(A):
        return ball_model(BallParams(A=A))

    lc = find_limit_cycle(family(0.08))
    out = continue_orbit(family, [0.08, 0.07, 0.06], guess=lc, method="arclength",
                         report=lambda lc, st: {"impact_s": lc.events[0][1]})
    beyond = [r for r in out.rows if r.branch == 1]
    assert [r.value for r in beyond] == [0.07, 0.08]
    for r in beyond:
        p = BallParams(A=r.value)
        assert not r.stable and r.spectral_radius > 1 and r.residual < 1e-10
        assert p.omega_p * r.report["impact_s"] == pytest.approx(2 * np.pi - impact_phase(p), abs=1e-8)


def test_a_doubled_branch_that_chatters_ends_with_the_reason_and_keeps_the_rows():
    # restitution 0.5, table amplitude 0.08 -> 0.3 m: past the first period-doubling (A =
    # 0.0948, located as in test_continuation_in_the_table_amplitude) the doubled orbit's
    # guessing simulation meets accumulating impacts. It used to raise ZenoError from the
    # branch switch and lose every row.
    def family(A):
        return ball_model(BallParams(A=A))

    values = np.linspace(0.08, 0.3, 9)
    result = continue_orbit(family, values, guess=find_limit_cycle(family(0.08)))
    assert [r.value for r in result.rows] == pytest.approx(values)
    assert result.rows[0].hopping and result.rows[0].periods == 1
    ends = [b for b in result.bifurcations if b.beyond == "chattering"]
    assert len(ends) == 1 and ends[0].kind == "end-of-branch"
    assert "chattering" in ends[0].detail and ends[0].to_dict()["beyond"] == "chattering"
    pd = next(b for b in result.bifurcations if b.kind == "period-doubling")
    assert pd.value == pytest.approx(0.09485, abs=1e-4)


def test_a_defect_is_not_taken_for_the_end_of_the_branch():
    # only the project's own failures (no orbit, chattering, a parameter outside the model)
    # end a branch; a model that cannot be started (no initial_state, so no drop to guess
    # from) is the caller's defect and reaches it, where it used to read "not found"
    import dataclasses

    def family(A):
        return dataclasses.replace(ball_model(BallParams(A=A)), initial_state=None)

    with pytest.raises(ValueError, match="has no initial_state: give x0 and mode"):
        continue_orbit(family, [0.08, 0.09])
