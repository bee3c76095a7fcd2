"""An independent VHOP simulator: plain numpy flows and scipy ``solve_ivp`` events.

Written from the paper's eqs. 13-16 and Table 1 without any of ``vhop_casadi``; used as the
reference in the simulator tests.
"""
import numpy as np
from scipy.integrate import solve_ivp

P = dict(M=2.7, m=0.05, k=6500.0, d=12.0, a=75.0, T=0.33, g=9.81, l0=0.2)


def force(t, x, uc, drive=None):
    """The leg's force (N); ``drive(t)`` the actuator's drive (default ``a cos(wp t)``)."""
    h, ht, hd, htd = x
    wp = 2 * np.pi / P["T"]
    pump = P["a"] * np.cos(wp * t) if drive is None else drive(t)
    return P["k"] * (P["l0"] - (h - ht)) - P["d"] * (hd - htd) + pump + uc(t)


def mode_functions(mode, uc, drive=None):
    """``(flow, guard)`` of ``mode`` for ``solve_ivp``, the guard a terminal falling event."""
    if mode == "stance":
        def f(t, x):
            return [x[2], 0.0, -P["g"] + force(t, x, uc, drive) / P["M"], 0.0]

        def ev(t, x):
            return force(t, x, uc, drive) + P["m"] * P["g"]
    else:
        def f(t, x):
            F = force(t, x, uc, drive)
            return [x[2], x[3], -P["g"] + F / P["M"], -P["g"] - F / P["m"]]

        def ev(t, x):
            return x[1]
    ev.terminal, ev.direction = True, -1
    return f, ev


def simulate(x0, mode, t_end, uc, t_eval, rtol=1e-11, atol=1e-13):
    """Returns (h at t_eval, list of (kind, time))."""
    t, x = 0.0, np.array(x0, float)
    events = []
    ts, hs = [], []
    while t < t_end:
        f, ev = mode_functions(mode, uc)
        sel = t_eval[(t_eval >= t) & (t_eval <= t_end)]
        sol = solve_ivp(f, (t, t_end), x, method="DOP853", rtol=rtol, atol=atol, events=ev,
                        dense_output=True)
        t_stop = sol.t_events[0][0] if sol.t_events[0].size else t_end
        keep = sel[sel < t_stop] if sol.t_events[0].size else sel
        ts.append(keep)
        hs.append(sol.sol(keep)[0] if keep.size else np.zeros(0))
        if not sol.t_events[0].size:
            break
        t = t_stop
        x = sol.y_events[0][0].copy()
        if mode == "stance":
            events.append(("liftoff", t))
            mode = "flight"
        else:
            events.append(("touchdown", t))
            x[1] = 0.0
            x[3] = 0.0
            mode = "stance"
        # step off the event so it does not refire at the start
    return np.concatenate(ts), np.concatenate(hs), events


def step(x, mode, t0, t1, uc, rtol=1e-12, atol=1e-14):
    """The state and mode at ``t1`` from ``x`` in ``mode`` at ``t0`` (s), events on the way."""
    t, x = t0, np.array(x, float)
    while True:
        f, ev = mode_functions(mode, uc)
        sol = solve_ivp(f, (t, t1), x, method="DOP853", rtol=rtol, atol=atol, events=ev)
        if not sol.t_events[0].size or sol.t_events[0][0] >= t1:
            return sol.y[:, -1], mode
        t = sol.t_events[0][0]
        x = sol.y_events[0][0].copy()
        if mode == "stance":
            mode = "flight"
        else:
            x[1] = x[3] = 0.0
            mode = "stance"


def closed_loop_period_map(z, gain, y_orbit, fs=1000.0):
    """``(x, y[-1]) -> `` one period later under ``u[n] = -gain y[n-1]``, the input
    interpolated linearly between samples; ``y_orbit`` the orbit's height at the samples of
    one period (m), from phase 0."""
    n = len(y_orbit)
    h = 1.0 / fs
    x, mode = np.array(z[:4], float), "stance"
    y_prev, y = z[4], x[0] - y_orbit[0]
    for i in range(n):
        t0 = i * h

        def uc(t, a=-gain * y_prev, b=-gain * y, t0=t0):
            return a + (b - a) * (t - t0) / h

        x, mode = step(x, mode, t0, t0 + h, uc)
        y_prev, y = y, x[0] - y_orbit[(i + 1) % n]
    return np.concatenate([x, [y_prev]])


def restarted_drive(t_td, phi_td):
    """The drive ``a cos(wp (t - t_td) + phi_td)`` restarted at the touchdown ``t_td`` (s)."""
    wp = 2 * np.pi / P["T"]
    return lambda t: P["a"] * np.cos(wp * (t - t_td) + phi_td)


def own_time_touchdowns(x0, mode, t0, t_td, phi_td, n_touchdowns, impulse=None,
                        rtol=1e-12, atol=1e-14):
    """The VHOP whose drive ``a cos(wp (t - t_td) + phi_td)`` restarts at every touchdown
    (SPEC 14), from ``x0`` in ``mode`` at ``t0`` (s), the last touchdown at ``t_td``, with an
    optional ``impulse`` ``(N s)`` on the body and toe at ``t0`` (``uc`` a delta). Returns the
    next ``n_touchdowns`` touchdown times (s) and the states ``(h, hd)`` just after them."""
    x = np.array(x0, float)
    if impulse is not None:
        x[2] += impulse / P["M"]
        if mode == "flight":
            x[3] -= impulse / P["m"]
    t, times, states = t0, [], []
    while len(times) < n_touchdowns:
        f, ev = mode_functions(mode, lambda t: 0.0, restarted_drive(t_td, phi_td))
        sol = solve_ivp(f, (t, t + 2 * P["T"]), x, method="DOP853", rtol=rtol, atol=atol, events=ev)
        t, x = sol.t_events[0][0], sol.y_events[0][0].copy()
        if mode == "stance":
            mode = "flight"
        else:
            x[1] = x[3] = 0.0
            mode, t_td = "stance", t
            times.append(t)
            states.append(x[[0, 2]].copy())
    return np.array(times), np.array(states)


def own_time_heights(x0, phi_td, uc, t_eval, rtol=1e-10, atol=1e-12):
    """The height ``h`` (m) at ``t_eval`` of the VHOP whose drive restarts at every touchdown
    (SPEC 14), from ``x0`` just after a touchdown at ``t = 0``, under ``uc(t)`` (N)."""
    t_end = float(t_eval[-1]) + 1e-9
    x, mode, t, t_td = np.array(x0, float), "stance", 0.0, 0.0
    out = np.empty(len(t_eval))
    while t < t_end:
        f, ev = mode_functions(mode, uc, restarted_drive(t_td, phi_td))
        sol = solve_ivp(f, (t, t_end), x, method="DOP853", rtol=rtol, atol=atol, events=ev,
                        dense_output=True)
        stop = sol.t_events[0][0] if sol.t_events[0].size else t_end
        sel = (t_eval >= t) & (t_eval < stop)
        out[sel] = sol.sol(t_eval[sel])[0]
        if not sol.t_events[0].size:
            break
        t, x = stop, sol.y_events[0][0].copy()
        if mode == "stance":
            mode = "flight"
        else:
            x[1] = x[3] = 0.0
            mode, t_td = "stance", t
    return out
