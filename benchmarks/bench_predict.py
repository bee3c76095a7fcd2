"""Benchmark: HTF.predict of a 440 s record at 1 kHz with n_h 81 over 126 Hz, where the
period is a whole number of samples (one FFT, the modulations as shifts of whole bins)
against the per-harmonic FFTs it replaced (the path a period of no whole number of samples
still takes), in the same run, and the two predictions' difference.
Run by hand: ``python benchmarks/bench_predict.py``.
"""
import time

from vhop_cli import process_defaults  # noqa: E402

process_defaults()  # before numpy loads

import numpy as np  # noqa: E402

import estimation.htf as htf_module  # noqa: E402
from estimation.htf import HTF  # noqa: E402


def timed(f, repeat=3):
    best = np.inf
    for _ in range(repeat):
        htf_module.clear_input_cache()  # each run from a cold cache, as a new input has it
        t0 = time.perf_counter()
        out = f()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main():
    T, fs, N = 0.33, 1000.0, 40
    rng = np.random.default_rng(0)
    omega = 2 * np.pi * np.arange(0.0, 126.0, 0.0025)
    ks = np.arange(-N, N + 1)[:, None]
    # smooth in frequency, as an HTF is: a damped resonance at 2 Hz, 0.8^|k| across harmonics
    G = 1e-4 * 0.8 ** np.abs(ks) / (1 + 0.2j * (omega - 4 * np.pi) / (2 * np.pi)
                                    - ((omega - 4 * np.pi) / (2 * np.pi)) ** 2 / 4)
    h = HTF(np.arange(-N, N + 1), omega, G, T, np.ones(G.shape, bool))
    u = rng.standard_normal(int(440 * fs)) * 0.07
    t_new, y_new = timed(lambda: h.predict(u, fs=fs))
    # the same prediction by per-harmonic FFTs: a length the period does not divide
    length = htf_module.prediction_length
    htf_module.prediction_length = lambda n, per: int(2 ** np.ceil(np.log2(n)))
    try:
        t_old, y_old = timed(lambda: h.predict(u, fs=fs))
    finally:
        htf_module.prediction_length = length
    print(f"predict, 440 s at 1 kHz, n_h {2 * N + 1}: one FFT {t_new:.2f} s, per-harmonic "
          f"FFTs {t_old:.2f} s (ratio {t_old / t_new:.1f}); predictions differ by "
          f"{np.abs(y_new - y_old).max() / np.abs(y_old).max():.1e} of their peak (the "
          "FFT grids differ: G interpolated at other frequencies)")


if __name__ == "__main__":
    main()
