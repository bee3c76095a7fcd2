"""Benchmark: the model-based HTF, n_h = 31, |nu| <= 5 Hz on a 0.005 Hz grid.

Prints its wall time beside the time of one batch of a single frequency, to
show that a frequency costs only a scalar factor once the orbit's step
matrices exist. Run by hand: ``python benchmarks/bench_theory.py``.
"""
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from validation.theory_htf import TheoryHTF, theory_htf  # noqa: E402
from vhop_casadi import vhop_model  # noqa: E402
from vhop_casadi.limit_cycle import find_limit_cycle  # noqa: E402
from vhop_casadi.linearize import orbit_linearization  # noqa: E402


def main():
    lc = find_limit_cycle(vhop_model())
    t0 = time.perf_counter()
    th = TheoryHTF(orbit_linearization(lc))
    t_setup = time.perf_counter() - t0
    t0 = time.perf_counter()
    th.harmonics(np.array([2j * np.pi]), 31)
    t_one = time.perf_counter() - t0
    t0 = time.perf_counter()
    htf = theory_htf(lc, 31, band_hz=5.0, df_hz=0.005)
    t_grid = time.perf_counter() - t0
    n_values = int(htf.identified.sum())
    print(f"linearisation along the orbit: {t_setup:.2f} s")
    print(f"one frequency: {t_one:.3f} s; whole grid ({n_values} values of G_k): {t_grid:.1f} s, "
          f"{t_grid / n_values * 1e6:.0f} us per value ({t_grid / t_one:.0f} x one frequency)")


if __name__ == "__main__":
    main()
