"""Benchmark: the banded Cholesky factor of the estimator's normal matrix.

On the normal bands of estimates of the 423 s jump-free chirp record (band 15
Hz, n_h 15 / 21 / 41 / 81) and of the 80 Hz multisine's n_h 81 wide band, in
the same run: LAPACK's pbtrf (``scipy.linalg.cholesky_banded``, one BLAS
thread) against :func:`estimation.solvers.cholesky_band` (``band_solve.c`` up
to ``COMPILED_CHOLESKY_MAX_U``, pbtrf beyond), with the relative residual of a
solve through each factor. Run by hand: ``python benchmarks/bench_factor.py``.
"""
from vhop_cli import process_defaults

process_defaults()  # before numpy loads

import numpy as np  # noqa: E402
import scipy.linalg  # noqa: E402

from estimation import solvers  # noqa: E402
from estimation.band import band_to_sparse  # noqa: E402
from estimation.band_kernels import band_library  # noqa: E402
from estimation.problem import HTFProblem  # noqa: E402
from validation.experiments import IdentConfig, identification_record  # noqa: E402
from timing import best_of  # noqa: E402


def residual(ab, cb):
    K = band_to_sparse(ab)
    b = K @ np.random.default_rng(0).standard_normal(ab.shape[1])
    x = scipy.linalg.cho_solve_banded((cb, False), b, check_finite=False)
    return np.linalg.norm(K @ x - b) / np.linalg.norm(b)


def timed(factor, ab, n: int = 3):
    """``(seconds, factor)``: the best of ``n`` factors, each of a fresh copy of ``ab``
    made before its clock starts (a 321 MB copy takes longer than the compiled factor)."""
    best, out = np.inf, None
    for _ in range(n):
        work = ab.copy(order="F")
        seconds, out = best_of(lambda: factor(work), 1)
        best = min(best, seconds)
    return best, out


def compare(label, ab):
    u, n = ab.shape[0] - 1, ab.shape[1]
    t_lapack, ref = timed(lambda a: scipy.linalg.cholesky_banded(
        a, lower=False, overwrite_ab=True, check_finite=False), ab)
    t_new, cb = timed(solvers.cholesky_band, ab)
    path = "band_solve.c" if u <= solvers.COMPILED_CHOLESKY_MAX_U else "pbtrf"
    print(f"{label}: n {n}, u {u}: pbtrf {t_lapack:.3f} s, cholesky_band ({path}) "
          f"{t_new:.3f} s, x{t_lapack / t_new:.2f} | residual {residual(ab, ref):.1e} / "
          f"{residual(ab, cb):.1e}", flush=True)


def main():
    if band_library() is None:
        raise SystemExit("band_solve.c could not be built here: nothing to compare")
    rec = identification_record(IdentConfig(layout="jump-free", n_copies=21))
    for n_h in (15, 21, 41, 81):
        compare(f"423 s chirps, n_h {n_h}", HTFProblem([rec], n_h, 15.0).normal_band(1e-5))
    wide = identification_record(IdentConfig(excitation="multisine", f1_hz=80.0))
    prob = HTFProblem([wide], 81, 5.1, wide_band_hz=80.0, wide_output_hz=40.0, grid_step=8)
    compare("440 s 80 Hz multisine, n_h 81 wide", prob.normal_band(1e-3))


if __name__ == "__main__":
    main()
