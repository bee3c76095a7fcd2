"""The estimate's dense columns: the free response of transient windows (and their drift), then
the residues on the Floquet poles, beside the banded unknowns of ``Gt``.

A set of columns is a value: made once by
:meth:`~estimation.problem.HTFProblem.dense_columns`, never changed; residues mapped to fewer
unknowns (:mod:`estimation.factored_residues`) are a new set (:meth:`DenseColumns.mapped`).
The problem solves with the set it is given (:meth:`~estimation.problem.HTFProblem.use_columns`),
and its factorisation keys the Schur complement by the set, so a solve can never use the
Schur complement of other columns.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .real_form import real_form_dense

KEEP_COUPLING_BYTES = 2 ** 28  # Kgc of residue columns kept across factors up to this size


class DenseColumns:
    """One set of dense columns (scaled as the problem's ``A``).

    Parameters
    ----------
    free : scipy.sparse matrix, complex (n_rows, n_free)
        The free-response (and transient drift) columns.
    residue_blocks : list of (array of int, array of complex (n_on, n_poles))
        Per harmonic with residue columns: the value indices and ``d / (j w - p)`` there.
    A_columns : scipy.sparse csc matrix or None
        The problem's ``A`` by columns (needed only with residue blocks).
    poles : array of complex
        The free response's exponents (rad/s).
    residue_labels : array of int (n_res, 4)
        Per residue ``(k, exponent index, m, inside the band)``.
    residue_exponents : array of complex
        The Floquet exponents (rad/s, with their conjugates) of the residues.
    """

    def __init__(self, free, residue_blocks, A_columns, *, poles, residue_labels,
                 residue_exponents):
        self.free = free
        self.residue_blocks = tuple(residue_blocks)
        self.poles = np.asarray(poles, complex)
        self.residue_labels = np.asarray(residue_labels, int).reshape(-1, 4)
        self.residue_exponents = np.asarray(residue_exponents, complex)
        self.residue_map = None
        self.n_free = free.shape[1]
        self.n_res = sum(v.shape[1] for _, v in self.residue_blocks)
        n_rows = free.shape[0]
        if self.n_res:
            Ac = np.empty((n_rows, self.n_free + self.n_res), complex)
            Ac[:, :self.n_free] = free.toarray()
            c = self.n_free
            for idx, v in self.residue_blocks:
                Ac[:, c:c + v.shape[1]] = A_columns[:, idx] @ v
                c += v.shape[1]
            self.Ac, self.dense_coupling = Ac, True
        else:
            self.Ac = free
            # one transient window fills its columns: a dense product is twice as fast
            self.dense_coupling = free.nnz > 0.5 * n_rows * self.n_free
        self._set_gram()
        self.kept_coupling = None  # Kgc, where it is kept (see keep_coupling)

    def _set_gram(self):
        self.n_c = self.Ac.shape[1]
        self.Kcc = None
        if self.n_c:
            K = self.Ac.conj().T @ self.Ac
            self.Kcc = real_form_dense(K if isinstance(K, np.ndarray) else K.toarray())

    def mapped(self, T) -> "DenseColumns":
        """A new set whose residues are ``r = T p`` (``T`` complex, n_res x n_p), the ``p``
        the unknowns in place of the free residues (:mod:`estimation.factored_residues`)."""
        T = np.asarray(T, complex)
        if self.residue_map is not None or T.ndim != 2 or T.shape[0] != self.n_res:
            raise ValueError(f"a residue map must be ({self.n_res}, n) on free residues, not "
                             f"{T.shape}" + (" on mapped ones" if self.residue_map is not None else ""))
        out = object.__new__(DenseColumns)
        out.__dict__.update(self.__dict__)
        out.residue_map = T
        f = self.n_free
        out.Ac = np.concatenate([self.Ac[:, :f], self.Ac[:, f:] @ T], axis=1)
        out._set_gram()
        out.kept_coupling = None
        if self.kept_coupling is not None:  # the model is linear in p: Kgc maps through T's real form
            out.kept_coupling = np.concatenate([self.kept_coupling[:, :2 * f],
                                                self.kept_coupling[:, 2 * f:] @ real_form_dense(T)],
                                               axis=1)
        return out

    @property
    def n_residue_unknowns(self) -> int:
        """The residues' complex unknowns: ``n_res``, or the map's columns."""
        return self.n_res if self.residue_map is None else self.residue_map.shape[1]

    def residues(self, cr):
        """The complex residue coefficients (n_res[, n]) in the Schur unknowns ``cr``."""
        p = cr[2 * self.n_free::2] + 1j * cr[2 * self.n_free + 1::2]
        return p if self.residue_map is None else self.residue_map @ p

    def keep_coupling(self, Kgc):
        """Keep ``Kgc`` (a copy) for the next factors where it is of residue columns and at
        most ``KEEP_COUPLING_BYTES``: their product (a dense ``Ac``) costs 0.1-0.3 s a
        factor and GCV makes a dozen; other columns' is made afresh (381 MB for a
        30-minute record at n_h 41)."""
        if self.n_res and Kgc.nbytes <= KEEP_COUPLING_BYTES:
            self.kept_coupling = Kgc.copy()


def no_columns(n_rows: int) -> DenseColumns:
    """The empty set of ``n_rows`` rows."""
    return DenseColumns(sp.csr_matrix((n_rows, 0), dtype=complex), [], None, poles=[],
                        residue_labels=np.zeros((0, 4), int), residue_exponents=[])
