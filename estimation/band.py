"""Symmetric banded matrices in LAPACK's upper storage, built without a sparse product.

The estimator's normal matrix ``real_form(A^H A)`` has a bandwidth of a few
output bins of unknowns but, for many harmonics and a wide band, hundreds of
millions of entries inside it: a sparse ``A^H A`` (and its real form) costs
several times the band itself. Here it goes straight into band storage
``B[u + i - j, j] = K[i, j]`` (``i <= j <= i + u``), chunk by chunk of rows
whose columns lie close together, each chunk one dense product.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .band_kernels import gram_band_add, unfold_complex_band


def row_spans(A):
    """First and one-past-last column of each row of the CSR ``A`` (0, 0 for empty rows)."""
    nz = np.diff(A.indptr) > 0
    lo = np.zeros(A.shape[0], dtype=np.int64)
    hi = np.zeros(A.shape[0], dtype=np.int64)
    lo[nz] = A.indices[A.indptr[:-1][nz]]
    hi[nz] = A.indices[A.indptr[1:][nz] - 1] + 1
    return lo, hi, nz


def complex_gram_band(A) -> np.ndarray:
    """``A^H A`` (Hermitian) of the complex sparse ``A`` in upper band storage.

    In C where it is built (:func:`~estimation.band_kernels.gram_band_add`: every row's
    products, rows in order); else rows are taken in chunks whose first columns lie within
    half the widest row span of each other, each chunk adding ``D^H D`` of its dense block
    ``D`` (23k chunks for the n_h 31 estimate of ``benchmarks/bench_estimate.py``).
    """
    A = sp.csr_matrix(A)
    A.sum_duplicates()
    A.sort_indices()
    n = A.shape[1]
    lo, hi, nz = row_spans(A)
    rows = np.flatnonzero(nz)
    u = int(np.max(hi[rows] - lo[rows])) - 1 if rows.size else 0
    B = np.zeros((u + 1, n), complex, order="F")
    if not rows.size or gram_band_add(B, A):
        return B
    step = max(1, (u + 1) // 2)
    rows = rows[np.argsort(lo[rows] // step, kind="stable")]
    keys = lo[rows] // step
    S = A[rows]
    lo, hi = lo[rows], hi[rows]
    bounds = np.concatenate([[0], np.flatnonzero(np.diff(keys)) + 1, [len(rows)]])
    flat = B.reshape(-1, order="F")
    patterns = {}
    for a, b in zip(bounds[:-1], bounds[1:]):
        c0, c1 = int(lo[a:b].min()), int(hi[a:b].max())
        s = c1 - c0
        p0, p1 = S.indptr[a], S.indptr[b]
        D = np.zeros((b - a, s), complex)
        D[np.repeat(np.arange(b - a), np.diff(S.indptr[a:b + 1])), S.indices[p0:p1] - c0] = S.data[p0:p1]
        G = D.conj().T @ D
        if s not in patterns:
            i, j = np.nonzero(np.triu(np.ones((s, s), bool)) & ~np.triu(np.ones((s, s), bool), u + 1))
            patterns[s] = (i, j, i + j * u)
        i, j, offset = patterns[s]
        flat[u + c0 * (u + 1) + offset] += G[i, j]
    return B


def add_sparse(B, M, scale: float = 1.0):
    """``B += scale * triu(M)`` for a sparse ``M`` inside ``B``'s band (in place)."""
    u = B.shape[0] - 1
    c = sp.triu(M).tocoo()
    if c.nnz and np.max(c.col - c.row) > u:
        raise ValueError(f"a matrix of bandwidth {np.max(c.col - c.row)} does not fit a band of {u}")
    np.add.at(B, (u + c.row - c.col, c.col), scale * c.data)
    return B


def band_width(M) -> int:
    """The bandwidth ``max (j - i)`` over the non-zeros of the sparse symmetric ``M``."""
    c = sp.triu(M).tocoo()
    return int(np.max(c.col - c.row, initial=0))


class FoldedBand:
    """The band of ``P^T real_form(K) P``, kept as the Hermitian ``K``'s complex band ``Bc``.

    ``real_form`` interleaves ``[[Re, -Im], [Im, Re]]`` per entry, so the real
    band holds every complex entry twice: kept complex, it takes half the
    memory, and :meth:`write` unfolds it into a real band when one is needed.
    ``P`` is a selection (one signed ``1`` per row) that is the identity,
    shifted by ``d = P.shape[0] - P.shape[1]``, beyond its first ``n0`` rows
    (the estimator's symmetry map at bin 0). The corner it touches is folded
    densely once; the band is at least ``u_min`` wide.
    """

    def __init__(self, Bc, P, n0: int, u_min: int = 0):
        self.complex_band = Bc = np.asfortranarray(Bc, dtype=complex)
        uc = Bc.shape[0] - 1
        ur = 2 * uc + 1
        n_z, n_t = P.shape
        self.shift = d = n_z - n_t
        size = min(n0 + ur + 1, n_z)
        # the corner in real form, dense, then folded
        nc = -(-size // 2)
        Cc = np.zeros((nc, nc), complex)
        for k in range(min(uc, nc - 1) + 1):
            j = np.arange(k, nc)
            Cc[j - k, j] = Bc[uc - k, j]
        Cc = np.triu(Cc) + np.triu(Cc, 1).conj().T
        Cr = np.empty((2 * nc, 2 * nc))
        Cr[0::2, 0::2], Cr[0::2, 1::2] = Cc.real, -Cc.imag
        Cr[1::2, 0::2], Cr[1::2, 1::2] = Cc.imag, Cc.real
        Pc = sp.csr_matrix(P)[:size, :size - d].toarray()
        corner = Pc.T @ Cr[:size, :size] @ Pc
        i, j = np.nonzero(np.triu(corner))
        u = max(ur, int(np.max(j - i, initial=0)), int(u_min))
        self.top = u - ur
        self.shape = (u + 1, n_t)
        m = size - d
        self.head = np.zeros((u + 1, m))  # the band's first m columns, from the corner
        for k in range(min(u, m - 1) + 1):
            j = np.arange(k, m)
            self.head[u - k, j] = corner[j - k, j]

    def write(self, out):
        """The real band written into ``out`` (F-ordered, :attr:`shape`); returns ``out``."""
        unfold_complex_band(out, self.complex_band, self.top, self.shift)
        out[:, :self.head.shape[1]] = self.head
        return out

    def diagonal(self):
        """The real band's diagonal."""
        c = np.arange(self.head.shape[1], self.shape[1]) + self.shift
        return np.concatenate([self.head[-1], self.complex_band[-1, c // 2].real])


def folded_real_band(Bc, P, n0: int, u_min: int = 0) -> np.ndarray:
    """The band of ``P^T real_form(K) P`` (see :class:`FoldedBand`) as a real array."""
    F = FoldedBand(Bc, P, n0, u_min)
    return F.write(np.empty(F.shape, order="F"))


def band_to_sparse(B):
    """The symmetric sparse matrix (CSC) of the band ``B``."""
    u = B.shape[0] - 1
    n = B.shape[1]
    r, j = np.nonzero(B)
    i = j - (u - r)
    M = sp.csr_matrix((B[r, j], (i, j)), shape=(n, n))
    return (M + sp.triu(M, 1).T).tocsc()
