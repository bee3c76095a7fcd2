"""Linear solvers for the estimator's normal equations, by name."""
from __future__ import annotations

from typing import Literal, get_args

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as spla

Solver = Literal["banded", "casadi"]
SOLVERS = get_args(Solver)


def banded_cholesky(K):
    """A solve function for the symmetric positive definite, banded ``K``.

    In bin-major order the bandwidth is about two bins of unknowns, so a
    banded Cholesky (LAPACK pbtrf) beats a general sparse LU by several
    times; SuperLU is the fallback when ``K`` is only semi-definite.
    """
    coo = sp.triu(K).tocoo()
    u = int(np.max(coo.col - coo.row)) if coo.nnz else 0
    if u > 400:
        return spla.splu(K).solve
    ab = np.zeros((u + 1, K.shape[0]), order="F")  # Fortran order: factored in place
    ab[u + coo.row - coo.col, coo.col] = coo.data
    try:
        cb = scipy.linalg.cholesky_banded(ab, lower=False, overwrite_ab=True, check_finite=False)
    except np.linalg.LinAlgError:
        return spla.splu(K).solve
    return lambda rhs: scipy.linalg.cho_solve_banded((cb, False), rhs, check_finite=False)


def casadi_solver(K, plugin: str = "csparse", options: dict | None = None):
    """A solve function for the real sparse ``K`` by CasADi's ``Linsol`` ``plugin``, with
    the plugin's own ``options`` (passed to CasADi unchanged)."""
    import casadi as ca

    K = K.tocsc()
    K.sort_indices()
    n = K.shape[0]
    sparsity = ca.Sparsity(n, n, K.indptr.tolist(), K.indices.tolist())
    lin = ca.Linsol("htf", plugin, sparsity, dict(options or {}))
    Kdm = ca.DM(sparsity, K.data)

    def solve(b):
        x = np.asarray(lin.solve(Kdm, ca.DM(b)))
        return x.ravel() if np.ndim(b) == 1 else x
    return solve


SOLVER_FACTORIES = {"banded": banded_cholesky, "casadi": casadi_solver}
SOLVER_OPTIONS = {"banded": (), "casadi": ("plugin", "options")}


def check_solver(solver, solver_options) -> dict:
    """``solver_options`` as a dict, or ValueError naming what ``solver`` takes."""
    if solver not in SOLVER_FACTORIES:
        raise ValueError(f"solver={solver!r} must be one of {SOLVERS}")
    options = dict(solver_options or {})
    unknown = set(options) - set(SOLVER_OPTIONS[solver])
    if unknown:
        allowed = ", ".join(SOLVER_OPTIONS[solver]) or "none"
        raise ValueError(f"solver_options {sorted(unknown)} are not options of solver={solver!r} "
                         f"(it takes: {allowed})")
    return options


def linear_solver(K, solver: Solver = "banded", solver_options: dict | None = None):
    """A solve function for the symmetric positive definite ``K`` by the solver named
    ``solver``, with its ``solver_options`` (``casadi``: ``plugin``, e.g. "csparse" or
    "ma27", and the plugin's ``options``)."""
    return SOLVER_FACTORIES[solver](K, **check_solver(solver, solver_options))
