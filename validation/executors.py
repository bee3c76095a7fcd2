"""Tasks on any ``concurrent.futures.Executor``: the local pool and the one loop over results.

Tasks are plain configs (dicts, dataclasses of floats, file paths); each
worker rebuilds the CasADi model and loads HTFs from disk itself, so a
process pool or a Dask cluster (``Client.get_executor()``) work alike.
"""
from __future__ import annotations

import os
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from multiprocessing.context import SpawnContext, SpawnProcess
from typing import Callable, Iterator, Sequence

from vhop_env import PROCESS_DEFAULTS, process_defaults


class DefaultsSpawnProcess(SpawnProcess):
    """A spawned process started with :data:`vhop_env.PROCESS_DEFAULTS` in its environment
    (a value the user set is kept), the caller's environment left as it was.

    Several processes with a multithreaded BLAS each oversubscribe the cores:
    two identifications side by side on 2 cores took 43 s each instead of
    12 s. The variables are read when the child loads its BLAS, so they must be
    in its environment from its start; a spawned child copies the parent's
    environment when it starts, so they are set for that moment only.
    """

    def start(self):
        saved = {var: os.environ.get(var) for var in PROCESS_DEFAULTS}
        process_defaults()
        try:
            super().start()
        finally:
            for var, value in saved.items():
                if value is None:
                    os.environ.pop(var, None)
                else:
                    os.environ[var] = value


class DefaultsSpawnContext(SpawnContext):
    """The spawn context whose processes are :class:`DefaultsSpawnProcess`."""

    Process = DefaultsSpawnProcess


def default_executor(max_workers: int | None = None) -> Executor:
    """A local pool of freshly started processes over the machine's cores, one BLAS thread
    each; this process's environment is not changed."""
    return ProcessPoolExecutor(max_workers=max_workers or os.cpu_count() or 1,
                               mp_context=DefaultsSpawnContext())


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
