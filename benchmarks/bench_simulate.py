"""Benchmark: simulate the 21-chirp identification record (paper eqs. 18-19) on the VHOP.

Times the exact-discretisation simulator on the whole record (420 s of paper
layout, output at 1 kHz) with its compiled event loop and with the Python
loop it replaced (the baseline, same run), checks that the two agree, and
times the scipy ``solve_ivp`` event loop of the tests (DOP853, rtol 1e-11)
on a 10 s slice of the same input, scaled to the whole record. Run by hand:
``python benchmarks/bench_simulate.py``.
"""
import os
import sys
import time

from vhop_cli import process_defaults  # noqa: E402

process_defaults()  # before numpy loads

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))
import reference_vhop as ref  # noqa: E402
from estimation.signals import chirp_train  # noqa: E402
from timing import best_of  # noqa: E402
from vhop_casadi import Simulator, vhop_model  # noqa: E402
from vhop_casadi.limit_cycle import find_limit_cycle  # noqa: E402


def main():
    model = vhop_model()
    lc = find_limit_cycle(model)
    train = chirp_train(period=model.period, f1_hz=5.0, layout="paper")
    times, trajs = {}, {}
    for loop in ("python", "compiled"):
        sim = Simulator(model, train.fs, loop=loop)
        sim.simulate(lc.state0, "stance", 1000, train.u[:1000])  # warm-up (compiles)
        times[loop], trajs[loop] = best_of(
            lambda: sim.simulate(lc.state0, "stance", len(train.u), train.u))
    traj = trajs["compiled"]
    t_ours = times["compiled"]
    slice_s = 10.0
    n_slice = int(slice_s * train.fs)
    u_slice = train.u[:n_slice + 1]

    def uc(t):
        return np.interp(t, train.t[:n_slice + 1], u_slice)

    t0 = time.perf_counter()
    ref.simulate(lc.state0, "stance", slice_s, uc, train.t[:n_slice + 1])
    t_scipy = (time.perf_counter() - t0) * (train.duration_s / slice_s)
    print(f"record: {train.duration_s:.0f} s at {train.fs:.0f} Hz, {len(traj.events)} events")
    dx = np.max(np.abs(traj.x - trajs["python"].x))
    dt_ev = np.max(np.abs(traj.event_times() - trajs["python"].event_times()))
    print(f"exact simulator, Python loop (baseline): {times['python']:8.3f} s")
    print(f"exact simulator, compiled loop:          {t_ours:8.3f} s "
          f"(ratio {times['python'] / t_ours:.1f}; max |dx| {dx:.1e}, max |dt_event| {dt_ev:.1e} s)")
    print(f"scipy event loop (scaled from a {slice_s:.0f} s slice): {t_scipy:8.1f} s")
    print(f"ratio scipy / ours:        {t_scipy / t_ours:8.1f}")


if __name__ == "__main__":
    main()
