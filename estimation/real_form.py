"""The real form of complex unknowns and matrices: complex unknown ``j`` is ``(Re, Im)`` at
rows ``2j, 2j + 1``."""
from __future__ import annotations

import numpy as np


def real_form_into(out, M, pairs: bool):
    """Write the real form of the complex ``M`` into ``out`` (rows ``(Re, Im)`` per row of
    ``M``; with ``pairs`` the matrix form ``[[Re, -Im], [Im, Re]]`` per entry)."""
    if pairs:
        # rows (Re, -Im) and (Im, Re) per entry are conj(M) and j conj(M) seen as floats:
        # two contiguous copies instead of four strided ones
        c = np.conjugate(M, out=np.empty(M.shape, complex))  # C-ordered whatever M is
        out[0::2] = c.view(float)
        c *= 1j
        out[1::2] = c.view(float)
    else:
        out[0::2], out[1::2] = M.real, M.imag
    return out


def real_form_dense(M):
    """The real form ``[[Re, -Im], [Im, Re]]`` per entry of the dense complex ``M``."""
    return real_form_into(np.empty((2 * M.shape[0], 2 * M.shape[1])), M, True)
