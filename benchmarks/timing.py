"""The benchmarks' timer: the best of a few runs, the least disturbed on a shared machine."""
import time


def best_of(fn, n: int = 3):
    """``(seconds, result)``: the shortest wall time of ``n`` calls of ``fn`` and its last result."""
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out
