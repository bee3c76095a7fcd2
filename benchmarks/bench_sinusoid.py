"""Benchmark: the exact steady-state sinusoid prediction (``HTF.steady_sinusoid``).

Against the sum of SPEC 11's formula line by line (2 n_h complex
exponentials over the time axis), in the same run, on an HTF of the
built-in VHOP's n_h 81 size: 40 s at 1 kHz, as ``sinusoid_test`` judges.
Run by hand: ``python benchmarks/bench_sinusoid.py``.
"""
from vhop_cli import process_defaults

process_defaults()  # before numpy loads

import numpy as np  # noqa: E402

from estimation import HTF  # noqa: E402
from timing import best_of  # noqa: E402


def line_by_line(h, f_hz, t, amplitude):
    """The formula term by term: the method before Horner's rule."""
    w = 2 * np.pi * f_hz
    y = np.zeros(t.shape, complex)
    for k in h.harmonics:
        wk = k * h.omega_p
        y += (h.evaluate(int(k), np.array([w + wk]))[0] * np.exp(1j * (w + wk) * t)
              - h.evaluate(int(k), np.array([-w + wk]))[0] * np.exp(1j * (wk - w) * t))
    return (amplitude / 2j * y).real


def main():
    rng = np.random.default_rng(0)
    period, n_h = 0.33, 81
    f = np.arange(0.0, 30.0, 0.0024)
    G = (rng.standard_normal((n_h, len(f))) + 1j * rng.standard_normal((n_h, len(f)))) * 1e-4
    h = HTF(np.arange(n_h) - n_h // 2, 2 * np.pi * f, G, period)
    t = np.arange(0.0, 40.0, 1e-3)
    for f_hz in (0.2, 1.0, 3.7):
        t_old, y_old = best_of(lambda: line_by_line(h, f_hz, t, 0.1))
        t_new, y_new = best_of(lambda: h.steady_sinusoid(f_hz, t, amplitude=0.1))
        diff = np.abs(y_new - y_old).max() / np.abs(y_old).max()
        print(f"{f_hz:g} Hz, n_h {n_h}, {len(t)} samples: line by line {1e3 * t_old:.1f} ms, "
              f"Horner {1e3 * t_new:.1f} ms, ratio {t_old / t_new:.1f}; max difference {diff:.1e} of max |y|")


if __name__ == "__main__":
    main()
