"""Linear solvers for the estimator's normal equations, by name."""
from __future__ import annotations

import ctypes
import warnings
from typing import Literal, get_args

import numpy as np
import scipy.linalg
import scipy.sparse.linalg as spla

from .band import band_to_sparse
from .band_kernels import band_library

Solver = Literal["banded", "casadi"]
SOLVERS = get_args(Solver)


def banded_cholesky(normal_band, ridge: float = 0.0, *, allow_indefinite: bool = False):
    """The factor (:class:`BandedFactor`) of the symmetric positive definite matrix whose
    upper band (LAPACK storage, see :mod:`estimation.band`) ``normal_band()`` returns afresh.

    In bin-major order the bandwidth is a few bins of unknowns, so a banded
    Cholesky (in place: :func:`cholesky_band`) beats a general sparse LU by several
    times. A matrix that is singular to working precision is factored again
    with ``ridge`` added to its diagonal. One that is still not positive definite
    raises ``numpy.linalg.LinAlgError``: plain normal equations are never
    indefinite, so such a matrix is a defect upstream, which a general solver would
    hide in a wrong estimate. ``allow_indefinite``: normal equations with the
    expected input noise taken off (``input_noise="correct"``) may be indefinite
    where the input is weak; they are then solved by SuperLU (an
    :class:`IndefiniteFactor`), with a RuntimeWarning.
    """
    for add in (0.0, ridge) if ridge > 0 else (0.0,):
        ab = normal_band()
        ab[-1] += add
        try:
            return BandedFactor(cholesky_band(ab))
        except np.linalg.LinAlgError as err:
            why = err
    if allow_indefinite:
        warnings.warn(f"the normal matrix is not positive definite ({why}): solved by a sparse "
                      "LU instead of the banded Cholesky", RuntimeWarning, stacklevel=2)
        return IndefiniteFactor(spla.splu(band_to_sparse(normal_band())).solve)
    raise np.linalg.LinAlgError(f"the normal matrix is not positive definite ({why}), "
                                f"also with a ridge of {ridge:.3g} on its diagonal")


COMPILED_CHOLESKY_MAX_U = 128  # wider bands go to LAPACK's pbtrf, as fast there (bench_factor)


def cholesky_band(ab):
    """The upper banded Cholesky factor ``U`` (``K = U^T U``) of the symmetric positive
    definite ``K`` whose upper band is ``ab`` ((u + 1, n), LAPACK storage), in ``ab``'s
    memory where it is F-ordered float. Bands up to ``COMPILED_CHOLESKY_MAX_U`` wide are
    factored by ``band_solve.c`` (about twice as fast as pbtrf there; the same to
    rounding), wider ones and those without a compiler by LAPACK's pbtrf. Raises
    ``numpy.linalg.LinAlgError`` where ``K`` is not positive definite."""
    u, n = ab.shape[0] - 1, ab.shape[1]
    lib = band_library()
    if lib is None or u > COMPILED_CHOLESKY_MAX_U:
        return scipy.linalg.cholesky_banded(ab, lower=False, overwrite_ab=True, check_finite=False)
    cb = np.asfortranarray(ab, dtype=float)
    fn = lib.band_cholesky
    fn.restype = ctypes.c_int
    fn.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(ctypes.c_double)]
    info = fn(n, u, cb.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))
    if info < 0:
        raise ValueError(f"band_solve.c refused a band of n={n}, u={u}")
    if info:
        raise np.linalg.LinAlgError(f"the band is not positive definite: pivot {info - 1} of {n} "
                                    f"(band_solve.c band_cholesky info {info})")
    return cb


class Factor:
    """A solve function ``x = K^-1 rhs`` (rhs: a vector or columns), called as ``F(rhs)``.

    ``forward`` and ``backward`` split the solve so that ``F(b) = backward(forward(b))``;
    with ``halves`` they are ``U^-T`` and ``U^-1`` of ``K = U^T U`` (so ``forward(B)^T
    forward(C) = B^T K^-1 C``), else ``K^-1`` and the identity. Each takes ``overwrite``:
    the caller gives up the right-hand sides' memory, which a factor may solve in (this one
    never does; :class:`BandedFactor` does where the layout allows).
    """

    halves = False

    def __init__(self, solve):
        self.solve = solve

    def __call__(self, rhs, overwrite: bool = False):
        return self.backward(self.forward(rhs))

    def forward(self, rhs, overwrite: bool = False):
        return self.solve(rhs)

    def backward(self, y, overwrite: bool = False):
        return y


class IndefiniteFactor(Factor):
    """The sparse LU solve of a normal matrix that is not positive definite
    (:func:`banded_cholesky` with ``allow_indefinite``)."""


class BandedFactor(Factor):
    """The upper banded Cholesky factor ``cb`` of ``K = U^T U`` and its triangular solves.

    :meth:`release` hands the factor's storage on (to be overwritten by the next
    factor of the same size, sparing the page faults of a fresh band: 0.11 s per
    237 MB band on a 2-core VM); the factor refuses to solve after it.
    """

    halves = True

    def __init__(self, cb):
        self.cb = np.asfortranarray(cb)

    def release(self):
        """The band array, no longer this factor's."""
        cb, self.cb = self.cb, None
        return cb

    def _band(self):
        if self.cb is None:
            raise RuntimeError("this factor's storage went to a newer factor (release); "
                               "factor the matrix again")
        return self.cb

    def forward(self, rhs, overwrite: bool = False):
        """``U^-T rhs`` (``overwrite``: see :func:`cholesky_banded_solve`)."""
        return cholesky_banded_solve(self._band(), rhs, FORWARD, overwrite)

    def backward(self, y, overwrite: bool = False):
        """``U^-1 y``."""
        return cholesky_banded_solve(self._band(), y, BACKWARD, overwrite)

    def __call__(self, rhs, overwrite: bool = False):
        return cholesky_banded_solve(self._band(), rhs, FORWARD | BACKWARD, overwrite)


