"""The factor of the estimate's normal equations for one ``alpha``, with the Schur complement of
its dense columns, and the storage the next factor reuses: the estimate's memory tricks on
factors live here.

``K = A^H A + alpha D^T D`` is factored in band storage (:mod:`estimation.solvers`); the
dense columns ``Ac`` (free response, residues) join it through ``S = Kcc - Kgc^T K^-1 Kgc``.
A factor of another ``alpha`` takes over the band's storage of the one before, and the
Schur columns' array of the one before where it has the same shape: a fresh array of a
few hundred MB costs its page faults at each of GCV's factors.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg

from .solvers import BandedFactor, IndefiniteFactor, linear_solver

SCHUR_CUTOFF = 1e-9  # eigenvalues of an indefinite Schur complement left out, relative to its largest
# the most negative eigenvalue rounding leaves it, relative to its largest (seen: -1.3e-6;
# an input-noise correction larger than the input: -0.078)
SCHUR_ROUNDING = 1e-4


class Factorisation:
    """The factor of one ``alpha`` and its Schur complement, made when asked for.

    ``solver``, ``solver_options``, ``ridge``, ``allow_indefinite``: as
    :func:`~estimation.solvers.linear_solver` takes them. The problem's matrices come as
    callables to each call, not kept: the problem holds this object, and a reference back
    would keep a problem's arrays alive past its last use, until the cyclic collector ran.
    """

    def __init__(self, solver, solver_options, *, ridge: float, allow_indefinite: bool):
        self._solver, self._solver_options = solver, solver_options
        self._ridge, self._allow_indefinite = ridge, allow_indefinite
        self.alpha = None
        self._factor = None
        self._schur = None  # (left, right, S^-1) for _schur_columns
        self._schur_columns = None
        self._spare_columns = None
        self.indefinite_factors = 0  # factors made by LU: the corrected K was indefinite

    def factor(self, alpha: float, normal_band):
        """The :class:`~estimation.solvers.Factor` of ``alpha`` (made if the held one is of
        another ``alpha``, in that one's storage: a factor is valid until this is called
        with another alpha). ``normal_band``: ``(alpha, out) -> K`` in upper band storage,
        ``out`` storage to write it in or None."""
        key = float(alpha)
        if self._factor is None or self.alpha != key:
            spare = self._factor.release() if isinstance(self._factor, BandedFactor) else None
            self.drop_schur(self._schur_shape())
            self._factor = None  # the old memory goes before the new is made
            self._factor = linear_solver(lambda: normal_band(key, spare), self._solver,
                                         self._solver_options, ridge=self._ridge,
                                         allow_indefinite=self._allow_indefinite)
            self.alpha = key
            self.indefinite_factors += isinstance(self._factor, IndefiniteFactor)
        return self._factor

    def schur(self, alpha: float, normal_band, columns, coupling):
        """``(left, right, S^-1)`` of the dense ``columns`` (a
        :class:`~estimation.dense_columns.DenseColumns`) for ``alpha``: ``K^-1 Kgc = U^-1
        right`` and ``S = Kcc - left^T right``, ``coupling`` ``out -> Kgc`` (n_theta, 2 n_c;
        ``out`` storage of that shape or None). Kept for these columns and this ``alpha``;
        other columns' Schur complement is made anew (in the held one's storage where the
        shapes agree)."""
        F = self.factor(alpha, normal_band)
        if self._schur is not None and self._schur_columns is not columns:
            self.drop_schur((self._schur[1].shape[0], 2 * columns.n_c))
        if self._schur is None:
            Kgc, self._spare_columns = coupling(self._spare_columns), None
            right = F.forward(Kgc, overwrite=True)
            left = right if F.halves else Kgc
            self._schur = (left, right, schur_factor(columns.Kcc - left.T @ right,
                                                     semidefinite=not self._allow_indefinite))
            self._schur_columns = columns
        return self._schur

    def _schur_shape(self):
        return None if self._schur is None else self._schur[1].shape

    def drop_schur(self, keep_shape=None):
        """Forget the Schur complement; its columns' array is kept as
        storage for the next coupling where it has ``keep_shape`` (C-ordered)."""
        right = None if self._schur is None else self._schur[1]
        self._schur, self._schur_columns = None, None
        keep = right is not None and right.shape == keep_shape and right.flags.c_contiguous
        self._spare_columns = right if keep else None

    def clear(self):
        """Let the factor, the Schur complement and the spare storage go."""
        self._factor, self._schur, self._spare_columns = None, None, None
        self._schur_columns = None
        self.alpha = None


def schur_factor(S, semidefinite: bool = True):
    """A solver ``b -> S^-1 b`` for the Schur complement ``S`` of the dense columns.

    Cholesky with a relative ridge of 1e-12 of the mean diagonal, which keeps nearly
    collinear free-response columns from making ``S`` singular (it moves ``c`` by
    ~1e-12). Where rounding in ``Kcc - W^T W`` leaves ``S`` indefinite even so (``K``
    nearly singular along unknowns the data barely set, and columns that nearly repeat
    each other: residue columns 2 Hz outside the band, or 252 free-response and residue
    columns at n_h 57, which left an eigenvalue of -2.5e-7), the columns are collinear
    to working precision: the minimum-norm solution, with the eigenvalues below
    ``SCHUR_CUTOFF`` of the largest left out, splits the fit among them. A negative
    eigenvalue beyond ``SCHUR_ROUNDING`` of the largest is no rounding where the normal
    equations may be indefinite (``semidefinite`` False: an input-noise correction):
    LinAlgError. Where they are semi-definite by construction (``A^H A`` plus a penalty)
    it is rounding however large, and says how far it reaches: the eigenvalues below
    twice its size are left out too (a penalty 1e8 times the data's under a relative
    weight, on a design shaped to the noise: -5.6e-4 of the largest).
    """
    scale = np.trace(S) / len(S)
    try:
        f = scipy.linalg.cho_factor(S + 1e-12 * scale * np.eye(len(S)))
        return lambda b: scipy.linalg.cho_solve(f, b)
    except np.linalg.LinAlgError:
        pass
    w, V = np.linalg.eigh(S)
    cutoff = SCHUR_CUTOFF * w[-1]
    if w[0] < -SCHUR_ROUNDING * w[-1]:
        if not semidefinite:
            # not rounding: the normal equations are not positive semi-definite (an input
            # noise correction larger than the input)
            raise np.linalg.LinAlgError(f"the Schur complement has an eigenvalue {w[0]:.3g} "
                                        f"against a largest {w[-1]:.3g}")
        cutoff = -2 * w[0]
    keep = w > cutoff
    V, inv = V[:, keep], 1.0 / w[keep]
    return lambda b: V @ ((V.T @ b) * (inv if b.ndim == 1 else inv[:, None]))
