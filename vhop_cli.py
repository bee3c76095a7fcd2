"""The ``vhop`` command's entry point: one BLAS thread per process, set before numpy loads.

The work is many small matrix products (the simulator's 9x9 exponentials, the
estimator's banded solves); a multithreaded BLAS makes them slower, not
faster: the 420 s record simulated in 5.0 s instead of 1.7 s on 2 cores. The
variables are read when numpy loads its BLAS, so they are set here, before
anything imports numpy; a value the user set is kept. This module imports
nothing heavy, so the tests, benchmarks and worker pools take the one list of
variables from here.
"""
import os

BLAS_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def one_blas_thread():
    """Set every variable of ``BLAS_THREAD_VARS`` to 1 unless the user set it: processes
    (and children) that load numpy from now on use one BLAS thread."""
    for var in BLAS_THREAD_VARS:
        os.environ.setdefault(var, "1")


one_blas_thread()


def main(argv=None) -> int:
    from validation.cli import main as cli_main
    return cli_main(argv)