FORWARD, BACKWARD = 1, 2  # the triangles of cholesky_banded_solve (band_solve.c's "which")
PANEL = 4096  # band columns solved at a time by LAPACK: the panel's band stays in cache
PANEL_BYTES = 2 ** 18  # the compiled solve's panel: its band in L2 cache with room to spare


def compiled_band_solve():
    """``(band_solve, W)``: the compiled solve of ``band_solve.c`` (a ctypes function) and
    the right-hand sides it takes per block, or None where it cannot be built."""
    lib = band_library()
    if lib is None:
        return None
    fn = lib.band_solve
    d = ctypes.POINTER(ctypes.c_double)
    fn.restype = ctypes.c_int
    fn.argtypes = [ctypes.c_int, ctypes.c_int, d, d, ctypes.c_int, ctypes.c_int, ctypes.c_int,
                   ctypes.c_int]
    lib.band_solve_width.restype = ctypes.c_int
    return fn, int(lib.band_solve_width())


def cholesky_banded_solve(cb, rhs, which: int = FORWARD | BACKWARD, overwrite: bool = False):
    """``x`` with ``U^T U x = rhs`` for the upper banded Cholesky factor ``cb``, or one
    triangle of it (``which``: ``FORWARD``, ``U^T y = rhs``; ``BACKWARD``, ``U x = rhs``).
    With ``overwrite`` the compiled solve works in ``rhs`` itself where its layout allows
    (float, C-ordered): no copy of the right-hand sides.

    LAPACK's pbtrs streams the whole band from memory once per right-hand
    side and per triangle. Here the band is cut into panels that stay in
    cache while every right-hand side passes them: in C (``band_solve.c``,
    blocks of 8 right-hand sides; ``benchmarks/bench_solve.py``), else by
    LAPACK's tbtrs per panel of ``PANEL`` columns, the coupling to the
    previous panel taken off by one small product (about 2.3 times faster
    than pbtrs).
    """
    if which not in (FORWARD, BACKWARD, FORWARD | BACKWARD):
        raise ValueError(f"which={which} must be FORWARD (1), BACKWARD (2) or both (3)")
    u, n = cb.shape[0] - 1, cb.shape[1]
    one = np.ndim(rhs) == 1
    x = np.asarray(rhs, dtype=float).reshape(n, -1)
    if u == 0:
        d = cb[0] if which != FORWARD | BACKWARD else cb[0] ** 2
        x = x / d[:, None]
        return x[:, 0] if one else x
    if x.shape[1] == 1:  # one band pass per triangle is all LAPACK needs (no padding to 8)
        if which == FORWARD | BACKWARD:  # pbtrs: 53 ms against 68 ms for two tbtrs (bench_solve)
            x = scipy.linalg.cho_solve_banded((cb, False), x, check_finite=False)
            return x[:, 0] if one else x
        if which & FORWARD:
            x = _triangular(cb, x, "T")
        if which & BACKWARD:
            x = _triangular(cb, x, "N")
        return x[:, 0] if one else x
    compiled = compiled_band_solve()
    if compiled is not None and x.shape[1]:
        fn, _ = compiled
        # in place where it may; else one copy (the last block takes the columns left over,
        # so nothing is padded: the 30-minute record's GCV solves held 3 copies of 5 columns)
        if not (overwrite and x.dtype == float and x.flags.c_contiguous):
            x = np.array(x, dtype=float, order="C")
        cb = np.asfortranarray(cb, dtype=float)
        panel = max(2 * u, PANEL_BYTES // (8 * (u + 1)))
        ptr = ctypes.POINTER(ctypes.c_double)
        if fn(n, u, cb.ctypes.data_as(ptr), x.ctypes.data_as(ptr), x.shape[1], x.shape[1],
              which, panel):
            raise ValueError(f"band_solve.c refused n={n}, u={u}, which={which}")
        return x[:, 0] if one else x
    x = np.array(x, order="F")
    panel = max(PANEL, 4 * u)
    starts = range(0, n, panel)
    if which & FORWARD:
        for s in starts:  # U^T y = rhs, panel by panel
            e = min(s + panel, n)
            if s:
                m = min(u, e - s)
                x[s:s + m] -= coupling_block(cb, s, m).T @ x[s - u:s]
            x[s:e] = _triangular(cb[:, s:e], x[s:e], "T")
    if which & BACKWARD:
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
    """The :class:`Factor` of the real sparse ``K`` by CasADi's ``Linsol`` ``plugin``, with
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
    return Factor(solve)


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
                  ridge: float = 0.0, *, allow_indefinite: bool = False):
    """The :class:`Factor` of the symmetric positive definite matrix whose upper band
    ``normal_band()`` returns (a fresh array each call) by the solver named ``solver``,
    with its ``solver_options`` (``casadi``: ``plugin``, e.g. "csparse" or "ma27", and the
    plugin's ``options``); ``ridge`` and ``allow_indefinite``: see :func:`banded_cholesky`."""
    options = check_solver(solver, solver_options)
    if solver == "banded":
        return banded_cholesky(normal_band, ridge, allow_indefinite=allow_indefinite)
    return casadi_solver(band_to_sparse(normal_band()), **options)
