"""Linear solvers for the estimator's normal equations, by name."""
from __future__ import annotations

from typing import Literal, get_args

import numpy as np
import scipy.linalg
import scipy.sparse.linalg as spla

from .band import band_to_sparse

Solver = Literal["banded", "casadi"]
SOLVERS = get_args(Solver)


def banded_cholesky(normal_band, ridge: float = 0.0):
    """A solve function for the symmetric positive definite matrix whose upper band
    (LAPACK storage, see :mod:`estimation.band`) ``normal_band()`` returns afresh.

    In bin-major order the bandwidth is a few bins of unknowns, so a banded
    Cholesky (LAPACK pbtrf, in place) beats a general sparse LU by several
    times. A matrix that is singular to working precision is factored again
    with ``ridge`` added to its diagonal; SuperLU is the last resort.
    """
    for add in (0.0, ridge) if ridge > 0 else (0.0,):
        ab = normal_band()
        ab[-1] += add
        try:
            cb = scipy.linalg.cholesky_banded(ab, lower=False, overwrite_ab=True, check_finite=False)
        except np.linalg.LinAlgError:
            continue
        cb = np.asfortranarray(cb)
        return lambda rhs: cholesky_banded_solve(cb, rhs)
    return spla.splu(band_to_sparse(normal_band())).solve


PANEL = 4096  # band columns solved at a time: the panel's band stays in cache


def cholesky_banded_solve(cb, rhs):
    """``x`` with ``U^T U x = rhs`` for the upper banded Cholesky factor ``cb``.

    LAPACK's pbtrs streams the whole band from memory once per right-hand
    side and per triangle; here the band is cut into panels of ``PANEL``
    columns, each solved for all right-hand sides at once (tbtrs) while it
    is in cache, the coupling to the previous panel taken off by one small
    product. Same arithmetic, about 2.3 times faster on 520k unknowns.
    """
    u, n = cb.shape[0] - 1, cb.shape[1]
    one = np.ndim(rhs) == 1
    x = np.array(rhs, dtype=float, order="F", ndmin=2).reshape(n, -1, order="F")
    if u == 0:
        x /= (cb[0] ** 2)[:, None]
        return x[:, 0] if one else x
    panel = max(PANEL, 4 * u)
    starts = range(0, n, panel)
    for s in starts:  # U^T y = rhs, panel by panel
        e = min(s + panel, n)
        if s:
            m = min(u, e - s)
            x[s:s + m] -= coupling_block(cb, s, m).T @ x[s - u:s]
        x[s:e] = _triangular(cb[:, s:e], x[s:e], "T")
    for s in reversed(starts):  # U x = y
        e = min(s + panel, n)
        if e < n:
            m = min(u, n - e)
            x[e - u:e] -= coupling_block(cb, e, m) @ x[e:e + m]
        x[s:e] = _triangular(cb[:, s:e], x[s:e], "N")
    return x[:, 0] if one else x


def coupling_block(cb, s: int, m: int):
    """``U[s-u:s, s:s+m]`` (``m <= u``, lower triangular) of the upper band ``cb``
    (F-contiguous), dense."""
    u = cb.shape[0] - 1
    flat = cb.reshape(-1, order="F")[s * (u + 1):]
    # U[s-u+p, s+q] = cb[p - q, s + q]: element p + q u of the flat band from column s
    # on; the entries above the diagonal (p < q) are other columns' and are cut off
    step = flat.strides[0]
    view = np.lib.stride_tricks.as_strided(flat, shape=(u, m), strides=(step, step * u), writeable=False)
    return np.tril(view)


def _triangular(ab, b, trans):
    x, info = scipy.linalg.lapack.dtbtrs(ab, b, uplo="U", trans=trans)
    if info:
        raise np.linalg.LinAlgError(f"singular banded factor (LAPACK dtbtrs info {info})")
    return x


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


SOLVER_OPTIONS = {"banded": (), "casadi": ("plugin", "options")}


def check_solver(solver, solver_options) -> dict:
    """``solver_options`` as a dict, or ValueError naming what ``solver`` takes."""
    if solver not in SOLVER_OPTIONS:
        raise ValueError(f"solver={solver!r} must be one of {SOLVERS}")
    options = dict(solver_options or {})
    unknown = set(options) - set(SOLVER_OPTIONS[solver])
    if unknown:
        allowed = ", ".join(SOLVER_OPTIONS[solver]) or "none"
        raise ValueError(f"solver_options {sorted(unknown)} are not options of solver={solver!r} "
                         f"(it takes: {allowed})")
    return options


def linear_solver(normal_band, solver: Solver = "banded", solver_options: dict | None = None,
                  ridge: float = 0.0):
    """A solve function for the symmetric positive definite matrix whose upper band
    ``normal_band()`` returns (a fresh array each call) by the solver named ``solver``,
    with its ``solver_options`` (``casadi``: ``plugin``, e.g. "csparse" or "ma27", and the
    plugin's ``options``); ``ridge``: see :func:`banded_cholesky`."""
    options = check_solver(solver, solver_options)
    if solver == "banded":
        return banded_cholesky(normal_band, ridge)
    return casadi_solver(band_to_sparse(normal_band()), **options)
