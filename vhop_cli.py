"""The ``vhop`` command's entry point: one BLAS thread per process, set before numpy loads.

The work is many small matrix products (the simulator's 9x9 exponentials, the
estimator's banded solves); a multithreaded BLAS makes them slower, not
faster: the 420 s record simulated in 5.0 s instead of 1.7 s on 2 cores. The
variables are read when numpy loads its BLAS, so they are set here, before
anything imports numpy; a value the user set is kept.
"""
import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")


def main(argv=None) -> int:
    from validation.cli import main as cli_main
    return cli_main(argv)
