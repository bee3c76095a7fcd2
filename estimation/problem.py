"""The estimate's least-squares problem: spectra, unknowns, penalty and normal equations."""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .band import FoldedBand, add_sparse, band_width, complex_gram_band
from .drift import TRANSIENT_HARMONICS_MAX, transient_drift_columns
from .floquet import peak_prior
from .record import RecordError
from .smoothing import moving_average
from .dense_columns import DenseColumns, no_columns
from .factorisation import Factorisation
from .normal_equations import NormalEquations
from .real_form import real_form_into
from .solvers import Solver, check_solver
from .spectra import (DC, DETECTION, DRIFT, EVEN, FIT, LINE_FLOOR, OUT_OF_BAND, TRUNCATED, UNREACHED,
                      Window, input_lines, line_reach, modulated_spectra, record_windows)

NOISE_SMOOTH_HZ = 0.5  # smoothing of the residual power for the noise level
RIDGE = 1e-10  # of the largest data weight on the diagonal
COLUMN_BLOCK = 2  # columns of the n_unknowns-long complex temporaries made at a time
ROW_BLOCK = 65536  # rows of a tall product done at a time (temporaries of a few MB)
MIN_SEGMENT_LINES = 4  # lines a stretch of unknowns needs in a steady-state design
RESIDUE_MARGIN_HZ = 1.0  # poles this far outside a harmonic's band still get a residue column


