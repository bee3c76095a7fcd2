import numpy as np
import pytest

from vhop_casadi import Simulator, VhopParams, drop_state, rest_state, vhop_model
from vhop_casadi.limit_cycle import find_limit_cycle
from vhop_casadi.stability import stability


def test_hopping_orbit_from_default_guess(vhop_lc):
    assert vhop_lc.orbit == "hopping"
    assert [k for k, _ in vhop_lc.events] == ["liftoff", "touchdown"]
    assert vhop_lc.residual < 1e-10
    # Apex above the leg's rest length plus toe clearance: the toe leaves the ground.
    assert vhop_lc.apex_height() > 0.2


def test_orbit_agrees_with_long_simulation_from_drop(vhop, vhop_lc):
    # 200 periods: the slowest multiplier (0.85) decays to 1e-14.
    fs = 1000.0
    n = 200 * 330 + 1
    traj = Simulator(vhop, fs).simulate(*vhop.initial_state, n)
    assert np.max(np.abs(traj.x[-1] - vhop_lc.state0)) < 1e-8
    last = [e for e in traj.events if e.time > 199 * vhop.period]
    t_lc = [t + 199 * vhop.period for _, t in vhop_lc.events]
    np.testing.assert_allclose([e.time for e in last], t_lc, atol=1e-8)


def test_rest_start_reaches_stance_only_orbit(vhop):
    lc = find_limit_cycle(vhop, rest_state(), "stance")
    assert lc.orbit == "stance-only"
    assert lc.residual < 1e-10


def test_multipliers_match_finite_difference_stroboscopic_map(vhop, vhop_lc):
    st = stability(vhop_lc)
    sim = Simulator(vhop, 1000.0)  # 330 samples per period exactly

    def strob(x):
        return sim.simulate(x, "stance", 331).x[-1]

    eps = 1e-6
    J = np.zeros((4, 4))
    for i in (0, 2):  # the toe is pinned in stance: only h, hd can be perturbed
        e = np.zeros(4)
        e[i] = eps
        J[:, i] = (strob(vhop_lc.state0 + e) - strob(vhop_lc.state0 - e)) / (2 * eps)
    # central differences with eps = 1e-6: truncation ~eps^2 |x'''|, rounding
    # ~1e-16 |x| / eps ~ 1e-10; 1e-6 relative leaves room for both.
    scale = np.max(np.abs(st.monodromy))
    np.testing.assert_allclose(J[:, [0, 2]], st.monodromy[:, [0, 2]], atol=1e-6 * scale)
    mu_fd = np.sort_complex(np.linalg.eigvals(J))
    np.testing.assert_allclose(mu_fd, np.sort_complex(st.multipliers), atol=1e-6)
    # slow mode about 0.85 per cycle; two exact zeros from the pinned toe.
    assert st.spectral_radius == pytest.approx(0.85, abs=0.01)
    assert st.stable
    assert np.sum(np.abs(st.multipliers) < 1e-12) == 2


def test_params_are_validated():
    for bad in (dict(M=0.0), dict(m=-1.0), dict(k=0.0), dict(period=-0.3), dict(d=-1.0)):
        name, value = next(iter(bad.items()))
        with pytest.raises(ValueError, match=f"{name}={value}"):
            VhopParams(**bad)
    with pytest.raises(ValueError, match="liftoff_guard"):
        VhopParams(liftoff_guard="toe")


def test_paper_liftoff_guard_option_hops():
    lc = find_limit_cycle(vhop_model(VhopParams(liftoff_guard="paper")))
    assert lc.orbit == "hopping"
    assert lc.residual < 1e-10


def test_unreachable_tolerance_raises_limit_cycle_error(vhop):
    from vhop_casadi import LimitCycleError

    # the shooting residual bottoms out near 1e-13 in double precision
    with pytest.raises(LimitCycleError, match="did not converge") as err:
        find_limit_cycle(vhop, tol=1e-30)
    assert 0 < err.value.residual < 1e-9


def test_initial_state_is_checked(vhop):
    import dataclasses

    with pytest.raises(ValueError, match="initial_state"):
        dataclasses.replace(vhop, initial_state=(np.zeros(3), "flight"))
    with pytest.raises(ValueError, match="'air'"):
        dataclasses.replace(vhop, initial_state=(np.zeros(4), "air"))
    assert vhop.initial_state[1] == "flight" and vhop.initial_state[0].shape == (4,)


