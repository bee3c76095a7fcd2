"""Benchmark: where GCV's minimum lies, how flat it is, and what the search costs (issue 35).

For the README's records (`vhop excite` designs played on the default hopper, identified
with defaults from the record and its design), prints each pass's alphas in the order
tried with their GCV scores, the score a decade either side of the chosen alpha in the
last pass relative to its own (how flat the minimum is), the number of normal-matrix
factors the whole estimate made and the time the GCV scores took against the estimate's.
Run by hand: ``python benchmarks/bench_alpha.py [--quick]`` (--quick: 120 s records).
"""
import sys
import tempfile
import time
from pathlib import Path

from vhop_cli import process_defaults  # noqa: E402

process_defaults()  # before numpy loads

import numpy as np  # noqa: E402

import estimation.regularisation as regularisation  # noqa: E402
import estimation.factorisation as factorisation  # noqa: E402
from estimation import Record, estimate_htf  # noqa: E402
from validation.vhop_data import vhop_response  # noqa: E402
from vhop_cli import main as vhop  # noqa: E402

CASES = [  # (name, vhop excite options, output SNR or None)
    ("4.5 Hz multisine, noise-free", ["--excitation", "multisine"], None),
    ("4.5 Hz multisine, SNR 12.5", ["--excitation", "multisine"], 12.5),
    ("chirps, SNR 12.5", ["--excitation", "chirp"], 12.5),
    ("80 Hz multisine, noise-free", ["--excitation", "multisine", "--f-max-hz", "80"], None),
]


class Counter:
    """Counts calls of a module function and the time spent in them."""

    def __init__(self, module, name):
        self.module, self.name, self.fn = module, name, getattr(module, name)
        self.calls, self.seconds = 0, 0.0

        def wrapped(*a, **k):
            t0 = time.perf_counter()
            try:
                return self.fn(*a, **k)
            finally:
                self.calls += 1
                self.seconds += time.perf_counter() - t0

        setattr(module, name, wrapped)

    def reset(self):
        self.calls, self.seconds = 0, 0.0


def record(tmp: Path, options, snr, duration):
    u_csv = tmp / "u.csv"
    assert vhop(["excite", "--period", "0.33", "--fs", "1000", "--duration-s", str(duration),
                 "--out", str(u_csv)] + options) == 0
    t, u = np.loadtxt(u_csv, delimiter=",", skiprows=1).T
    y, _ = vhop_response(u, fs=1000.0)
    if snr is not None:
        y = y + np.random.default_rng(1).normal(0, np.sqrt(np.mean(y ** 2) / snr), len(y))
    rec_csv = tmp / "rec.csv"
    np.savetxt(rec_csv, np.c_[t, u, y], delimiter=",", header="t,u,y", comments="", fmt="%.17g")
    return Record.load(rec_csv, period=0.33, design=tmp / "u.json")


def main():
    duration = 120 if "--quick" in sys.argv else 440
    factors = Counter(factorisation, "linear_solver")
    scores = Counter(regularisation, "gcv_score")
    passes = []  # (alphas tried: scores, alpha chosen) of each choose_alpha call
    search = regularisation.choose_alpha

    def recorded(*a, **k):
        best, tried, scored = search(*a, **k)
        passes.append((dict(zip(tried, scored)), best))
        return best, tried, scored

    regularisation.choose_alpha = recorded
    for name, options, snr in CASES:
        with tempfile.TemporaryDirectory() as d:
            rec = record(Path(d), options, snr, duration)
        factors.reset()
        scores.reset()
        t0 = time.perf_counter()
        # as vhop identify --data --design: the multiplier from the record
        htf, info = estimate_htf(rec, "auto", floquet_multipliers="auto")
        total = time.perf_counter() - t0
        print(f"{name} ({duration} s): alpha {info.alpha:g}, {scores.calls} GCV scores "
              f"({scores.seconds:.1f} s of the estimate's {total:.1f} s), {factors.calls} "
              f"factors in all, {len(passes)} searches")
        for tried, found in passes:
            print("  search: " + ", ".join(f"{a:.3g}: {s:.4g}" for a, s in tried.items()))
        tried, best = passes[-1]
        for a in (best / 10, best * 10):
            near = [s for b, s in tried.items() if np.isclose(b, a, rtol=1e-6)]
            if near:
                print(f"  score at {a:.3g} / score at {best:.3g}: {near[-1] / tried[best]:.3f}")
        passes.clear()

if __name__ == "__main__":
    main()