class HTFProblem:
    """The spectra, the unknown set and the normal equations of one estimate.

    Parameters
    ----------
    records : list of Record
        Same period and sample rate (see :func:`check_same_system`).
    n_harmonics : int
        ``n_h`` (odd).
    band_hz : float
        Input band (Hz) of the unknowns.
    windows : None, int or list of (start_s, stop_s)
        Applied to every record (see :func:`estimate_htf`).
    peak_exponents : array_like of complex, optional
        Floquet exponents (rad/s) for the peak prior; None: ``d = 1``.
    input_noise_variance : float
        Mean ``|DFT(u)|^2`` of white noise on the input; its expected
        contribution to the normal matrix is taken off (errors in variables).
    solver, solver_options
        The linear solver of the normal equations and its options (see
        :func:`~estimation.solvers.linear_solver`).
    wide_band_hz, wide_output_hz : float, optional
        Besides ``band_hz`` for every harmonic, unknowns at input
        frequencies up to ``wide_band_hz`` (Hz) where their output frequency
        is at most ``wide_output_hz`` (Hz).
    grid_step : int
        The unknowns are ``Gt_k`` at every ``grid_step``-th bin of the
        finest grid (the *nodes*), cubic between them (:meth:`values`); ``G =
        Gt / d`` is reported on the finest grid (see :meth:`to_grid`).
    drift : bool or int
        A transient window's slow drift as columns beside the response
        (:func:`~estimation.drift.transient_drift_columns`): False none; True the trend
        and every orbit harmonic within the fitted output band (at most
        ``TRANSIENT_HARMONICS_MAX``); an int ``n`` the trend and at most ``n`` harmonics.
    """

    def __init__(self, records, n_harmonics: int, band_hz: float, windows=None, *,
                 peak_exponents=None, input_noise_variance: float = 0.0,
                 solver: Solver = "banded", solver_options: dict | None = None,
                 wide_band_hz: float | None = None, wide_output_hz: float | None = None,
                 grid_step: int = 1, drift: bool | int = False):
        self.solver, self.solver_options = solver, check_solver(solver, solver_options)
        check_grid_step(grid_step)
        self.grid_step = c = int(grid_step)
        wide_output_hz = check_wide_band(band_hz, wide_band_hz, wide_output_hz)
        records = list(records)
        gapped = [i for i, r in enumerate(records) if r.missing is not None]
        if gapped:
            raise RecordError(f"record {gapped[0]} drops {records[gapped[0]].n_missing} samples: "
                              "estimate_htf takes them as unknowns; a problem needs whole records")
        rec0 = records[0]
        self.period = rec0.period
        self.fs = rec0.fs
        N = (n_harmonics - 1) // 2
        self.harmonics = np.arange(-N, N + 1)
        wp = 2 * np.pi / self.period
        spans = []
        for i_rec, rec in enumerate(records):
            wins, steady = record_windows(rec, windows)
            owners = rec.steady.realisations if steady else None
            if owners is None or len(owners) != len(wins):
                owners = range(len(wins))
            spans += [(rec, a, b, steady, (i_rec, int(o))) for (a, b), o in zip(wins, owners)]
        L_max = max(b - a for _, a, b, _, _ in spans)
        self.df_hz = self.fs / L_max
        f_top = N / self.period + band_hz
        if wide_band_hz is not None:
            f_top = max(f_top, min(wide_output_hz, N / self.period + wide_band_hz))
        n_bins = int(np.floor(f_top / self.df_hz)) + 2
        self.omega = 2 * np.pi * self.df_hz * np.arange(n_bins)
        nu = np.abs(self.omega[None, :] - self.harmonics[:, None] * wp)
        self.active = nu <= 2 * np.pi * band_hz
        if wide_band_hz is not None:
            self.active |= (nu <= 2 * np.pi * wide_band_hz) & (self.omega[None, :] <= 2 * np.pi * wide_output_hz)
        self.windows = []
        self.detection_lines = True
        for rec, a, b, steady, group in spans:
            L = b - a
            df = self.fs / L
            m = int(np.floor(f_top / df)) + 1
            U = modulated_spectra(rec.u[a:b], rec.t[a:b], self.harmonics, wp, m)
            x = np.arange(m) * (df / self.df_hz)
            j = np.floor(x + 1e-9).astype(np.int64)
            frac = x - j
            frac[frac < 1e-9] = 0.0
            excited, noise_rows = np.ones(m, bool), np.zeros(m, bool)
            kind = reach = None
            Yw = np.fft.fft(rec.y[a:b])
            if steady:
                # periodic input in steady state: only lines that carry input through some
                # harmonic are fitted; the others measure noise and distortion
                P = np.abs(U) ** 2
                excited = np.any(input_lines(P), axis=0)
                unfit = np.zeros(m, bool)
                bad = np.asarray(rec.steady.unfit_lines, dtype=np.int64)
                unfit[bad[bad < m]] = True
                odd_design_lines = excited.copy()  # the design's parity, before any is left out
                excited &= ~unfit
                U[:, ~excited] = 0
                odd = np.arange(m) % 2 == 1
                odd_design = not np.any(odd_design_lines & ~odd)
                reach = line_reach(rec.u[a:b], int(round(L / (self.period * self.fs))), m)
                reached = reach != UNREACHED
                kind = np.where(excited, FIT, np.where(reached, TRUNCATED,
                                np.where(odd | (not odd_design), DETECTION, EVEN)))
                kind[0] = DC
                kind[unfit] = DRIFT
                noise_rows = kind == DETECTION
                if not noise_rows.any():
                    # no detection lines in the design: the unexcited odd lines (those
                    # only harmonics beyond the model reach) stand in for them
                    self.detection_lines = False
                    noise_rows = ~excited & ~unfit & (odd if odd_design else True)
                    noise_rows[0] = False
            self.windows.append(Window(U, Yw[:m], j, frac, L, steady, excited, noise_rows,
                                       kind, reach, group, float(rec.t[a])))
            if drift is not False and not steady:
                # a slow drift of the sensor and of the orbit, fitted with the response
                # (estimation.drift: the steady windows' is taken off beforehand)
                n_orbit = min(TRANSIENT_HARMONICS_MAX, int(np.floor(self.omega[-1] / wp)))
                if drift is not True:  # the harmonics the record's drift was found to hold
                    n_orbit = min(n_orbit, int(drift))
                self.windows[-1].drift = transient_drift_columns(rec.t[a:b], self.period, m, n_orbit)
        self._drop_unmeasured_segments()
        self._unfit_out_of_band_lines()
        self.fine_index = bin_major_index(self.active)
        self.n_values = int(self.active.sum())
        # node q of harmonic k exists when a bin of k lies within c bins of it
        n_nodes = -(-(n_bins - 1) // c) + 1
        padded = np.zeros((len(self.harmonics), (n_nodes + 1) * c), bool)
        padded[:, c - 1:c - 1 + n_bins] = self.active
        near = np.cumsum(np.pad(padded, ((0, 0), (1, 0))), axis=1)
        q = np.arange(n_nodes) * c
        self.node_active = (near[:, q + 2 * c - 1] - near[:, q]) > 0
        self.node_df_hz = c * self.df_hz
        # on every bin the nodes are the bins: one index (n_h x n_bins int32) serves both
        self.index = self.fine_index if c == 1 else bin_major_index(self.node_active)
        self.n_unknowns = int(self.node_active.sum())
        self.interpolation = None if c == 1 else self._interpolation()
        self.n_windows = len(self.windows)
        self.window_s = L_max / self.fs
        self.n_rows = sum(len(w.Y) for w in self.windows)
        self.fit_rows = np.concatenate([w.excited for w in self.windows])
        self.noise_rows = np.concatenate([w.noise_rows for w in self.windows])
        self.steady_rows = np.concatenate([np.full(len(w.Y), w.steady) for w in self.windows])
        self.prior = (np.ones(n_bins, complex) if peak_exponents is None
                      else peak_prior(self.omega, peak_exponents))
        self.input_noise_variance = float(input_noise_variance)
        self.A, A_noise = self._design(noise_design=bool(input_noise_variance))
        if self.interpolation is not None:
            self.A = (self.A @ self.interpolation).tocsr()
            A_noise = None if A_noise is None else (A_noise @ self.interpolation).tocsr()
        if self.A.nnz == 0:
            raise RecordError("the input has no energy in the band asked for")
        self.AH = self.A.conj().T.tocsr()  # A^H, kept: every right-hand side needs it
        self.P = self._symmetry_map()
        self._weight = None
        penalty = self._curvature()
        Bc = complex_gram_band(self.A)
        if input_noise_variance:
            add_sparse(Bc, (A_noise.conj().T @ A_noise).tocsr(), -input_noise_variance * self.norm)
        # the symmetry map folds the unknowns of bin 0, the first n0 in bin-major order;
        # the band is wide enough for the penalty too (its pattern is the weights')
        n0 = 2 * int(np.sum(self.index[:, 0] >= 0))
        # (n0, d, the corner of P): P is the identity shifted by d past its first n0 rows
        d = self.P.shape[0] - self.P.shape[1]
        self._corner = (n0, d, self.P[:n0, :n0 - d].toarray())
        data_band = FoldedBand(Bc, self.P, n0, band_width(penalty))
        del Bc
        # where the normal matrix is singular (unknowns that the lines leave free and the
        # penalty too: a linear trend over fewer than two lines), a ridge of 1e-10 of the
        # largest data weight sends them to 0
        self.ridge = RIDGE * float(np.max(data_band.diagonal()))
        # only the input-noise correction (a subtraction) can make K indefinite
        self.factors = Factorisation(self.solver, self.solver_options, ridge=self.ridge,
                                     allow_indefinite=self.input_noise_variance > 0)
        self.normal = NormalEquations(data_band, penalty)
        del penalty, data_band
        self.Ys = np.concatenate([w.Y for w in self.windows]) * np.sqrt(self.norm)
        for w in self.windows:
            if not w.steady:
                w.U = None  # held by A now (80 MB at 30 minutes, n_h 41); steady ones are read on
        self._A_columns = None
        # a transient window's drift is fitted in every solve, the first (no free response
        # yet: the multiplier's first guess reads the residual's peak, which an unfitted
        # drift takes: a 1 % sag's at an orbit harmonic gave a multiplier 0.03, truth
        # -0.06+0.83j) as the others
        has_drift = any(w.drift is not None for w in self.windows)
        self.columns = self.dense_columns(None) if has_drift else no_columns(self.n_rows)

    def _drop_unmeasured_segments(self):
        """Leave out the stretches of a harmonic's unknowns that fewer than
        ``MIN_SEGMENT_LINES`` lines of a steady-state design reach (the wide band's ends):
        the penalty alone cannot place them."""
        if not self.windows or not all(w.steady for w in self.windows):
            return
        measured = np.zeros(self.active.shape, bool)
        for w in self.windows:
            P = np.abs(w.U) ** 2
            has = P > LINE_FLOOR * P.max()  # U is 0 off the lines: no median needed
            measured[:, w.j[w.j < measured.shape[1]]] |= has[:, w.j < measured.shape[1]]
        for i in range(len(self.harmonics)):
            edges = np.diff(np.concatenate([[0], self.active[i].astype(np.int8), [0]]))
            for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
                if measured[i, a:b].sum() < MIN_SEGMENT_LINES:
                    self.active[i, a:b] = False

    def _unfit_out_of_band_lines(self):
        """Lines of a steady window that the model's harmonics reach only through
        unknowns outside the band (a wide band's dropped ends) are not fitted: the model
        predicts 0 there, so their output is a residual no ``alpha`` can fit, which
        generalised cross-validation would take for noise (on the 80 Hz VHOP design, 3875
        such lines held 97 % of the residual and GCV smoothed 10^5 times too much)."""
        n_g = self.active.shape[1]
        for w in self.windows:
            if not w.steady:
                continue
            P = np.abs(w.U) ** 2
            on = np.zeros(P.shape, bool)
            for a, coef in ((0, 1 - w.frac), (1, w.frac)):
                jj = w.j + a
                ok = (coef > 0) & (jj < n_g)
                on[:, ok] |= self.active[:, jj[ok]]
            out = w.excited & ~np.any(on & (P > LINE_FLOOR * P.max()), axis=0)
            w.excited[out] = False
            w.kind[out] = OUT_OF_BAND

    def window_reads(self, w):
        """How window ``w``'s bins read the grid values: per harmonic ``i`` and
        interpolation end, ``(i, sel, idx, coef, c)``: the bins ``sel`` (bool, m) that
        read value ``idx``, with weight ``coef`` and ``c = coef / prior`` (the
        coefficient of that harmonic's input value on ``Gt``)."""
        n_g = len(self.omega)
        for a, coef in ((0, 1 - w.frac), (1, w.frac)):
            jj = w.j + a
            ok = (coef > 0) & (jj < n_g)
            if not ok.any():
                continue
            for i in range(len(self.harmonics)):
                idx = np.where(ok, self.fine_index[i, np.minimum(jj, n_g - 1)], -1)
                sel = idx >= 0
                yield i, sel, idx[sel], coef[sel], coef[sel] / self.prior[jj[sel]]

    def _design(self, noise_design: bool = False):
        """Complex sparse ``A`` (window bins x grid values), scaled by ``sqrt(1/(R s))``.

        With ``noise_design`` also ``A_noise`` (else None): the same with every
        input value replaced by ``sqrt(L)`` (the window's DFT length) and one
        row per bin and harmonic, so that ``s_u^2 A_noise^H A_noise`` is the
        expected part of ``A^H A`` that white input noise of variance ``s_u^2``
        per sample adds: within one output bin, the harmonics' input values
        are different input bins, whose noise is independent.
        """
        rows, cols, vals, ones, raw, noise_rows = [], [], [], [], [], []
        n_h = len(self.harmonics)
        offset = 0
        for w in self.windows:
            m = np.arange(len(w.Y))
            for i, sel, idx, coef, c in self.window_reads(w):
                rows.append(offset + m[sel])
                cols.append(idx)
                vals.append(w.U[i, sel] * c)
                ones.append(c * np.sqrt(w.L))
                noise_rows.append((offset + m[sel]) * n_h + i)
                raw.append(w.U[i, sel] * coef)
            offset += len(w.Y)
        rows, cols = np.concatenate(rows), np.concatenate(cols)
        vals, ones = np.concatenate(vals), np.concatenate(ones)
        shape = (self.n_rows, self.n_values)
        scale = float(np.mean(np.abs(np.concatenate(raw)) ** 2))
        if scale == 0:
            raise RecordError("the input has no energy in the band asked for")
        self.norm = 1.0 / (self.n_windows * scale)
        r = np.sqrt(self.norm)
        A = sp.csr_matrix((vals * r, (rows, cols)), shape=shape)
        A_noise = (sp.csr_matrix((ones, (np.concatenate(noise_rows), cols)),
                                 shape=(self.n_rows * n_h, self.n_values))
                   if noise_design else None)
        return A, A_noise

    def use_columns(self, columns: DenseColumns):
        """Solve with the dense columns ``columns`` (made by :meth:`dense_columns`, or
        :meth:`DenseColumns.mapped` of such) from now on; the factor of ``alpha`` stays, the
        Schur complement is the new columns' (the factorisation keys it by them)."""
        if not isinstance(columns, DenseColumns) or columns.free.shape[0] != self.n_rows:
            raise ValueError(f"columns must be DenseColumns of {self.n_rows} rows, not {columns!r}")
        self.columns = columns

    # the current columns' sizes and labels, read-only
    n_free = property(lambda self: self.columns.n_free)
    n_res = property(lambda self: self.columns.n_res)
    n_c = property(lambda self: self.columns.n_c)
    Ac = property(lambda self: self.columns.Ac)
    Kcc = property(lambda self: self.columns.Kcc)
    poles = property(lambda self: self.columns.poles)

    def dense_columns(self, transient_poles=None, residue_exponents=None) -> DenseColumns:
        """The free-response columns on ``transient_poles`` (rad/s; None: none) and free
        residue columns on the Floquet poles of ``residue_exponents`` (see
        :meth:`residue_poles`; None: none), as a new :class:`DenseColumns`.

        Every ``G_k`` shares the poles ``lambda + j m wp`` of the orbit's Floquet
        exponents, with a residue per ``(k, m)`` (SPEC 11). Each pole of each harmonic
        adds one unpenalised column ``r / (j w - p)`` to ``G_k``, so the penalty acts on
        the rest alone, which is smooth without the poles and takes a larger ``alpha``
        (440 s VHOP multisine at SNR 12.5: alpha 1e-3 -> 1). In ``Gt = d G`` the column
        is ``d(w) / (j w - p)``, bounded since ``d`` has a zero at the pole. The residues
        are eliminated with the free response by the Schur complement; they need
        ``grid_step`` 1. At ``w = 0`` their part is not tied by ``G_-k = conj(G_k)``
        as the grid's unknowns are (one bin of thousands).
        """
        free, poles = self._free_columns(transient_poles)
        blocks, labels, exponents = self._residue_blocks(residue_exponents)
        if blocks and self._A_columns is None:
            self._A_columns = self.A.tocsc()  # column slices per harmonic
        return DenseColumns(free, blocks, self._A_columns, poles=poles, residue_labels=labels,
                            residue_exponents=exponents)

    def _free_columns(self, transient_poles):
        """The free-response columns (sparse, n_rows x n_p per transient window), then
        the drift's (:func:`~estimation.drift.transient_drift_columns`) where the problem
        has them."""
        # Free response of each window, sum_p c_{r,p} exp(p t): its DFT on the
        # window grid in closed form (a geometric sum; exp(-j w_m L dt) = 1).
        poles = np.zeros(0, complex) if transient_poles is None else np.asarray(transient_poles, complex)
        # Poles far outside the grid give nearly collinear, smooth columns:
        # keep those within 1 Hz of [0, f_top] (the conjugate relaxation covers
        # the mirror images, since only w >= 0 is fitted).
        margin = 2 * np.pi * 1.0
        poles = poles[(poles.imag >= -margin) & (poles.imag <= self.omega[-1] + margin)]
        dt = 1.0 / self.fs
        n_p = len(poles)
        col, offset = 0, 0
        rows, cols, vals = [], [], []
        for w in self.windows:
            m = len(w.Y)
            blocks = []
            if n_p and not w.steady:
                om = 2 * np.pi * self.fs / w.L * np.arange(m)
                blocks.append((1 - np.exp(poles * w.L * dt))[:, None] / (
                    1 - np.exp((poles[:, None] - 1j * om[None, :]) * dt)))
            if w.drift is not None:
                blocks.append(w.drift)
            for Phi in blocks:
                rr, cc = np.meshgrid(offset + np.arange(m), col + np.arange(len(Phi)), indexing="ij")
                rows.append(rr.ravel())
                cols.append(cc.ravel())
                vals.append(Phi.T.ravel())
                col += len(Phi)
            offset += m
        free = (sp.csr_matrix((np.concatenate(vals) * np.sqrt(self.norm),
                               (np.concatenate(rows), np.concatenate(cols))),
                              shape=(self.n_rows, col))
                if col else sp.csr_matrix((self.n_rows, 0), dtype=complex))
        return free, poles

    def residue_poles(self, exponents) -> list:
        """The poles (rad/s) of each harmonic's residue columns for the Floquet
        exponents ``exponents`` (rad/s; with their conjugates): ``lambda + j m wp``
        whose output frequency lies within ``RESIDUE_MARGIN_HZ`` of the harmonic's
        band (and of ``w >= 0``), one array per harmonic."""
        lam = np.atleast_1d(np.asarray(exponents, complex))
        lam = np.unique(np.round(np.concatenate([lam, np.conj(lam)]), 12))
        wp = 2 * np.pi / self.period
        margin = 2 * np.pi * RESIDUE_MARGIN_HZ
        out = []
        for i in range(len(self.harmonics)):
            on = np.flatnonzero(self.active[i])
            if not len(on):
                out.append(np.zeros(0, complex))
                continue
            lo, hi = max(self.omega[on[0]], 0.0) - margin, self.omega[on[-1]] + margin
            p = [lam_i + 1j * m * wp for lam_i in lam
                 for m in range(int(np.ceil((lo - lam_i.imag) / wp)),
                                int(np.floor((hi - lam_i.imag) / wp)) + 1)]
            out.append(np.array(p, complex))
        return out

    def _residue_blocks(self, exponents):
        """``(blocks, labels, exponents)``: per harmonic with residue columns ``(value indices,
        values (n_on, n_poles))``; per column ``(k, exponent index, m, inside the band)``; the
        exponents with their conjugates."""
        if exponents is None:
            return [], np.zeros((0, 4), int), np.zeros(0, complex)
        if self.grid_step != 1:
            raise ValueError(f"residue columns need grid_step 1, not {self.grid_step}")
        lam = np.atleast_1d(np.asarray(exponents, complex))
        lam = np.unique(np.round(np.concatenate([lam, np.conj(lam)]), 12))  # as residue_poles
        wp = 2 * np.pi / self.period
        blocks, labels = [], []
        for i, poles in enumerate(self.residue_poles(exponents)):
            if len(poles):
                on = np.flatnonzero(self.active[i])
                blocks.append((self.fine_index[i, on],
                               self.prior[on, None] / (1j * self.omega[on, None] - poles[None, :])))
                shift = (poles[:, None] - lam[None, :]) / (1j * wp)  # m where the exponent fits
                e = np.argmin(np.abs(shift - np.round(shift.real)), axis=1)
                inside = (poles.imag >= self.omega[on[0]]) & (poles.imag <= self.omega[on[-1]])
                labels += [(int(self.harmonics[i]), int(ee), int(round(shift[j, ee].real)), int(ins))
                           for j, (ee, ins) in enumerate(zip(e, inside))]
        return blocks, np.array(labels, int).reshape(-1, 4), lam

    def residues(self, cr):
        """The complex residue coefficients (n_res[, n]) in the Schur unknowns ``cr``."""
        return self.columns.residues(cr)

    def residue_covariance(self, alpha: float):
        """The covariance of the residues' (Re, Im) pairs (2 n_res, 2 n_res) in the estimate
        with ``alpha``, under white bin noise of unit variance: the residues' block of the
        inverse Schur complement."""
        f = 2 * self.n_free
        return self.schur(alpha)[2](np.eye(2 * self.n_c)[:, f:])[f:]

    def coupling(self, out=None, columns: DenseColumns | None = None):
        """``Kgc``, the reduced real ``A^H Ac`` (n_theta, 2 n_c) of ``columns`` (default: the
        current ones), a new array or written into ``out`` (of that shape, C-ordered); made
        for each factor unless the columns keep it (:meth:`DenseColumns.keep_coupling`)."""
        columns = self.columns if columns is None else columns
        kept = columns.kept_coupling
        if kept is not None:
            if out is None or out.shape != kept.shape:
                return kept.copy()
            out[...] = kept
            return out
        out = self._coupling(columns, out)
        columns.keep_coupling(out)
        return out

    def _coupling(self, columns, out=None):
        dense = columns.dense_coupling
        Ac = columns.Ac.toarray() if dense and sp.issparse(columns.Ac) else columns.Ac

        def product(rows):
            M = self.AH[rows] @ Ac
            return M if dense else M.toarray()

        n0, d, Pc = self._corner
        h = n0 // 2
        shape = (self.P.shape[1], 2 * columns.n_c)
        if out is None or out.shape != shape or not out.flags.c_contiguous:
            out = np.empty(shape)
        corner = real_form_into(np.empty((n0, 2 * columns.n_c)), product(slice(0, h)), True)
        out[:n0 - d] = Pc.T @ corner
        # beyond the corner P is a shifted identity: the complex product a block of rows
        # at a time, its real form written in place
        for a in range(h, self.n_unknowns, ROW_BLOCK):
            b = min(a + ROW_BLOCK, self.n_unknowns)
            real_form_into(out[n0 - d + 2 * (a - h):n0 - d + 2 * (b - h)], product(slice(a, b)), True)
        return out

    # Real form: complex unknown j is (Re, Im) at rows 2j, 2j+1.
    def _symmetry_map(self):
        """``z = P theta``: at w = 0, ``G_-k = conj(G_k)`` and ``G_0`` is real."""
        n_h = len(self.harmonics)
        c = n_h // 2
        idx0 = self.index[:, 0]
        free = np.ones(2 * self.n_unknowns, dtype=bool)
        mirror = {}
        for i in range(n_h):
            if idx0[i] < 0:
                continue
            if i < c:  # k < 0: the mirror of k > 0
                free[2 * idx0[i]] = free[2 * idx0[i] + 1] = False
                mirror[2 * idx0[i]] = (2 * idx0[n_h - 1 - i], 1.0)
                mirror[2 * idx0[i] + 1] = (2 * idx0[n_h - 1 - i] + 1, -1.0)
            elif i == c:
                free[2 * idx0[i] + 1] = False
        theta_of = -np.ones(2 * self.n_unknowns, dtype=np.int64)
        theta_of[free] = np.arange(int(free.sum()))
        z = np.flatnonzero(free)
        rows = [z] + [[zr] for zr in mirror]
        cols = [theta_of[z]] + [[theta_of[src]] for src, _ in mirror.values()]
        vals = [np.ones(len(z))] + [[sign] for _, sign in mirror.values()]
        return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                             shape=(2 * self.n_unknowns, int(free.sum())))

    def set_penalty_weight(self, weight=None):
        """Weight the curvature penalty per harmonic and node (``weight`` (n_h, n_nodes) > 0;
        kept at the unknowns' nodes only: a ninth of the grid at n_h 81)."""
        if weight is not None:
            kept = np.empty(self.n_unknowns)
            kept[self.index[self.node_active]] = np.asarray(weight, dtype=float)[self.node_active]
            weight = kept
        self._weight = weight
        self.factors.clear()  # the factors' memory goes before the penalty's
        self.normal.set_penalty(self._curvature())

    def keep_only_factor(self, alpha: float):
        """Make the factor of ``alpha`` and let go of what only another ``alpha``'s factor
        needs: the data's band and the penalty's positions in it (230 MB of a 2.2 GB peak
        on a 30-minute record at n_h 41). Solves with ``alpha`` go on; a factor of any other
        ``alpha`` (or a new penalty weight) is refused after this."""
        self.factor(alpha)
        self.normal.thin(alpha)

    def release_factor(self):
        """Let the factor and the Schur complement's columns go (the band and ``n_theta x 2
        n_c``: 510 MB at n_h 81 on a 423 s record) once the last solve is done. Values,
        residuals and fitted rows go on; a solve makes the factor again, which a problem
        that :meth:`keep_only_factor` thinned refuses."""
        self.factors.clear()

    def normal_band(self, alpha: float, out=None) -> np.ndarray:
        """``K = A^H A + alpha D^T D`` (reduced real form) in upper band storage: a new
        array, or written into ``out`` (an F-ordered array of the band's shape)."""
        return self.normal.band(alpha, out)

    def normal_matrix(self, alpha: float):
        """``K`` of :meth:`normal_band` as a sparse matrix."""
        return self.normal.matrix(alpha)

    def _stencils(self, reduced: bool = True):
        """``(S, node)``: the second differences ``D2 P`` of the reduced real unknowns, one
        row per harmonic, stencil and part (Re, Im), stencils crossing w = 0 through the
        mirror (without ``reduced``: ``D2`` of the real form ``z = P theta``); ``node`` the
        flat (harmonic, node) index of each row's weight. Made for each use, not kept: 100
        MB on a 30-minute record at n_h 41, for 0.3 s a use, and the solves' peak memory is
        without them."""
        n_h = len(self.harmonics)
        n_bins = self.node_active.shape[1]
        # three entries a row, written straight in CSR order (a COO of the same holds
        # twice the memory at its peak, in the uncertainty's last solve)
        kind = np.int32 if 2 * self.n_unknowns < 2 ** 31 else np.int64
        cols, vals, nodes = [], [], []
        for i in range(n_h):
            # value of harmonic i at bin m < 0 is conj of harmonic n_h-1-i at -m
            ext = np.concatenate([self.index[n_h - 1 - i, 2:0:-1], self.index[i]])
            sgn = np.concatenate([-np.ones(2), np.ones(n_bins)])
            ok = (ext[:-2] >= 0) & (ext[1:-1] >= 0) & (ext[2:] >= 0)
            n = np.flatnonzero(ok)
            for part in (0, 1):
                c, v = np.empty((len(n), 3), kind), np.empty((len(n), 3))
                for j, (off, coef) in enumerate(((0, 1.0), (1, -2.0), (2, 1.0))):
                    c[:, j] = 2 * ext[n + off] + part
                    v[:, j] = coef * (sgn[n + off] if part else 1.0)
                cols.append(c)
                vals.append(v)
                # the stencil centred on bin n - 1 (bin 0 for the one centred on the mirror)
                nodes.append(i * n_bins + np.maximum(n - 1, 0))
        cols, vals = np.concatenate(cols).ravel(), np.concatenate(vals).ravel()
        r = len(vals) // 3
        D2 = sp.csr_matrix((vals, cols, np.arange(0, 3 * r + 1, 3, dtype=kind)),
                           shape=(r, 2 * self.n_unknowns))
        D2.sum_duplicates()  # the stencils through the mirror at w = 0 meet one unknown twice
        return (D2 @ self.P).tocsr() if reduced else D2, np.concatenate(nodes)

    def _curvature(self):
        """``P^T D2^T W D2 P / df^4``: the reduced real penalty, ``W`` the weights (n_h,
        n_nodes) of :meth:`set_penalty_weight` (None: 1)."""
        S, node = self._stencils()
        w = self._stencil_weights(node)
        if w is not None:
            S = sp.diags(np.sqrt(w)) @ S
        return (S.T @ S).tocsr() * self._curvature_scale()

    def _stencil_weights(self, node):
        """The weight of each stencil row, ``node`` its (harmonic, node) index (None: all 1)."""
        # every stencil's centre is a node of an unknown
        return None if self._weight is None else self._weight[np.ravel(self.index)[node]]

    def _curvature_scale(self):
        # sum |D2 g|^2 / h^4 times h / df: the integral of |Gt''|^2 over df, the same on
        # any node spacing h
        return self.grid_step / self.node_df_hz ** 4

    def penalty_times(self, theta):
        """``D^T D theta``, the penalty's matrix (see :meth:`_curvature`) times ``theta``,
        by its stencils on ``P theta`` (neither the matrix nor ``D2 P`` is made: the
        product was the peak of an n_h 81 estimate, in the uncertainty's bias solve)."""
        S, node = self._stencils(reduced=False)
        r, w = S @ (self.P @ theta), self._stencil_weights(node)
        if w is not None:
            r = r * (w if r.ndim == 1 else w[:, None])
        return (self.P.T @ (S.T @ r)) * self._curvature_scale()

    def rhs(self, Ys):
        """``(A^H Y, Ac^H Y)`` in the reduced real form, for scaled bin data ``Ys`` (n_rows[, n])."""
        bc = self.Ac.conj().T @ Ys
        bcr = np.empty((2 * bc.shape[0],) + bc.shape[1:])
        bcr[0::2], bcr[1::2] = bc.real, bc.imag
        if Ys.ndim == 1:
            return self.reduced_real(self.AH @ Ys), bcr
        b = np.empty((self.P.shape[1], Ys.shape[1]))
        for a in range(0, Ys.shape[1], COLUMN_BLOCK):  # the complex product a block at a time
            b[:, a:a + COLUMN_BLOCK] = self.reduced_real(self.AH @ Ys[:, a:a + COLUMN_BLOCK])
        return b, bcr

    def reduced_real(self, M, pairs: bool = False):
        """``P^T`` of the real form of the complex ``M`` (n_unknowns[, m]): rows ``(Re, Im)``
        per unknown; with ``pairs`` (``M`` 2-D) the matrix form, columns ``(Re, -Im)`` and
        ``(Im, Re)`` per column of ``M``. Beyond its bin-0 corner ``P`` is a shifted
        identity, so the rest of the form is written straight into the result."""
        n0, d, Pc = self._corner
        h = n0 // 2
        tail = (2 * M.shape[1],) if pairs else M.shape[1:]
        out = np.empty((self.P.shape[1],) + tail)
        corner = np.empty((n0,) + tail)
        real_form_into(corner, M[:h], pairs)
        real_form_into(out[n0 - d:], M[h:], pairs)
        out[:n0 - d] = Pc.T @ corner
        return out

    def factor(self, alpha: float):
        """The :class:`~estimation.solvers.Factor` of ``K = A^H A + alpha D^T D`` (see
        :class:`~estimation.factorisation.Factorisation`: valid until another alpha's)."""
        return self.factors.factor(alpha, self.normal_band)

    @property
    def indefinite_factors(self) -> int:
        """Factors made by LU: the input-noise corrected ``K`` was indefinite."""
        return self.factors.indefinite_factors

    def prepare(self, alpha: float):
        """Make what a solve with ``alpha`` needs (the factor and, with dense columns, the
        Schur complement), so that a caller can make it before its right-hand sides."""
        self.factor(alpha)
        if self.n_c:
            self.schur(alpha)

    def solve(self, alpha: float, rhs=None, overwrite_rhs: bool = False):
        """``(theta, c)`` for ``rhs = (b, bc)`` (default: the record's own); columns allowed.
        With ``overwrite_rhs`` the solve may work in ``b``'s memory (it is then lost).

        The free-response coefficients ``c`` by the Schur complement ``S = Kcc - Kgc^T
        K^-1 Kgc``; with a Cholesky factor ``K = U^T U`` it is ``Kcc - W^T W``, ``W = U^-T
        Kgc``, so the dense columns ``Kgc`` take one triangular solve, not two.
        """
        own = rhs is None or overwrite_rhs
        b, bc = self.rhs(self.Ys) if rhs is None else rhs
        F = self.factor(alpha)
        if not self.n_c:
            return F(b, overwrite=own), np.zeros((0,) + b.shape[1:])
        left, right, Sf = self.schur(alpha)
        y = F.forward(b, overwrite=own)
        cr = Sf(bc - left.T @ y)
        for a in range(0, len(y), ROW_BLOCK):  # y is the solve's own; no n x m temporary
            y[a:a + ROW_BLOCK] -= right[a:a + ROW_BLOCK] @ cr
        return F.backward(y, overwrite=True), cr

    def schur(self, alpha: float):
        """``(left, right, S^-1)`` of the dense columns for ``alpha`` (cached with its factor):
        ``K^-1 Kgc = U^-1 right`` and ``S = Kcc - left^T right`` (see :meth:`solve`)."""
        cols = self.columns
        return self.factors.schur(alpha, self.normal_band, cols,
                                  lambda out: self.coupling(out, cols))

    def unknowns(self, theta):
        """Complex ``Gt`` at the nodes (n_unknowns[, n]) from the reduced real ``theta``."""
        z = self.P @ theta
        return z[0::2] + 1j * z[1::2]

    def value_power(self, theta, cr=None):
        """``sum_n |G_n|^2`` over the columns of :meth:`values` (n_values,), without the
        complex values where there is no interpolation and no residue."""
        if self.interpolation is not None or self.n_res:
            t = theta.reshape(theta.shape[0], -1)
            c = cr.reshape(cr.shape[0], t.shape[1]) if self.n_res else None
            total = np.zeros(self.n_values)
            for a in range(0, t.shape[1], COLUMN_BLOCK):
                v = self.values(t[:, a:a + COLUMN_BLOCK],
                                None if c is None else c[:, a:a + COLUMN_BLOCK])
                total += np.einsum("ij,ij->i", v.real, v.real) + np.einsum("ij,ij->i", v.imag, v.imag)
            return total
        # P has one +-1 per row, so |P theta|^2 = |P| theta^2, and the sums over the columns
        # commute with it; beyond its bin-0 corner P is a shifted identity
        t = theta.reshape(theta.shape[0], -1)
        t2 = np.einsum("ij,ij->i", t, t)
        n0, d, Pc = self._corner
        z2 = np.empty(self.P.shape[0])
        z2[:n0] = np.abs(Pc) @ t2[:n0 - d]
        z2[n0:] = t2[n0 - d:]
        return z2[0::2] + z2[1::2]  # (Re, Im) of each value

    def values(self, theta, cr=None):
        """Complex ``Gt`` at every bin of the finest grid (n_values[, n]), interpolated,
        with the residue columns' part (:meth:`dense_columns`) from ``cr``."""
        g = self.unknowns(theta)
        g = g if self.interpolation is None else self.interpolation @ g
        if self.n_res:
            if cr is None:
                raise ValueError("values of an estimate with residue columns need its cr")
            c = self.residues(cr)
            at = 0  # g is a new array
            for idx, v in self.columns.residue_blocks:
                g[idx] += v @ c[at:at + v.shape[1]]
                at += v.shape[1]
        return g

    def to_grid(self, g):
        """``G`` on the finest grid, shape (n_h, n_bins), from its ``Gt`` values
        ``g`` (:meth:`values`)."""
        G = np.zeros(self.active.shape, dtype=complex)
        G[self.active] = g[self.fine_index[self.active]]
        return G / self.prior[None, :]

    def _interpolation(self):
        """Sparse (n_values x n_unknowns): ``Gt`` at every bin from the nodes, by cubic
        (Catmull-Rom) interpolation, quadratic in a harmonic's first and last interval."""
        c = self.grid_step
        i, n = np.nonzero(self.active)
        q, t = n // c, (n % c) / c
        n_nodes = self.index.shape[1]

        def node(off):
            qq = q + off
            ok = (qq >= 0) & (qq < n_nodes)
            return np.where(ok, self.index[i, np.clip(qq, 0, n_nodes - 1)], -1)

        nodes = np.stack([node(-1), node(0), node(1), node(2)])  # (4, n_values)
        cubic = np.stack([(-t ** 3 + 2 * t ** 2 - t) / 2, (3 * t ** 3 - 5 * t ** 2 + 2) / 2,
                          (-3 * t ** 3 + 4 * t ** 2 + t) / 2, (t ** 3 - t ** 2) / 2])
        first = np.stack([0 * t, (t - 1) * (t - 2) / 2, -t * (t - 2), t * (t - 1) / 2])
        last = np.stack([-t * (1 - t) / 2, (1 - t) * (1 + t), t * (1 + t) / 2, 0 * t])
        linear = np.stack([0 * t, 1 - t, t, 0 * t])
        w = np.where(nodes[0] < 0, np.where(nodes[3] < 0, linear, first),
                     np.where(nodes[3] < 0, last, cubic))
        w[:, t == 0] = np.array([0.0, 1.0, 0.0, 0.0])[:, None]
        rows = np.broadcast_to(self.fine_index[i, n], nodes.shape)
        keep = w != 0
        return sp.csr_matrix((w[keep], (rows[keep], nodes[keep])),
                             shape=(self.n_values, self.n_unknowns))

    def fitted(self, theta, cr):
        """Model of the scaled bin data, ``A Gt + Ac c`` (n_rows[, n])."""
        c = cr[0::2] + 1j * cr[1::2]
        free = self.Ac @ c if self.n_c else 0
        if theta.ndim == 1:
            return self.A @ self.unknowns(theta) + free
        out = np.empty((self.n_rows, theta.shape[1]), complex)
        for a in range(0, theta.shape[1], COLUMN_BLOCK):  # the complex unknowns a block at a time
            out[:, a:a + COLUMN_BLOCK] = self.A @ self.unknowns(theta[:, a:a + COLUMN_BLOCK])
        out += free
        return out

    def residual_power(self, alpha):
        """``sum |Y - A Gt - Ac c|^2 / sum |Y|^2`` of the estimate with ``alpha``."""
        theta, cr = self.solve(alpha)
        e = self.Ys - self.fitted(theta, cr)
        return float(np.vdot(e, e).real / np.vdot(self.Ys, self.Ys).real)

    def smooth_rows(self, x):
        """Moving average of a per-row quantity over ``NOISE_SMOOTH_HZ``, window by window."""
        out = np.empty_like(x, dtype=float)
        offset = 0
        for w in self.windows:
            m = len(w.Y)
            n_s = max(1, int(round(NOISE_SMOOTH_HZ * w.L / self.fs)))
            out[offset:offset + m] = moving_average(x[offset:offset + m], n_s)
            offset += m
        return out


