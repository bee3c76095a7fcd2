"""Benchmark: the model-based HTF, n_h = 31, |nu| <= 5 Hz on a 0.005 Hz grid (62,001 values).

Times the closed form (:class:`AffineTheoryHTF`, every VHOP mode is affine)
against the grid method (:class:`TheoryHTF`, 1e-4 s steps) in the same run,
and prints their largest difference relative to each harmonic's peak.
Run by hand: ``python benchmarks/bench_theory.py``.
"""
import time

from vhop_cli import process_defaults  # noqa: E402

process_defaults()  # before numpy loads

import numpy as np  # noqa: E402

from validation.theory_htf import theory_htf  # noqa: E402
from vhop_casadi import find_limit_cycle, vhop_model  # noqa: E402


def main():
    lc = find_limit_cycle(vhop_model())
    t0 = time.perf_counter()
    fast = theory_htf(lc, 31, band_hz=5.0, df_hz=0.005)
    t_fast = time.perf_counter() - t0
    t0 = time.perf_counter()
    grid = theory_htf(lc, 31, band_hz=5.0, df_hz=0.005, method="grid")
    t_grid = time.perf_counter() - t0
    n = int(fast.identified.sum())
    diff = max(np.abs(fast.G[i] - grid.G[i]).max() / np.abs(grid.G[i]).max() for i in range(31))
    print(f"{n} values of G_k")
    print(f"closed form: {t_fast:.2f} s ({t_fast / n * 1e6:.1f} us a value)")
    print(f"grid method: {t_grid:.2f} s ({t_grid / n * 1e6:.0f} us a value)")
    print(f"speed-up {t_grid / t_fast:.0f}x; largest difference {diff:.1e} of a harmonic's peak "
          "(the grid's Filon error, ~(w h)^2 / 12)")


if __name__ == "__main__":
    main()
