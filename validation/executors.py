"""Tasks on any ``concurrent.futures.Executor``: the local pool and the one loop over results.

Tasks are plain configs (dicts, dataclasses of floats, file paths); each
worker rebuilds the CasADi model and loads HTFs from disk itself, so a
process pool or a Dask cluster (``Client.get_executor()``) work alike.
"""
from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from typing import Callable, Iterator, Sequence

from vhop_cli import process_defaults


def single_threaded_blas_for_workers():
    """Make worker processes started from now on use one BLAS thread each (and the other
    defaults of :data:`vhop_cli.PROCESS_DEFAULTS`).

    Several processes with a multithreaded BLAS each oversubscribe the cores:
    two identifications side by side on 2 cores took 43 s each instead of
    12 s. The variables are read when a process loads its BLAS, so they are
    set here, in this process's environment, for the children (a value the
    user set is kept).
    """
    process_defaults()


def default_executor(max_workers: int | None = None) -> Executor:
    """A local pool of freshly started processes over the machine's cores, one BLAS thread each."""
    single_threaded_blas_for_workers()
    return ProcessPoolExecutor(max_workers=max_workers or os.cpu_count() or 1,
                               mp_context=multiprocessing.get_context("spawn"))


def completed(calls: Sequence[tuple], executor: Executor | None = None) -> Iterator[tuple]:
    """``(i, get)`` for each ``calls[i] = (fn, args)``, as each finishes.

    ``get()`` returns ``fn(*args)`` or raises its error, so a caller can keep
    what finished before a failure. Without ``executor`` the calls run here,
    in order, each when its ``get`` is called.
    """
    if executor is None:
        for i, (fn, args) in enumerate(calls):
            yield i, (lambda fn=fn, args=args: fn(*args))
        return
    futures = {executor.submit(fn, *args): i for i, (fn, args) in enumerate(calls)}
    for fut in as_completed(futures):
        yield futures[fut], fut.result


def run_tasks(fn: Callable, tasks: Sequence, executor: Executor | None = None,
              progress: Callable[[int, int], None] | None = None) -> list:
    """``[fn(t) for t in tasks]`` on ``executor``, in task order; ``progress(done, total)``
    after each. The first failure is raised."""
    results = [None] * len(tasks)
    for done, (i, get) in enumerate(completed([(fn, (t,)) for t in tasks], executor), 1):
        results[i] = get()
        if progress:
            progress(done, len(tasks))
    return results