def check_grid_step(grid_step):
    """Refuse a ``grid_step`` that is not an integer >= 1."""
    if not (isinstance(grid_step, (int, np.integer)) and grid_step >= 1):
        raise ValueError(f"grid_step={grid_step!r} must be an integer >= 1 (bins between nodes; "
                         "estimate_htf also takes 'auto')")


def check_wide_band(band_hz, wide_band_hz, wide_output_hz):
    """Refuse a wide band that is not above ``band_hz``; returns ``wide_output_hz`` (its
    default ``wide_band_hz / 2``), or None without a wide band."""
    if wide_band_hz is None:
        if wide_output_hz is not None:
            raise ValueError(f"wide_output_hz={wide_output_hz} needs wide_band_hz")
        return None
    if not (np.isfinite(wide_band_hz) and wide_band_hz > band_hz):
        raise ValueError(f"wide_band_hz={wide_band_hz} must be above band_hz={band_hz} (Hz)")
    wide_output_hz = wide_band_hz / 2 if wide_output_hz is None else wide_output_hz
    if not (np.isfinite(wide_output_hz) and wide_output_hz > 0):
        raise ValueError(f"wide_output_hz={wide_output_hz} must be > 0 (Hz)")
    return float(wide_output_hz)


def bin_major_index(active):
    """Index of each ``True`` of ``active`` (n_h, n_bins), counted bin by bin (-1 elsewhere):
    bin-major order keeps the normal matrix banded."""
    index = -np.ones(active.shape, dtype=np.int32 if active.size < 2 ** 30 else np.int64)
    order = np.argwhere(active.T)
    index[order[:, 1], order[:, 0]] = np.arange(len(order))
    return index
