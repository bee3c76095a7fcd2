import casadi as ca
import numpy as np
import pytest

import reference_vhop as ref
from compiled_paths import require_compiled
from vhop_casadi import HybridModel, Mode, Simulator, Transition, ZenoError
from vhop_casadi.compiled import event_loop
from vhop_casadi.limit_cycle import output_deviation


def sine_1hz(t):
    return 0.1 * np.sin(2 * np.pi * t)


def test_matches_scipy_event_loop(vhop, vhop_lc):
    # 10 periods from the limit cycle with a 1 Hz, 0.1 N sinusoid (issue 2).
    fs = 1000.0
    n = int(round(10 * vhop.period * fs)) + 1
    traj = Simulator(vhop, fs).simulate(vhop_lc.state0, "stance", n, sine_1hz)
    t_ref, h_ref, ev_ref = ref.simulate(vhop_lc.state0, "stance", traj.t[-1], sine_1hz, traj.t)
    assert len(t_ref) == n
    # The simulator holds uc first-order between 1 ms samples; that error
    # (< 1e-6 N) moves h by ~1e-10 m, so 1e-8 m tests the event handling.
    assert np.max(np.abs(traj.state("h") - h_ref)) < 1e-8
    assert [e.kind for e in traj.events] == [k for k, _ in ev_ref]
    assert len(ev_ref) == 20
    assert np.max(np.abs(traj.event_times() - np.array([t for _, t in ev_ref]))) < 1e-8


def test_generic_integrator_path_agrees_with_exact(vhop, vhop_lc):
    n = int(round(2 * vhop.period * 1000)) + 1
    exact = Simulator(vhop, 1000.0).simulate(vhop_lc.state0, "stance", n, sine_1hz)
    generic = Simulator(vhop, 1000.0, method="integrator").simulate(
        vhop_lc.state0, "stance", n, sine_1hz)
    # CVODES at rtol 1e-11 against the exact matrix exponential.
    assert np.max(np.abs(exact.state("h") - generic.state("h"))) < 1e-8
    assert np.max(np.abs(exact.event_times() - generic.event_times())) < 1e-8
    assert [e.kind for e in exact.events] == [e.kind for e in generic.events]


def test_input_samples_equal_callable(vhop, vhop_lc):
    sim = Simulator(vhop, 500.0)
    t = np.arange(400) / 500.0
    a = sim.simulate(vhop_lc.state0, "stance", 400, sine_1hz)
    b = sim.simulate(vhop_lc.state0, "stance", 400, sine_1hz(t))
    # the two grids differ only by rounding of t (1e-16 s)
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-14)


def test_output_deviation_is_zero_on_the_orbit(vhop, vhop_lc):
    traj = vhop_lc.trajectory(1000.0, n_periods=3)
    # 330 samples per period: the reference is the first period tiled, the
    # trajectory is simulated on; they differ by the shooting integrator's
    # error (CVODES at 1e-13), ~1e-11 m after three periods.
    assert np.max(np.abs(output_deviation(vhop_lc, traj))) < 1e-9


def _bouncing_ball(restitution=0.5):
    x = ca.SX.sym("x", 2)
    uc = ca.SX.sym("uc")
    c = ca.SX.sym("c", 2)
    fall = ca.Function("f", [x, uc, c], [ca.vertcat(x[1], -9.81)])
    guard = ca.Function("g", [x, uc, c], [x[0]])
    reset = ca.Function("r", [x], [ca.vertcat(0, -restitution * x[1])])
    return HybridModel(name="ball", state_names=("z", "v"), modes=(Mode("air", fall),),
                       transitions=(Transition("bounce", "air", "air", guard, reset),),
                       output=ca.Function("y", [x], [x[0]]), period=1.0)


