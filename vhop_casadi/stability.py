"""Orbital stability of a limit cycle from its monodromy matrix.

``M = Phi_K S_K ... S_1 Phi_0``: the state-transition matrix ``Phi_j`` of
each segment (CasADi CVODES forward sensitivities, i.e. the variational
equations) times the saltation matrix ``S_j`` of each event
(:func:`~vhop_casadi.linearize.event_jump`). The Floquet multipliers are the
eigenvalues of ``M``; the orbit is stable iff all lie inside the unit circle, leaving out, for
a model that keeps its own time, the trivial multiplier 1 of a shift along the orbit.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.linalg

from .hybrid import affine_mode
from .integrators import segment_integrator
from .limit_cycle import LimitCycle
from .linearize import closing_jump, orbit_event_jumps


@dataclass(frozen=True)
class Stability:
    """Monodromy, Floquet multipliers and the verdict of one orbit.

    Attributes
    ----------
    monodromy : ndarray, shape (n_x, n_x)
        Jacobian of the map ``x(0) -> x(T)`` along the orbit.
    multipliers : ndarray of complex, shape (n_x,)
        Floquet multipliers, sorted by decreasing modulus.
    segment_transitions : list of ndarray
        ``Phi_j`` of each segment.
    saltations : list of ndarray
        ``S_j`` of each event (of an autonomous orbit, the restarting event at ``T`` that
        closes the period last).
    trivial_index : int or None
        Of an autonomous orbit, the index in ``multipliers`` of the trivial multiplier 1 (a
        shift along the orbit persists), which the verdict leaves out; None otherwise.
    """

    monodromy: np.ndarray
    multipliers: np.ndarray
    segment_transitions: list
    saltations: list
    trivial_index: int | None = None

    @property
    def nontrivial_multipliers(self) -> np.ndarray:
        """The multipliers without the trivial one."""
        keep = np.arange(len(self.multipliers)) != (-1 if self.trivial_index is None
                                                   else self.trivial_index)
        return self.multipliers[keep]

    @property
    def trivial_multiplier(self) -> complex | None:
        """The trivial multiplier as computed (1 up to rounding), or None."""
        return None if self.trivial_index is None else complex(self.multipliers[self.trivial_index])

    @property
    def spectral_radius(self) -> float:
        """The largest ``|mu|`` leaving out the trivial multiplier."""
        return float(np.max(np.abs(self.nontrivial_multipliers)))

    @property
    def stable(self) -> bool:
        return self.spectral_radius < 1.0

    def floquet_exponents(self, period: float) -> np.ndarray:
        """``log(mu) / period`` of the non-zero multipliers (1/s), principal branch."""
        mu = self.multipliers[np.abs(self.multipliers) > 1e-12]
        return np.log(mu.astype(complex)) / period


def segment_transition_matrices(lc: LimitCycle, tol: float = 1e-13,
                                integrator_options: dict | None = None) -> list:
    """``Phi_j = d x(t_{j+1}-) / d x(t_j+)`` of each segment: ``expm(A (t_{j+1} - t_j))``
    for an affine mode (exact; unless ``integrator_options`` asks for CVODES), by CVODES
    sensitivities otherwise."""
    model = lc.model
    out = []
    x = ca.MX.sym("x", model.n_x)
    for j, mode in enumerate(lc.modes):
        ta, tb = lc.segment_bounds[j]
        aff = affine_mode(model.mode(mode), model.n_x) if integrator_options is None else None
        if aff is not None:
            out.append(scipy.linalg.expm(aff.A * (tb - ta)))
            continue
        F = segment_integrator(model, mode, tol=tol, options=integrator_options)
        xf = F(x0=x, p=ca.vertcat(ta, tb - ta, 0.0, 0.0))["xf"]
        jac = ca.Function("phi", [x], [ca.jacobian(xf, x)])
        out.append(np.asarray(jac(lc.segment_states[j]), dtype=float))
    return out


def stability(lc: LimitCycle, tol: float = 1e-13, integrator_options: dict | None = None) -> Stability:
    """Monodromy and Floquet multipliers of ``lc``: an affine segment's transition matrix
    exact (``expm``), others by CVODES at ``tol`` (all of them when ``integrator_options``
    are given).

    States pinned by the mode at ``t = 0`` (``Mode.pinned``) are projected
    out, so their multipliers are zero: a perturbation of the VHOP's toe in
    stance is removed by the ground. Hopping orbits get these zeros from the
    touchdown reset anyway.
    """
    model = lc.model
    phis = segment_transition_matrices(lc, tol, integrator_options)
    salts = []
    P = np.eye(model.n_x)
    for i in model.mode(lc.modes[0]).pinned:
        P[i, i] = 0.0
    M = phis[0] @ P
    for j, jump in enumerate(orbit_event_jumps(lc)):
        S = jump.S
        salts.append(S)
        M = phis[j + 1] @ S @ M
    trivial = None
    closing = closing_jump(lc)
    if closing is not None:  # the restarting event at T closes the period
        salts.append(closing.S)
        M = closing.S @ M
    M = P @ M
    mu = np.linalg.eigvals(M)
    mu = mu[np.argsort(-np.abs(mu), kind="stable")]
    if model.autonomous:
        trivial = int(np.argmin(np.abs(mu - 1)))
    return Stability(M, mu, phis, salts, trivial)
