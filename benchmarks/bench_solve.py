"""Benchmark: the estimator's banded triangular solves (``cholesky_banded_solve``).

On the normal matrix of the n_h 31, 20 Hz estimate of the 0-10 Hz chirp
record (520k real unknowns, bandwidth 56), in the same run: LAPACK's pbtrs
(``scipy.linalg.cho_solve_banded``, one band pass per right-hand side), the
panel-wise tbtrs (the method before ``band_solve.c``) and the compiled
solve, for 1, 8 and 32 right-hand sides. Run by hand:
``python benchmarks/bench_solve.py``.
"""
from vhop_cli import process_defaults

process_defaults()  # before numpy loads

import numpy as np  # noqa: E402
import scipy.linalg  # noqa: E402

from estimation import solvers  # noqa: E402
from estimation.floquet import floquet_poles  # noqa: E402
from estimation.problem import HTFProblem  # noqa: E402
from validation.experiments import IdentConfig, identification_record  # noqa: E402
from timing import best_of  # noqa: E402

MU = [0.16034901 + 0.83261486j]  # the VHOP's slow multiplier (vhop limit-cycle --json)


def main():
    if solvers.compiled_band_solve() is None:
        raise SystemExit("band_solve.c could not be built here: nothing to compare")
    rec = identification_record(IdentConfig(f1_hz=10.0))
    prob = HTFProblem([rec], 31, 20.0, peak_exponents=floquet_poles(MU, 0.33, 23))
    cb = prob.factor(1e-7).cb
    u, n = cb.shape[0] - 1, cb.shape[1]
    print(f"{n} real unknowns, bandwidth {u}; seconds per right-hand side (best of 3)")
    rng = np.random.default_rng(0)
    compiled = solvers.compiled_band_solve
    for r in (1, 8, 32):
        b = rng.standard_normal((n, r))
        t_pb, ref = best_of(lambda: scipy.linalg.cho_solve_banded((cb, False), b, check_finite=False))
        solvers.compiled_band_solve = lambda: None
        t_panel, x_panel = best_of(lambda: solvers.cholesky_banded_solve(cb, b))
        solvers.compiled_band_solve = compiled
        t_c, x_c = best_of(lambda: solvers.cholesky_banded_solve(cb, b))
        scale = np.abs(ref).max()
        print(f"{r:3d} rhs: pbtrs {t_pb / r * 1e3:6.1f} ms, panel tbtrs {t_panel / r * 1e3:6.1f} ms, "
              f"compiled {t_c / r * 1e3:6.1f} ms; ratio to panel {t_panel / t_c:4.1f}, "
              f"to pbtrs {t_pb / t_c:4.1f}; max |x - pbtrs| / max |x|: panel "
              f"{np.abs(x_panel - ref).max() / scale:.1e}, compiled {np.abs(x_c - ref).max() / scale:.1e}")


if __name__ == "__main__":
    main()