def test_compiled_loop_equals_python_loop(vhop, vhop_lc):
    # Issue 20: the C event loop against the Python loop it replaces, on 30 s of the
    # paper's chirps (180 events): the same events, states within 1e-9 (both locate events
    # to ~1e-15 s; what is left is the rounding of 30 000 steps)
    from estimation.signals import chirp_train

    require_compiled(event_loop(), "event_loop.c")
    u = chirp_train(period=vhop.period, f1_hz=5.0, layout="paper").u[:30001]
    runs = {loop: Simulator(vhop, 1000.0, loop=loop).simulate(vhop_lc.state0, "stance", len(u), u)
            for loop in ("compiled", "python")}
    a, b = runs["compiled"], runs["python"]
    assert len(a.events) == len(b.events) > 150
    assert [e.kind for e in a.events] == [e.kind for e in b.events]
    assert np.max(np.abs(a.event_times() - b.event_times())) < 1e-12
    assert np.max(np.abs(a.x - b.x)) < 1e-9
    assert np.array_equal(a.mode, b.mode) and a.final_mode == b.final_mode
    for ea, eb in zip(a.events, b.events):
        np.testing.assert_allclose(ea.state_after, eb.state_after, rtol=0, atol=1e-9)


def test_compiled_loop_refuses_what_it_cannot_run(vhop):
    with pytest.raises(ValueError, match="loop='compiled' is not available: a mode is not affine"):
        Simulator(vhop, 1000.0, method="integrator", loop="compiled")
    with pytest.raises(ValueError, match="loop='fortran' must be one of"):
        Simulator(vhop, 1000.0, loop="fortran")


@pytest.mark.parametrize("loop", ["compiled", "python"])
def test_zeno_stops_with_clear_error(loop):
    if loop == "compiled":
        require_compiled(event_loop(), "event_loop.c")
    ball = _bouncing_ball()
    sim = Simulator(ball, 100.0, max_events_per_period=8, loop=loop)
    with pytest.raises(ZenoError, match="events within one period") as err:
        sim.simulate([1.0, 0.0], "air", 1000)
    # The bounces before the error are kept: first impact at sqrt(2/g) s.
    partial = err.value.partial
    assert partial.events[0].time == pytest.approx(np.sqrt(2 / 9.81), abs=1e-12)
    assert len(partial.t) > 1


def test_bad_input_is_refused(vhop, vhop_lc):
    sim = Simulator(vhop, 1000.0)
    with pytest.raises(ValueError, match="NaN"):
        sim.simulate(vhop_lc.state0, "stance", 3, np.array([0.0, np.nan, 0.0]))
    with pytest.raises(ValueError, match="samples"):
        sim.simulate(vhop_lc.state0, "stance", 3, np.zeros(4))
    with pytest.raises(ValueError, match="fs="):
        Simulator(vhop, -1.0)
    with pytest.raises(KeyError):
        sim.simulate(vhop_lc.state0, "swim", 3)


def test_without_a_compiler_the_python_loop_runs(tmp_path):
    # README: where no C compiler exists the simulator warns once and keeps the Python loop
    import os
    import subprocess
    import sys

    code = ("import sys, warnings\n"
            "sys.path.insert(0, 'tests')\n"
            "from vhop_casadi import Simulator\n"
            "from test_simulate import _bouncing_ball\n"
            "with warnings.catch_warnings(record=True) as w:\n"
            "    warnings.simplefilter('always')\n"
            "    sim = Simulator(_bouncing_ball(0.9), 100.0)\n"
            "    tr = sim.simulate([1.0, 0.0], 'air', 50)\n"
            "    from estimation import solvers\n"
            "    ok = solvers.compiled_band_solve() is None and solvers.compiled_band_solve() is None\n"
            "print(sim.compiled_loop() is None, len(tr.events), ok, "
            "sum('could not be built' in str(x.message) for x in w))\n")
    env = dict(os.environ, CC="no-such-compiler", VHOP_CACHE_DIR=str(tmp_path))
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=root, capture_output=True,
                         text=True, check=True).stdout.split()
    # first impact at 0.45 s, within the 0.5 s simulated; one warning each for the event
    # loop and the estimator's banded solve, however often they are asked for
    assert out == ["True", "1", "True", "2"]
