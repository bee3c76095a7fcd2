"""The estimate's normal equations for any ``alpha`` and penalty weight, in band storage.

``K(alpha) = A^H A + alpha D^T W D`` in the reduced real unknowns: the data's part is
assembled once (kept complex and folded, half the memory of its real band,
:class:`~estimation.band.FoldedBand`), the weighted penalty as its values and their flat
positions in the band; each ``alpha`` unfolds the one and adds the other.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .band import FoldedBand, band_to_sparse
from .band_kernels import scatter_add


class NormalEquations:
    """``K(alpha)`` from the data's band and a penalty (reduced real, sparse symmetric, within
    the band's width)."""

    def __init__(self, data_band: FoldedBand, penalty):
        self.data_band = data_band
        self._final_alpha = None
        self.set_penalty(penalty)

    @property
    def shape(self) -> tuple:
        """The band's storage shape ``(u + 1, n)``."""
        return self.data_band.shape

    def set_penalty(self, penalty):
        """Replace the penalty ``D^T W D`` (a new weight)."""
        self._check_kept("a new penalty")
        c = sp.triu(penalty).tocoo()
        c.sum_duplicates()
        # flat positions in the F-ordered band, ascending: one pass through memory
        u1 = self.data_band.shape[0]
        at = (u1 - 1 + c.row - c.col) + c.col.astype(np.int64) * u1
        order = np.argsort(at)
        # int32 where the band allows (a quarter of the pair's memory, kept through every solve)
        kind = np.int32 if u1 * self.data_band.shape[1] < 2 ** 31 else np.int64
        self._penalty_at = (at[order].astype(kind), c.data[order])

    def band(self, alpha: float, out=None) -> np.ndarray:
        """``K(alpha)`` in upper band storage: a new array, or written into ``out`` (an
        F-ordered array of the band's shape)."""
        self._check_kept(f"alpha={alpha:g}")
        if out is None or out.shape != self.data_band.shape or not out.flags.f_contiguous:
            out = np.empty(self.data_band.shape, order="F")
        at, v = self._penalty_at
        return scatter_add(self.data_band.write(out), at, v, alpha)

    def matrix(self, alpha: float):
        """``K(alpha)`` as a sparse matrix."""
        return band_to_sparse(self.band(alpha))

    def thin(self, alpha: float):
        """Let go of the data's band and the penalty (230 MB of a 2.2 GB peak on a 30-minute
        record at n_h 41) once the factor of ``alpha`` is the last one needed: another
        ``alpha`` or penalty is refused after this."""
        self._final_alpha = float(alpha)
        self.data_band = self._penalty_at = None

    def _check_kept(self, what: str):
        if self.data_band is None:
            raise RuntimeError(f"this problem kept only the factor of alpha={self._final_alpha:g} "
                               f"(keep_only_factor); {what} needs a new problem")