def test_solver_options_reach_casadi(vhop, vhop_lc):
    from vhop_casadi import LimitCycleError

    # no Newton step allowed: the simulated guess (residual ~1e-6) is refused
    with pytest.raises(LimitCycleError, match="did not converge"):
        find_limit_cycle(vhop, rootfinder_options={"max_iter": 0})
    # looser CVODES tolerances still converge, to the same orbit within their accuracy
    loose = find_limit_cycle(vhop, tol=1e-7, integrator_options={"abstol": 1e-9, "reltol": 1e-9})
    assert loose.events[0][1] == pytest.approx(vhop_lc.events[0][1], abs=1e-6)


def test_period_one_orbit_solved_over_two_periods(vhop, vhop_lc):
    # the same orbit closed over 2 T: events twice, equal apexes, and the
    # monodromy over 2 T is the square of the one over T (multipliers squared)
    lc2 = find_limit_cycle(vhop, periods=2)
    assert lc2.periods == 2 and lc2.period == pytest.approx(0.66)
    assert [k for k, _ in lc2.events] == ["liftoff", "touchdown"] * 2
    assert lc2.events[2][1] == pytest.approx(vhop_lc.events[0][1] + 0.33, abs=1e-9)
    h = lc2.apex_heights()
    assert h[0] == pytest.approx(h[1], abs=1e-9)
    mu1 = np.sort_complex(stability(vhop_lc).multipliers ** 2)
    mu2 = np.sort_complex(stability(lc2).multipliers)
    np.testing.assert_allclose(mu2, mu1, atol=1e-8)


def test_period_two_orbit_past_the_period_doubling():
    # a = 200 N: the period-1 orbit has a real multiplier beyond -1; the drop
    # settles on a stable orbit of two clock periods with two different apexes
    model = vhop_model(VhopParams(a=200.0))
    mu1 = stability(find_limit_cycle(model)).multipliers
    assert np.min(mu1.real) < -1 and abs(mu1[np.argmin(mu1.real)].imag) < 1e-9
    lc2 = find_limit_cycle(model, periods=2)
    st = stability(lc2)
    assert st.stable and lc2.residual < 1e-10
    low, high = sorted(lc2.apex_heights())
    assert high - low > 0.05  # measured 0.265 and 0.356 m
    # the 2T stroboscopic map by finite differences (as for period 1 above): its
    # eigenvalues are the multipliers over 2T
    assert lc2.modes[0] == "stance"
    sim = Simulator(model, 1000.0)  # 660 samples per 2T exactly

    def strob(x):
        return sim.simulate(x, "stance", 661).x[-1]

    def central(eps):
        J = np.zeros((4, 4))
        for i in (0, 2):
            e = np.zeros(4)
            e[i] = eps
            J[:, i] = (strob(lc2.state0 + e) - strob(lc2.state0 - e)) / (2 * eps)
        return J

    # the map's derivatives are large here (monodromy entries up to 266): plain central
    # differences err by 1.2e4 eps^2 (measured), so extrapolate (Richardson, error
    # O(eps^4)); rounding stays ~1e-16 * 266 / 2e-6 ~ 1e-8
    J = (4 * central(2e-6) - central(4e-6)) / 3
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(J)),
                               np.sort_complex(st.multipliers), atol=1e-6)
    # the apexes of a long simulation on the orbit (500 periods, 1e5 Hz as apex_heights)
    fine = Simulator(model, 1e5)
    x, mode = lc2.state0, lc2.modes[0]
    for _ in range(249):  # 498 periods on the 1 kHz grid, then the last 2 T at 1e5 Hz
        x = sim.simulate(x, mode, 661).x[-1]
    traj = fine.simulate(x, mode, 66001)
    y = traj.x[:, 0]
    apex = [y[:33001].max(), y[33000:].max()]
    np.testing.assert_allclose(apex, lc2.apex_heights(), atol=1e-6)
    with pytest.raises(ValueError, match="periods=0"):
        find_limit_cycle(model, periods=0)


