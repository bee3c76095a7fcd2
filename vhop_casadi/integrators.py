"""A mode's flow over one segment, clock in absolute time: the package's one CVODES
builder (:func:`segment_integrator`), and the closed form of an affine mode's flow
(:func:`affine_segment_flow`, which the shooting equations, the monodromy and the
Lyapunov exponent use where a mode is affine).

Every caller (the simulator's general modes, the shooting equations, the
monodromy, the orbit states of the linearisation) integrates

    x' = f_mode(x, uc(t), [cos(wp t), sin(wp t)]),   t = t_a + tau dt,  tau in [0, 1],

with ``uc(t) = u_a + sigma (t - t_a)`` (linear interpolation of the input
samples; ``u_a = sigma = 0`` on the orbit). Tolerances and any other CVODES
option are the caller's to set through ``options``.
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import scipy.linalg

from .hybrid import HybridModel, affine_mode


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


TAYLOR_ORDER = 12  # terms of the scaled exponential: 2e-18 at the scaled norm 1/4


def affine_segment_flow(model: HybridModel, mode_name: str, dt_max: float):
    """``(x0, p=[t_a, dt, u_a, sigma]) -> xf`` in closed form for an affine mode, or None.

    The same map as :func:`segment_integrator` where ``mode_name``'s flow is
    affine, ``x' = A x + b_u uc + B_c c + f0``: with the clock, the input ramp
    and 1 as states the segment is the linear system ``z' = M z``
    (:meth:`~vhop_casadi.hybrid.AffineMode.clock_input_matrix`), so ``xf`` is
    ``expm(M dt) z0``, made symbolic in ``dt`` by scaling and squaring: the
    balanced ``M`` scaled by ``2^-s`` so that ``|M| dt_max 2^-s <= 1/4``, a
    Taylor polynomial of ``TAYLOR_ORDER`` terms, ``s`` squarings. Exact to rounding for ``|dt| <= dt_max`` (s), and
    differentiable by CasADi in every input (the shooting's Newton steps need it).
    """
    aff = affine_mode(model.mode(mode_name), model.n_x)
    if aff is None:
        return None
    if not dt_max > 0:
        raise ValueError(f"dt_max={dt_max} must be > 0 (s)")
    n = model.n_x
    wp = model.omega_p
    M = aff.clock_input_matrix(wp)  # zeta = [x, cos, sin, 1, v, sigma]
    m = len(M)
    Mb, (scale, _) = scipy.linalg.matrix_balance(M, permute=False, separate=True)
    norm = np.abs(Mb).sum(axis=0).max() * dt_max
    s = max(0, int(np.ceil(np.log2(max(norm, 1e-300) / 0.25))))
    N = Mb / 2.0 ** s
    dt = ca.SX.sym("dt")
    # the Taylor polynomial of expm(N dt): numeric coefficients, one Horner sum per entry
    coef, term = [], np.eye(m)
    for k in range(TAYLOR_ORDER + 1):
        coef.append(term)
        term = term @ N / (k + 1)
    E = ca.SX(ca.DM(coef[-1]))
    for C in reversed(coef[:-1]):
        E = ca.DM(C) + dt * E
    for _ in range(s):
        E = ca.mtimes(E, E)
    x0 = ca.SX.sym("x0", n)
    p = ca.SX.sym("p", 4)
    z0 = ca.vertcat(x0, ca.cos(wp * p[0]), ca.sin(wp * p[0]), 1.0, p[2], p[3])
    flow = ca.Function("step", [dt], [E])
    zf = ca.mtimes(flow(p[1]), ca.DM(1.0 / scale) * z0) * ca.DM(scale)
    return ca.Function("flow_" + mode_name, [x0, p], [zf[:n]], ["x0", "p"], ["xf"])


def segment_flow(model: HybridModel, mode_name: str, dt_max: float, *, tol: float = 1e-12,
                 options: dict | None = None):
    """A mode's segment map ``(x0, p) -> xf``: the closed form of an affine mode
    (:func:`affine_segment_flow`, segments of at most ``dt_max`` s), else CVODES at ``tol``
    (:func:`segment_integrator`); CVODES for every mode when ``options`` are given."""
    flow = None if options is not None else affine_segment_flow(model, mode_name, dt_max)
    return flow if flow is not None else segment_integrator(model, mode_name, tol=tol,
                                                            options=options)
