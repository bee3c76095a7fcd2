"""The one CVODES builder of the package: a mode's flow over one segment, clock in absolute time.

Every caller (the simulator's general modes, the shooting equations, the
monodromy, the orbit states of the linearisation) integrates

    x' = f_mode(x, uc(t), [cos(wp t), sin(wp t)]),   t = t_a + tau dt,  tau in [0, 1],

with ``uc(t) = u_a + sigma (t - t_a)`` (linear interpolation of the input
samples; ``u_a = sigma = 0`` on the orbit). Tolerances and any other CVODES
option are the caller's to set through ``options``.
"""
from __future__ import annotations

import casadi as ca

from .hybrid import HybridModel


def segment_integrator(model: HybridModel, mode_name: str, *, tol: float = 1e-12,
                       options: dict | None = None, grid=None) -> ca.Function:
    """``(x0, p=[t_a, dt, u_a, sigma]) -> xf`` by CVODES over one segment of ``mode_name``.

    Parameters
    ----------
    model : HybridModel
    mode_name : str
        The mode whose flow is integrated.
    tol : float
        CVODES ``abstol`` and ``reltol`` (unless ``options`` sets them).
    options : dict, optional
        Further CVODES options (CasADi's integrator options), merged over the tolerances.
    grid : list of float, optional
        Output points in ``tau`` (0 < tau <= 1); default ``[1.0]``, the segment's end.
    """
    n = model.n_x
    x = ca.SX.sym("x", n)
    tau = ca.SX.sym("tau")
    par = ca.SX.sym("p", 4)  # t_a, dt, u_a, sigma
    t_abs = par[0] + tau * par[1]
    wp = model.omega_p
    c = ca.vertcat(ca.cos(wp * t_abs), ca.sin(wp * t_abs))
    uc = par[2] + par[3] * tau * par[1]
    ode = par[1] * model.mode(mode_name).flow(x, uc, c)
    # a failed step still raises; only SUNDIALS' own printout is silenced (Newton iterates of
    # the shooting can ask for absurd segments)
    opts = {"abstol": tol, "reltol": tol, "disable_internal_warnings": True, **(options or {})}
    out = 1.0 if grid is None else [float(g) for g in grid]
    return ca.integrator("seg_" + mode_name, "cvodes", {"x": x, "t": tau, "p": par, "ode": ode},
                         0.0, out, opts)