def test_continuation_locates_the_period_doubling():
    from vhop_casadi.continuation import continue_orbit

    def family(a):
        return vhop_model(VhopParams(a=a))

    out = continue_orbit(family, [180.0, 200.0])
    # past it the continuation goes on along the doubled branch: stable, two apexes
    assert [(r.periods, r.stable) for r in out.rows] == [(1, True), (1 * 2, True)]
    (pd,) = out.bifurcations
    assert pd.kind == "period-doubling" and pd.periods == 1
    # located to 1e-4 of the parameter range (0.002 N); the multiplier there is -1
    assert abs(pd.multiplier.real + 1) < 1e-2 and pd.multiplier.imag == 0
    # an independent look on either side, continued from the orbit at 180 N
    side = continue_orbit(family, [180.0, pd.value - 0.05, pd.value + 0.05],
                          switch_branches=False).rows
    mu_below = min(side[1].floquet_multipliers.real)
    mu_above = min(side[2].floquet_multipliers.real)
    assert -1 < mu_below and mu_above < -1, (mu_below, mu_above)


def test_coexisting_attractors_of_the_default_hopper(reference_apex_m):
    from vhop_casadi.design import coexisting_attractors, settled_motion

    # a = 75 N: a 0.1 m drop hops (apex 0.292 m, the continued orbit); drops from
    # 0.02 m and 0.3 m come to rest in stance: two attractors side by side
    found = coexisting_attractors(VhopParams())
    kinds = {f.orbit: f for f in found}
    assert set(kinds) == {"hopping", "stance-only"}
    assert kinds["hopping"].clearances == [0.1] and kinds["hopping"].periods == 1
    assert kinds["hopping"].apex_heights[0] == pytest.approx(reference_apex_m, abs=1e-3)
    # a = 200 N: the drop settles on the period-2 orbit that --periods 2 finds
    m = settled_motion(vhop_model(VhopParams(a=200.0)), drop_state(VhopParams(a=200.0)), "flight")
    assert m.periods == 2
    assert sorted(m.apex_heights) == pytest.approx([0.26496, 0.35636], abs=2e-3)


def test_continuation_down_the_pumping_ends_in_a_fold():
    from vhop_casadi.continuation import continue_orbit

    # upwards from 30 N a drop comes to rest until 60 N; from there the branch is continued
    # backwards as well: the hopping orbit exists down to 34.2 N (coexisting with rest),
    # where the multiplier pair turns real and one goes to +1 (0.959 at 34.2, 0.976 at
    # 34.198; a scan in steps of 1e-3 N finds the orbit at 34.198 and not at 34.195): a fold
    out = continue_orbit(lambda a: vhop_model(VhopParams(a=a)), [30.0, 40.0, 50.0, 60.0])
    assert [r.hopping for r in out.rows] == [False, True, True, True]
    assert [r.continued for r in out.rows] == [None, "backwards", "backwards", None]
    (fold,) = out.bifurcations
    assert fold.kind == "fold" and fold.beyond == "stance-only"
    assert 34.195 - 3e-4 < fold.value < 34.198 + 3e-4
    assert fold.multiplier.real > 0.95 and fold.multiplier.imag == 0
    # the JSON form keeps the keys a script reads
    d = out.to_dict()
    assert d["bifurcations"][0]["multiplier"] == [fold.multiplier.real, 0.0]
    assert d["rows"][1]["continued"] == "backwards" and "floquet_multipliers" not in d["rows"][0]


