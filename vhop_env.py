"""The process defaults for numerics, as values and a function; importing this sets nothing.

One BLAS thread. The work is many small matrix products (the simulator's 9x9
exponentials, the estimator's banded solves); a multithreaded BLAS makes them
slower, not faster: the 420 s record simulated in 5.0 s instead of 1.7 s on 2
cores.

No huge-page advice from numpy (``NUMPY_MADVISE_HUGEPAGE=0``). numpy asks the
kernel for transparent huge pages on every large array; where the kernel then
compacts memory on the fault (``/sys/kernel/mm/transparent_hugepage/defrag``
``madvise``, this project's 2-core machine), a fresh 100 MB array can take
0.3 s instead of 0.03 s, and the n_h 31 estimate of ``bench_estimate.py``
took 5.3-5.7 s instead of 3.9 s.

The variables are read when numpy loads, so they only act in a process that
sets them before anything imports numpy: the ``vhop`` command (``vhop_cli``),
the tests and benchmarks, and the worker processes of
:func:`validation.executors.default_executor`. A library import never sets them
in its user's process.
"""
import os

BLAS_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
PROCESS_DEFAULTS = {**{var: "1" for var in BLAS_THREAD_VARS}, "NUMPY_MADVISE_HUGEPAGE": "0"}


def process_defaults():
    """Set every variable of ``PROCESS_DEFAULTS`` unless the user set it: processes (and
    children) that load numpy from now on use one BLAS thread and no huge-page advice."""
    for var, value in PROCESS_DEFAULTS.items():
        os.environ.setdefault(var, value)
