"""The compiled routines of ``band_solve.c`` on band storage, with numpy where they cannot be built.

The triangular solves that use the same library are in :mod:`estimation.solvers`.
"""
from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

from clibrary import load

SOURCE = Path(__file__).with_name("band_solve.c")
_DOUBLE = ctypes.POINTER(ctypes.c_double)


def band_library():
    """The library of ``band_solve.c`` (ctypes), or None where it cannot be built."""
    return load(SOURCE, "the estimator's compiled band routines (band_solve.c)",
                "LAPACK's tbtrs and numpy are used (same results to rounding, 3-7 times slower)")


def scatter_add(B, at, values, alpha: float):
    """``B.flat[at] += alpha * values`` for the F-ordered band ``B`` and distinct flat
    positions ``at`` (integers, passed to C as int64), in place; in C where it is built
    (numpy's fancy indexing takes 30 ns an entry, 0.09 s for the 3M entries of an n_h 81
    penalty)."""
    flat = B.reshape(-1, order="F")
    at = np.ascontiguousarray(at, dtype=np.int64)
    values = np.ascontiguousarray(values, dtype=float)
    if at.size and (at.min() < 0 or at.max() >= flat.size):
        raise ValueError(f"positions {at.min()}..{at.max()} outside a band of {flat.size} entries")
    lib = band_library()
    if lib is None or not flat.flags.c_contiguous:
        flat[at] += alpha * values
        return B
    fn = lib.band_scatter_add
    fn.restype = None
    fn.argtypes = [_DOUBLE, ctypes.POINTER(ctypes.c_longlong), _DOUBLE, ctypes.c_double,
                   ctypes.c_longlong]
    fn(flat.ctypes.data_as(_DOUBLE), at.ctypes.data_as(ctypes.POINTER(ctypes.c_longlong)),
       values.ctypes.data_as(_DOUBLE), float(alpha), at.size)
    return B


def unfold_complex_band(out, Bc, top: int, d: int):
    """Write into ``out`` ((u + 1, n_t), F-ordered) the real band of the Hermitian matrix
    whose complex upper band is ``Bc`` ((uc + 1, n_c), F-ordered): real column ``q + d``
    is part ``(q + d) % 2`` of complex column ``(q + d) // 2``, its entries ``[[Re, -Im],
    [Im, Re]]`` in rows ``top..u`` (``u = top + 2 uc + 1``), 0 above. In C where it is
    built (a 41 x 1.04M band: 43 ms against 187 ms for numpy's strided copies)."""
    u, n_t = out.shape[0] - 1, out.shape[1]
    uc, n_c = Bc.shape[0] - 1, Bc.shape[1]
    if u != top + 2 * uc + 1 or top < 0 or d < 0 or n_t + d > 2 * n_c:
        raise ValueError(f"a real band of {u + 1} x {n_t} (top {top}, shift {d}) does not "
                         f"hold a complex band of {uc + 1} x {n_c}")
    if not (out.flags.f_contiguous and out.dtype == float and Bc.flags.f_contiguous
            and Bc.dtype == complex):
        raise ValueError("unfold_complex_band takes F-ordered float out and complex Bc")
    lib = band_library()
    if lib is None:
        out[:top + 1] = 0.0
        e0 = d % 2  # first column of out that is a real part (even real column)
        for q0, part in ((e0, "re"), (1 - e0, "im")):
            j0 = (q0 + d) // 2
            cols = out[:, q0::2]
            src = Bc[:, j0:j0 + cols.shape[1]]
            if part == "re":
                cols[top + 1::2] = src.real
                cols[top + 2::2] = src.imag[:-1]
            else:
                np.negative(src.imag, out=cols[top::2])
                cols[top + 1::2] = src.real
        return out
    fn = lib.band_unfold
    fn.restype = None
    fn.argtypes = [_DOUBLE, _DOUBLE, ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_longlong,
                   ctypes.c_longlong]
    fn(out.ctypes.data_as(_DOUBLE), Bc.ctypes.data_as(_DOUBLE), u, uc, int(top), n_t, int(d))
    return out


def gram_band_add(B, A) -> bool:
    """``B += A^H A`` for the complex CSR ``A`` (sorted indices, no duplicates) into its
    complex upper band ``B`` ((u + 1, n), F-ordered), in C; False (``B`` untouched) where
    the library cannot be built. A row wider than the band is refused."""
    lib = band_library()
    if lib is None or A.shape[1] >= 2 ** 31:  # column indices go to C as int32
        return False
    if not (B.flags.f_contiguous and B.dtype == complex and A.dtype == complex
            and A.has_sorted_indices and B.shape[1] == A.shape[1]):
        raise ValueError("gram_band_add takes an F-ordered complex band of A's columns and a "
                         "complex CSR A with sorted indices")
    indptr = np.ascontiguousarray(A.indptr, dtype=np.int64)
    indices = np.ascontiguousarray(A.indices, dtype=np.int32)
    data = np.ascontiguousarray(A.data)
    fn = lib.gram_band
    fn.restype = ctypes.c_int
    fn.argtypes = [ctypes.c_longlong, ctypes.POINTER(ctypes.c_longlong),
                   ctypes.POINTER(ctypes.c_int), _DOUBLE, ctypes.c_int, _DOUBLE]
    if fn(A.shape[0], indptr.ctypes.data_as(ctypes.POINTER(ctypes.c_longlong)),
          indices.ctypes.data_as(ctypes.POINTER(ctypes.c_int)), data.ctypes.data_as(_DOUBLE),
          B.shape[0] - 1, B.ctypes.data_as(_DOUBLE)):
        raise ValueError(f"a row of A spans more than the band's {B.shape[0]} columns")
    return True