def test_arclength_goes_round_the_fold_onto_the_unstable_branch():
    from vhop_casadi.continuation import continue_orbit
    from vhop_casadi.design import orbit_report

    # down from 60 N the stable hop ends in the fold at 34.197 N; round it, the branch runs
    # back up in a along the orbit with a real multiplier above 1 (measured at 45 N: 2.043,
    # apex 0.27838 m against the stable orbit's 0.28678 m)
    orbits = {}  # apex height -> the LimitCycle of each row

    def report(lc, st):
        rep = orbit_report(lc, st)
        orbits[round(rep.apex_height, 12)] = lc
        return rep

    out = continue_orbit(lambda a: vhop_model(VhopParams(a=a)), [60.0, 45.0, 35.0, 30.0],
                         method="arclength", report=report)
    beyond = {r.value: r for r in out.rows if r.branch == 1}
    stable = {r.value: r for r in out.rows if r.branch == 0 and r.hopping}
    assert set(beyond) == {35.0, 45.0, 60.0} and set(stable) == {35.0, 45.0, 60.0}
    for v, r in beyond.items():
        real = r.floquet_multipliers[np.abs(r.floquet_multipliers.imag) < 1e-9].real
        assert not r.stable and real.max() > 1 and r.residual < 1e-9
        assert stable[v].stable
        assert stable[v].report.apex_height - r.report.apex_height > 1e-3
    # the unstable orbit's multipliers against central differences (eps 1e-6) of its period
    # map simulated event by event, a path that shares no code with the monodromy and its
    # saltation matrices: measured 2.0433452 both ways (2e-8 apart)
    from vhop_casadi import Simulator

    lc = orbits[round(beyond[45.0].report.apex_height, 12)]
    sim = Simulator(lc.model, 1000.0)  # T fs = 330 samples: the 331st is at t = T

    def period_map(x):
        return sim.simulate(x, lc.modes[0], 331).x[-1]

    J = np.column_stack([(period_map(lc.state0 + e) - period_map(lc.state0 - e)) / 2e-6
                         for e in 1e-6 * np.eye(lc.model.n_x)])
    assert beyond[45.0].spectral_radius == pytest.approx(np.max(np.abs(np.linalg.eigvals(J))),
                                                         abs=1e-5)
    assert out.to_dict()["rows"][-1]["branch"] == 1
    with pytest.raises(ValueError, match="method='newton' must be one of"):
        continue_orbit(lambda a: vhop_model(VhopParams(a=a)), [60.0], method="newton")


def test_period_doubling_curve_against_one_parameter_bisection():
    from vhop_casadi.bifurcation_curve import continue_bifurcation
    from vhop_casadi.continuation import continue_orbit

    def family(a, T):
        return vhop_model(VhopParams(a=a, period=T))

    curve = continue_bifurcation(family, "period-doubling", (190.0, 0.33), [0.30, 0.33, 0.36])
    assert [p.value2 for p in curve.points] == [0.30, 0.33, 0.36] and not curve.failed
    for p in curve.points:
        assert abs(p.multiplier + 1) < 1e-8 and p.residual < 1e-10
    # a second method at the ends: the one-parameter continuation's bisection on the
    # multiplier (to 1e-4 of a 30 N range) at that period; measured 157.998 and 224.992 N
    # (at 0.36 s a drop misses the orbit: it is continued there in T from 0.33 s first)
    for p in (curve.points[0], curve.points[-1]):
        a0 = round(p.value) - 15.0
        along_t = continue_orbit(lambda T: family(a0, T), [0.33, (0.33 + p.value2) / 2, p.value2],
                                 switch_branches=False, report=lambda lc, st: lc)
        sweep = continue_orbit(lambda a: family(a, p.value2), [a0, a0 + 30.0],
                               guess=along_t.rows[-1].report, switch_branches=False)
        (pd,) = [b for b in sweep.bifurcations if b.kind == "period-doubling"]
        assert p.value == pytest.approx(pd.value, abs=0.05)
    with pytest.raises(ValueError, match="kind='grazing' must be one of"):
        continue_bifurcation(family, "grazing", (190.0, 0.33), [0.33])


def test_recut_describes_the_same_orbit(vhop_lc):
    from vhop_casadi.limit_cycle import Shooting, recut

    lc, T = vhop_lc, vhop_lc.period
    events = [t for _, t in lc.events]
    for cut in (0.1, 0.3):  # inside the stance and inside the flight segment
        modes, states, times = recut(lc.model, lc.modes, lc.segment_states, events, 0.0, cut)
        assert cut < times.min() and times.max() < cut + T
        sh = Shooting(lc.model, modes, start=cut)
        # the integration restarted at the cut: measured 3e-9 (the orbit's own residual 1e-12)
        assert np.max(np.abs(np.asarray(sh.residual(sh.pack(states, times))))) < 1e-8
        # and back to phase 0: the orbit's own unknowns (CVODES at 1e-13 through the cut)
        m0, s0, t0 = recut(lc.model, modes, states, times, cut, T)
        assert m0 == lc.modes
        np.testing.assert_allclose(t0 - T, events, atol=1e-12)
        np.testing.assert_allclose(s0, lc.segment_states, atol=1e-9)
    with pytest.raises(ValueError, match="gives unknowns, not a LimitCycle"):
        Shooting(lc.model, lc.modes, start=0.1).solve(lc.segment_states, events)
