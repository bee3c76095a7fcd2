"""Benchmark: HTF estimation for n_h = 31 on the 0-10 Hz chirp record (420 s at 1 kHz).

Prints the wall time and peak memory of the sparse estimate, and beside it a
dense solve of the same normal equations for a smaller case (n_h = 7 on a
0-2 Hz record) with the sparse time of that case, to show the scaling.
Run by hand: ``python benchmarks/bench_estimate.py``.
"""
import resource
import time

from vhop_cli import process_defaults  # noqa: E402

process_defaults()  # before numpy loads

import numpy as np  # noqa: E402

from estimation import estimate_htf  # noqa: E402
from estimation.floquet import floquet_poles  # noqa: E402
from estimation.problem import HTFProblem  # noqa: E402
from estimation.real_form import real_form_dense  # noqa: E402
from validation.experiments import IdentConfig, identification_record  # noqa: E402

MU = [0.16034901 + 0.83261486j]  # the VHOP's slow multiplier (vhop limit-cycle --json)


def peak_gib():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20


def main():
    rec = identification_record(IdentConfig(f1_hz=10.0))
    base = peak_gib()
    for band in (15.0, 20.0):
        t0 = time.perf_counter()
        htf, info = estimate_htf(rec, 31, alpha=1e-7, band_hz=band, floquet_multipliers=MU)
        dt = time.perf_counter() - t0
        print(f"n_h = 31, 0-10 Hz record, band {band:g} Hz: {info.n_unknowns} complex unknowns, "
              f"{dt:.2f} s, peak memory {peak_gib():.2f} GiB (record alone {base:.2f} GiB)")

    small = identification_record(IdentConfig(f1_hz=2.0))
    prob = HTFProblem([small], 7, 3.0)
    prob.use_columns(prob.dense_columns(floquet_poles(MU, 0.33, 10)))
    t0 = time.perf_counter()
    theta, _ = prob.solve(1e-7)
    t_sparse = time.perf_counter() - t0
    G_sparse = prob.to_grid(prob.values(theta))
    b, bc = prob.rhs(prob.Ys)
    K = prob.normal_matrix(1e-7).toarray()
    Kgc = prob.P.T @ real_form_dense((prob.AH @ prob.Ac).toarray())
    full = np.block([[K, Kgc], [Kgc.T, prob.Kcc]])
    t0 = time.perf_counter()
    x = np.linalg.solve(full, np.concatenate([b, bc]))
    t_dense = time.perf_counter() - t0
    print(f"n_h = 7, 0-2 Hz: {full.shape[0]} real unknowns: sparse {t_sparse:.3f} s, "
          f"dense {t_dense:.2f} s, ratio {t_dense / t_sparse:.0f}")
    G_dense = prob.to_grid(prob.values(x[:K.shape[0]]))
    print(f"  max |G_dense - G_sparse| / max |G| = "
          f"{np.abs(G_dense - G_sparse).max() / np.abs(G_sparse).max():.1e}")


if __name__ == "__main__":
    main()
