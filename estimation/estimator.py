"""HTF estimation as one regularised, sparse quadratic program (paper eqs. 8-12).

Siddiqi's estimator, on one or several records of the same system. Every
record is cut into windows (by default the whole record, trimmed to a whole
number of periods); window ``r`` has its own DFT grid ``w_m = 2 pi m / (L_r
dt)`` on which, exactly for the periodic extension of the window,

    Y_r(w_m) = sum_k G_k(w_m) U_{r,k}(w_m) + F_r(w_m),

with ``U_{r,k}`` the window DFT of ``u(t) exp(j k wp t)`` (``t`` absolute, so
the shift by ``k wp`` is exact) and ``F_r`` the free response at the wrap.
The unknowns ``G_k`` live on one common grid, that of the longest window
(``df = 1 / L_max`` Hz); a shorter window reads them by linear interpolation.
The estimate minimises

    J = 1/(R s) sum_r sum_m |Y_r - sum_k G_k U_{r,k} - F_r|^2
        + alpha / df^4 sum_k sum_n |Gt_k(w_{n-1}) - 2 Gt_k(w_n) + Gt_k(w_{n+1})|^2,

``s`` the mean input power per entry, ``alpha`` in Hz^4 (the penalty is the
discretised integral of ``|d^2 Gt_k / df^2|^2``, the same smoothness on any
grid). ``Gt_k = d(w) G_k`` with ``d`` a *peak prior*: for an orbit with
Floquet exponents ``lambda``, every ``G_k`` has poles at the output
frequencies ``Im(lambda) + m wp`` of half-width ``-Re(lambda)`` (about
0.08 Hz on the VHOP), and ``d(w) = prod_m (j (w - w_m) - Re lambda) /
(j (w - w_m) + Sigma)`` trades each narrow pole for one ``Sigma`` wide, so a
penalty large enough to average noise leaves the peaks intact. Unknowns
exist only where the input has energy, ``|w_n - k wp| <= 2 pi band_hz``;
elsewhere ``G_k`` is 0 and unidentified. The normal matrix is block-banded
and is solved by a banded Cholesky; the free response adds a few dense
columns per window, eliminated by a Schur complement.

Free response. It follows the orbit's Floquet modes; given
``floquet_multipliers`` it is ``sum_p c_p exp(p t)`` on their exponents
(see :func:`floquet_poles`). A periodic experiment in steady state (a
record with ``steady`` windows, :class:`~estimation.record.SteadyWindows`, as
:func:`estimation.signals.multisine` makes) has none.

Structure. Every ``G_k`` shares the poles ``lambda + j m wp`` of the orbit's
Floquet exponents, with a residue per ``(k, m)`` (SPEC 11). With
``residues`` each pole of each harmonic gets an unpenalised residue column,
eliminated with the free response by the same Schur complement; the penalty
then acts on a rest without poles and GCV smooths it far more. A Floquet
mode's residues factor, ``c_m b_(k-m)`` (its output and input couplings'
Fourier coefficients): the default ``residue_form`` fits them so, with far
fewer unknowns than one per ``(k, m)``, and without the peak prior. The
fit needs the pole within about 1e-3 in ``mu``; a multiplier from the records
is refined for it by variable projection (:func:`refine_multiplier`).

Uncertainty. The estimate is linear in ``Y``: ``theta = K^-1 A^H Y``. With
independent noise of variance ``s_m^2`` on each DFT bin the covariance is
``K^-1 A^H S A K^-1``; ``G_std`` is its diagonal (per complex value,
``sqrt(E |G_hat - E G_hat|^2)``), computed by propagating random bin noise
of the estimated variance through the same factorisation. ``s_m^2`` is
estimated from the data: the residual power, smoothed over 0.5 Hz of output
frequency and divided by the residual fraction a pure-noise record leaves
(``diag (I - H)(I - H)^H``, from the same random probes). What ``G_std``
covers: measurement noise, and whatever else the residual holds (nonlinear
distortion). What it does not: the bias of the penalty (``alpha K^-1
D^T D theta``; its plug-in size is reported as ``bias_over_std``) and the
truncation to ``n_h`` harmonics.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .drift import remove_drift, transient_drift_found
from .gaps import check_inputs, first_fill, refill
from .factored_residues import factored_residue_map
from .floquet import floquet_poles
from .harmonics import (estimate_significance, line_significance, max_harmonics,
                        significance_weights)
from .htf import HTF, check_n_harmonics
from .lines import line_report, std_limit_statement
from .options import EstimatorOptions
from .multiplier import (AUTO_MU_ALPHA, MU_HARMONICS, MU_HARMONICS_WIDE,
                         estimate_floquet_multiplier, multiplier_from_peaks,
                         REFINE_HARMONICS, refine_multiplier)
from .preprocess import (check_same_system, default_bands, detect_band_hz, input_noise_floor,
                         output_noise_floor)
from .problem import HTFProblem, check_grid_step, check_wide_band
from .record import Record, RecordError
from .regularisation import regularised_solve
from .uncertainty import uncertainty

WIDE_GRID_STEP = 8  # grid_step "auto" with a wide band: nodes 8 bins apart (0.019 Hz at 420 s)
RESIDUE_BYTES = 2 ** 28  # the residue columns' W (2 n_res x n_theta doubles) may take this much
N_HARMONICS_MAX_ESTIMATE = 41  # the largest model auto fits to test a transient record's harmonics


@dataclass
class EstimateInfo:
    """How an estimate was made: grid, sizes, the ``alpha`` used, GCV scores, noise.

    ``floquet_multipliers`` are the free response's multipliers (complex; JSON pairs
    ``[re, im]`` in :meth:`to_dict`); ``indefinite_factors`` counts the normal matrices
    that were not positive definite and were solved by LU (``input_noise="correct"``).
    """

    alpha: float
    band_hz: float
    n_windows: int
    window_s: float
    df_hz: float
    n_unknowns: int
    solver: str
    grid_step: int = 1
    cv_alphas: list = field(default_factory=list)
    cv_scores: list = field(default_factory=list)
    floquet_multipliers: list = field(default_factory=list)
    n_records: int = 1
    peak_prior: bool = False
    n_residues: int = 0
    n_residue_unknowns: int = 0
    noise_rms_per_bin: float = float("nan")
    effective_parameters: float = float("nan")
    bias_over_std: float = float("nan")
    input_noise_variance: float = 0.0
    separation: str = ""
    limit: str = ""
    n_harmonics_auto: dict = field(default_factory=dict)
    indefinite_factors: int = 0
    drift: dict = field(default_factory=dict)
    missing_samples: list = field(default_factory=list)

    def to_dict(self) -> dict:
        out = {k: (v if not isinstance(v, np.ndarray) else v.tolist()) for k, v in self.__dict__.items()}
        out["floquet_multipliers"] = [[m.real, m.imag] for m in self.floquet_multipliers]
        # an alpha that could not be solved scored inf: null in JSON
        out["cv_scores"] = [float(v) if np.isfinite(v) else None for v in self.cv_scores]
        return out



def check_arguments(records, n_harmonics, opts: EstimatorOptions) -> EstimatorOptions:
    """Refuse records and a model order that :func:`estimate_htf` cannot use; returns
    ``opts`` with the bands (Hz) and the grid step the records imply resolved."""
    if isinstance(n_harmonics, str):
        if n_harmonics != "auto":
            raise ValueError(f"n_harmonics={n_harmonics!r} must be an odd integer >= 1 or 'auto'")
        n_harmonics = 1
    check_n_harmonics(n_harmonics)
    check_same_system(records)
    band_hz, wide_band_hz, wide_output_hz = opts.band_hz, opts.wide_band_hz, opts.wide_output_hz
    if band_hz is None and wide_band_hz is None:
        band_hz, wide_band_hz, found_output_hz = default_bands(records[0])
        wide_output_hz = found_output_hz if wide_output_hz is None else wide_output_hz
    elif band_hz is None:
        band_hz = detect_band_hz(records[0])
    if not (np.isfinite(band_hz) and band_hz > 0):
        raise ValueError(f"band_hz={band_hz} must be > 0 (Hz)")
    grid_step = opts.grid_step
    if grid_step == "auto":
        grid_step = WIDE_GRID_STEP if wide_band_hz is not None else 1
    check_grid_step(grid_step)
    wide_output_hz = check_wide_band(band_hz, wide_band_hz, wide_output_hz)
    for r in records:
        r.check_for(n_harmonics=n_harmonics, band_hz=band_hz)
    return opts.replace(band_hz=float(band_hz), wide_band_hz=wide_band_hz,
                        wide_output_hz=wide_output_hz, grid_step=grid_step)


def transient_drift(opts: EstimatorOptions):
    """:class:`~estimation.problem.HTFProblem`'s ``drift`` for ``opts``: False, or True /
    the number of orbit harmonics (``opts.drift_harmonics``)."""
    if opts.drift_transient is not True:
        return False
    return True if opts.drift_harmonics is None else int(opts.drift_harmonics)


def record_multiplier(records, n_mu: int, opts: EstimatorOptions) -> complex:
    """The slow Floquet multiplier from the records, on a model of ``n_mu`` harmonics
    (``opts`` resolved by :func:`check_arguments`): from the peaks of steady windows, else
    from the free response."""
    alpha, band_hz, windows = opts.alpha, opts.band_hz, opts.windows
    solver, solver_options = opts.solver, opts.solver_options
    wide_band_hz = opts.wide_band_hz
    a0 = AUTO_MU_ALPHA if isinstance(alpha, str) else float(alpha)
    # a wide band's lines reach the low outputs through many harmonics: left out of
    # the model they bias either method (80 Hz VHOP design: |mu| 0.99 from the residual
    # with 11 harmonics, 0.843 with 41, truth 0.848; |mu - true| from the peaks 0.03
    # with 21, 0.001 with 41)
    if windows is None and all(r.steady is not None for r in records):
        # steady windows show the pole in every G_k, free of any transient (440 s VHOP
        # multisine at SNR 12.5: |mu - true| 0.0008 against 0.11-0.15 from the residual)
        mu = multiplier_from_peaks(records, n_mu, band_hz=band_hz, solver=solver,
                                   solver_options=solver_options)
        if mu is not None:
            return mu
    # the free response is found on the whole record (a steady design's lead-in has one too)
    whole = [r if windows is not None else dataclasses.replace(r, steady=None) for r in records]
    bands = {} if wide_band_hz is None else dict(wide_band_hz=wide_band_hz,
                                                 wide_output_hz=opts.wide_output_hz,
                                                 grid_step=opts.grid_step)
    return estimate_floquet_multiplier(
        whole, n_mu, band_hz=band_hz, alpha=a0, transient_harmonics=opts.transient_harmonics,
        windows=windows, solver=solver, solver_options=solver_options,
        drift=transient_drift(opts), **bands)


def residue_bytes(prob: HTFProblem, multipliers) -> int:
    """Bytes of the Schur columns ``W`` that residue columns on ``multipliers`` would add to
    ``prob`` (two doubles per residue and reduced unknown)."""
    exponents = floquet_poles(multipliers, prob.period, 0)
    return 16 * sum(len(p) for p in prob.residue_poles(exponents)) * prob.P.shape[1]


def estimate_htf(records: Record | Sequence[Record], n_harmonics: int | str,
                 options: EstimatorOptions | None = None, **changes):
    """Estimate the HTF from one record or several (see the module docstring).

    The options are an :class:`~estimation.options.EstimatorOptions` (``options``, the
    defaults where None) with ``changes`` to it by keyword: ``estimate_htf(rec, 21,
    alpha=1e-7)`` and ``estimate_htf(rec, 21, EstimatorOptions(alpha=1e-7))`` are one
    estimate. Each is checked once, where the options are made; they are listed here.

    Parameters
    ----------
    records : Record or list of Record
        One experiment, or several of the same system (same period and
        sample rate, any lengths): they make one estimate.
    n_harmonics : int or "auto"
        ``n_h = 2 N + 1`` (odd). ``"auto"``: the smallest model above which
        no harmonic stands above its own uncertainty (see
        :mod:`estimation.harmonics`), at most ``n_harmonics_max``; the
        choice and each harmonic's significance ratio are in ``info``.
    alpha : float >= 0 or "auto"
        Curvature weight (Hz^4). ``"auto"`` picks it from ``alphas``
        (default: a search over 1e-9..1e-1, see :func:`choose_alpha`) by
        generalised cross-validation: it moves with the noise.
    band_hz : float, optional
        Input band (Hz) on which ``G_k`` is identified, margin included.
        Default: :func:`detect_band_hz` of the first record; for a record of a
        wide multisine design, its dense band, with the wide band and its
        outputs from the design; for a transient record whose band is past
        20 Hz, 5.1 Hz with that band as the wide band (see
        :func:`~estimation.preprocess.default_bands`).
    windows : None, int or list of (start_s, stop_s)
        For every record. None: the record's ``steady`` windows if its
        metadata has them (a periodic experiment in steady state), else the
        whole record trimmed at its end to a whole number of periods. An int
        splits each record into that many equal windows (the naive estimate
        when the record is gap-free); a list gives equal-length windows.
    solver : {"banded", "casadi"}
        Banded Cholesky (in C where it builds, else LAPACK's pbtrf; an indefinite
        normal matrix raises, or under ``input_noise="correct"`` is solved by
        SuperLU with a warning) or CasADi's ``Linsol``.
    solver_options : dict, optional
        ``solver="casadi"``: ``plugin`` (the ``Linsol`` plugin, default
        "csparse"; e.g. "ma27", "mumps" where CasADi has them) and ``options``
        (the plugin's own, passed to CasADi unchanged). ``"banded"`` takes none.
    floquet_multipliers : array_like of complex, "auto" or None
        Non-zero Floquet multipliers of the orbit (``0 < |mu| < 1``), or
        ``"auto"`` to estimate the slow one from the records (from the peaks of
        a pilot estimate on steady windows, :func:`multiplier_from_peaks`; else,
        or where no peak is found, from the free response,
        :func:`estimate_floquet_multiplier`). They give the free-response
        term of every window that is not steady-state (with ``transient``)
        and the peak prior (with ``peak_prior``).
    transient, peak_prior : bool
        Use the multipliers for the free-response term / the peak prior.
    transient_harmonics : int
        Harmonics of each exponent in the free-response term.
    input_noise : {"ignore", "correct"}
        ``"correct"`` estimates white input noise from the input's upper
        half band (:func:`input_noise_floor`) and takes its expected
        contribution off the normal matrix, which removes the bias of least
        squares towards zero where the input is weak (``shrink`` is a bias
        towards zero of its own: ``shrink=False`` for the unbiased estimate).
    smoothness : {"relative", "uniform"}
        ``"relative"``: after a first estimate, the penalty of each harmonic
        is weighted by ``1 / |Gt_k|^2`` (:func:`relative_weight`) and, with
        ``alpha="auto"``, ``alpha`` is chosen again around the first choice.
    n_harmonics_max : int
        The largest ``n_h`` that ``n_harmonics="auto"`` considers (odd;
        for records that are not steady-state multisines at most
        ``N_HARMONICS_MAX_ESTIMATE``, the size of the trial estimate).
    wide_band_hz, wide_output_hz : float, optional
        A wide band: besides ``band_hz`` for every harmonic, unknowns at
        input frequencies up to ``wide_band_hz`` (Hz) whose output frequency
        is at most ``wide_output_hz`` (Hz; default ``wide_band_hz / 2``).
        The hops carry high input frequencies down to low outputs through
        many harmonics; on the VHOP, inputs to 80 Hz through ``|k| <= 20``
        onto outputs below 40 Hz predict the step to 0.26 %, while the
        products of those inputs far above the outputs add nothing.
    grid_step : int or "auto"
        Unknowns at every ``grid_step``-th bin of the finest grid (``1 /
        L_max``), ``Gt = d G`` cubic in between (see
        :class:`~estimation.problem.HTFProblem`); ``G`` is reported on the
        finest grid. ``Gt`` is smooth on the scale of the peak prior's width,
        so a step of a few bins costs little accuracy and divides the
        unknowns by the step (on the 440 s, 4.5 Hz multisine, n_h 81, alpha
        1e-7: E_rms at 0.2 / 0.5 / 1 Hz 0.0022 / 0.0074 / 0.0147 % with step
        1, 0.0024 / 0.0067 / 0.0148 % with step 8). ``"auto"``: 1, or
        ``WIDE_GRID_STEP`` (8) with a wide band, whose step 1 would not fit
        in memory.
    residues : bool or "auto"
        Free residues on the Floquet poles, one per harmonic and pole
        (:meth:`~estimation.problem.HTFProblem.dense_columns`): the structure
        every ``G_k`` shares (SPEC 11), which lets the penalty smooth the rest
        far more. Needs the multipliers and ``grid_step`` 1. ``"auto"``: when
        the multipliers come from the records (``floquet_multipliers="auto"``,
        their slow one then refined by :func:`refine_multiplier`), with no
        wide band, and when the dense columns take at most ``RESIDUE_BYTES``
        (n_h 29 on a 440 s, 5.2 Hz multisine: 16 s and a 0.97 GB peak, against
        2.2 s and 0.34 GB without; at n_h 41 it would take 34 s and 1.8 GB).
        The fit needs the pole to about 1e-3 in ``mu``: on the 440 s multisine
        at SNR 12.5 (output), E_rms at 0.2 / 0.5 / 1 Hz is 3.1 / 5.1 / 1.9 %
        with the refined multiplier, 6.0 / 7.4 / 4.1 % with one 0.005 off.
        Given multipliers take them only with ``True``: with the model's, on
        the reproduction's chirps with input and output noise, the 2-sigma
        band covered 100 % of the model-based HTF (99.3 % without), wider than
        the 99.5 % it may.
    residue_form : {"factored", "free"}
        ``"factored"``: the residues as the Floquet modes make them, ``r_km =
        c_m b_(k-m)`` per exponent (:mod:`estimation.factored_residues`), fitted
        to the free ones and solved again with one side held; the peak prior is
        then left out, since its zeros at the poles let the penalised rest take a
        part of each pole. ``"free"``: one residue per harmonic and pole, with
        the prior. With ``vhop excite``'s 440 s multisine at output SNR 12.5 (and
        its design), E_rms at 0.2 / 0.5 / 1 Hz is 1.4 / 2.8 / 1.6 % factored,
        2.1 / 4.3 / 1.9 % free.
    shrink : bool
        Shrink each ``G_k(w)`` towards 0 where it stands below its own noise
        (:func:`~estimation.harmonics.significance_weights`): a value noise
        dominates costs a prediction more than it brings. The noise is
        ``G_std_noise`` where the record separates it, else a steady record's
        ``G_std``; a transient record without white noise found is left as
        estimated (its residual is distortion, whose spread ``G_std`` overstates).
        ``G_std`` stays the unshrunk estimate's.
    drift : bool
        Find a slow drift of the sensor and of the orbit in each record of steady
        windows, on the lines no input reaches (:mod:`estimation.drift`), and take it off
        the record where it matters (its power on the lines it is fitted on over the noise
        there, per term, 10 times what noise alone would fit, and its power on the fitted
        lines above 1e-3 of the noise and 1e-5 of the response there), leaving out of the fit the few lines next to DC
        and the orbit harmonics where what is left of it would stand above the noise;
        ``info.drift`` says what was found, and the limit statements name it first. On the
        440 s multisine of a VHOP with k = 5000 N/m at output SNR 12.5 and a sensor drift
        of 10 times the response's rms, E_rms at 0.2 / 0.5 / 1 Hz is 2.14 / 3.38 / 1.26 %
        with it, 101 / 101 / 63 % without, 1.91 / 3.32 / 1.26 % with no drift at all.
    drift_transient : True, False or "auto"
        On transient records (chirps), estimate a slow drift with the response: per
        window, unpenalised columns of a Legendre trend (degree 4) and of the orbit
        harmonics ``|k| <= 2`` with quadratic amplitudes, beside the free response
        (:func:`~estimation.problem.transient_drift_columns`). ``"auto"`` (with ``drift``):
        only where the first estimate's residual holds one
        (:func:`~estimation.drift.transient_drift_test`: its fit 10 times what noise alone
        would give, and above 1e-5 of the response), the estimate then made again;
        always on, it would move the reproduction's numbers both ways on records without
        a drift (its 80 Hz step 11.8 -> 9.4 %, a noisy layout's 1 Hz 5.1 -> 14.6 %). On
        the 443 s chirps of ``vhop excite`` at SNR 12.5 with a sensor drift of 10 times
        the response, E_rms at 0.2 / 0.5 / 1 Hz is 1.57 / 2.22 / 1.25 % with it, 983 /
        568 / 37 % without.
    n_probes : int
        Random noise vectors for ``G_std`` (its relative error is about
        ``1 / (2 sqrt(n_probes))``).
    seed : int
        Seed of the probes.

    Returns
    -------
    htf : HTF
        With ``G_std``.
    info : EstimateInfo
    """
    opts = EstimatorOptions(**changes) if options is None else options.replace(**changes)
    records = [records] if isinstance(records, Record) else list(records)
    if not records or not all(isinstance(r, Record) for r in records):
        raise ValueError("records must be a Record or a non-empty list of Records")
    check_inputs(records)
    missing = [r.missing for r in records]
    records = [first_fill(r) for r in records]
    opts = check_arguments(records, n_harmonics, opts)
    drift = None
    if opts.drift:  # before anything reads the records: the multiplier, the harmonics
        records, drift = remove_drift(records)
    test = opts.drift_transient == "auto"
    if test:
        opts = opts.replace(drift_transient=False)
    htf, info = estimate_records(records, n_harmonics, opts)
    if test and opts.drift and any(r.steady is None for r in records):
        drift = transient_drift_found(records, htf, drift)
        if any(drift.transient_found):  # the estimate again, the drift's columns beside the response
            opts = opts.replace(drift_transient=True, drift_harmonics=max(drift.transient_harmonics))
            htf, info = estimate_records(records, n_harmonics, opts)
    if any(m is not None for m in missing):
        # the dropped outputs as unknowns (estimation.gaps): the first estimate's own
        # output there, and the estimate again with its harmonics (the multiplier found
        # again: a given one is not refined, and the refinement is worth 2x at 0.5 Hz)
        records = [refill(r, m, htf) for r, m in zip(records, missing)]
        auto = info.n_harmonics_auto
        htf, info = estimate_records(records, htf.n_harmonics, opts)
        info.n_harmonics_auto = auto
    info.missing_samples = [0 if m is None else int(m.sum()) for m in missing]
    return with_drift(htf, info, drift)


def estimate_records(records, n_harmonics, opts: EstimatorOptions) -> tuple:
    """``(htf, info)`` of complete records (``opts`` resolved by :func:`check_arguments`),
    ``n_harmonics`` an odd integer or "auto" (module docstring)."""
    if n_harmonics != "auto":
        return _estimate(records, int(n_harmonics), opts)
    n_cap = min(max_harmonics(r, opts.band_hz, opts.n_harmonics_max) for r in records)
    found = line_significance(records, n_cap, opts.band_hz) if opts.windows is None else None
    from_records = False
    if found is not None:
        N, ratios = found
        htf, info = _estimate(records, 2 * N + 1, opts)
        method = "lines"
    else:
        n_cap = min(n_cap, N_HARMONICS_MAX_ESTIMATE)
        if opts.floquet_multipliers == "auto":  # found once, for the trial and the final estimate
            n_mu = min(n_cap, MU_HARMONICS if opts.wide_band_hz is None else MU_HARMONICS_WIDE)
            opts = opts.replace(floquet_multipliers=(record_multiplier(records, n_mu, opts),))
            from_records = True
        # the trial tests the harmonics without the residue columns (their dense
        # columns grow with n_h)
        htf, info = _estimate(records, n_cap, opts.replace(residues=False, shrink=False),
                              from_records)
        N, ratios = estimate_significance(htf)
        method = "estimate"
        if 2 * N + 1 < n_cap or opts.residues is not False:
            htf, info = _estimate(records, 2 * N + 1, opts, from_records)
    info.n_harmonics_auto = {"method": method, "n_harmonics": 2 * N + 1, "n_harmonics_max": n_cap,
                             "ratios": [None if not np.isfinite(r) else float(r) for r in ratios]}
    return htf, info


def with_drift(htf: HTF, info: EstimateInfo, drift) -> tuple:
    """``(htf, info)`` with the drift found (:func:`~estimation.drift.remove_drift`) in
    ``info.drift`` and, where it mattered, named first in the limit statements."""
    if drift is not None:
        info.drift = drift.to_dict()
        said = drift.statement()
        if said:
            info.limit = f"{said}; {info.limit}" if info.limit else said
            if htf.lines is not None:
                htf.lines.limit = f"{said}; {htf.lines.limit}"
    htf.metadata["estimate"] = info.to_dict()
    return htf, info


def _estimate(records, n_harmonics: int, opts: EstimatorOptions, from_records: bool = False):
    """:func:`estimate_htf` with ``n_harmonics`` fixed and ``opts`` resolved by
    :func:`check_arguments`; ``from_records``: the options' ``floquet_multipliers`` are the
    records' own (from :func:`record_multiplier`), to be refined where the residue columns
    are used."""
    band_hz, windows, solver, solver_options = (opts.band_hz, opts.windows, opts.solver,
                                                opts.solver_options)
    wide_band_hz, residues, transient = opts.wide_band_hz, opts.residues, opts.transient
    transient_harmonics, residue_form = opts.transient_harmonics, opts.residue_form
    alpha, alphas, smoothness, seed = opts.alpha, opts.alphas, opts.smoothness, opts.seed
    peak_prior, input_noise, shrink, n_probes = (opts.peak_prior, opts.input_noise, opts.shrink,
                                                 opts.n_probes)
    for r in records:
        r.check_for(n_harmonics=n_harmonics, band_hz=band_hz)
    n_mu = min(n_harmonics, MU_HARMONICS if wide_band_hz is None else MU_HARMONICS_WIDE)
    floquet_multipliers = opts.floquet_multipliers
    if floquet_multipliers == "auto":
        floquet_multipliers = (record_multiplier(records, n_mu, opts),)
        from_records = True
    residues_expected = residues is True and floquet_multipliers is not None
    if from_records and residues is not False and wide_band_hz is None:
        # the pole on a small model, when the estimate's residue columns fit
        mu = floquet_multipliers[0]
        T = records[0].period
        n_r = min(n_harmonics, REFINE_HARMONICS)

        def pilot_at(m):
            exps = floquet_poles([m], T, n_r // 2 + int(np.ceil(band_hz * T)) + 1)
            return HTFProblem(records, n_r, band_hz, windows, peak_exponents=exps,
                              solver=solver, solver_options=solver_options,
                              drift=transient_drift(opts))

        pilot = pilot_at(mu)
        residues_expected = residues is True or (residue_bytes(pilot, [mu]) * (n_harmonics / n_r) ** 2
                                                 <= RESIDUE_BYTES)
        if residues_expected:
            if not all(w.steady for w in pilot.windows) and complex(mu).imag != 0:
                # the free response's multiplier is 0.02-0.5 off: the peaks of a pilot with
                # that free response start the refinement 5-40 times closer (a real
                # multiplier's poles are one family, which the peak fit does not take),
                # and the refinement's prior goes with its start (from 0.46 off on the
                # scalar test system: 0.011 against 0.0024)
                start = multiplier_from_peaks(
                    records, n_mu, band_hz=band_hz, solver=solver, solver_options=solver_options,
                    transient_multiplier=mu, transient_harmonics=transient_harmonics,
                    drift=transient_drift(opts))
                if start is not None:
                    mu, pilot = start, None  # the old pilot's memory goes first
                    pilot = pilot_at(mu)
            floquet_multipliers = [refine_multiplier(pilot, mu, transient_harmonics if transient
                                                     else None)]
        del pilot
    period = records[0].period
    poles = prior_exp = None
    if floquet_multipliers is not None:
        poles = floquet_poles(floquet_multipliers, period, transient_harmonics)
        if peak_prior:
            prior_exp = floquet_poles(floquet_multipliers, period,
                                      n_harmonics // 2 + int(np.ceil(band_hz * period)) + 1)
    input_floors = [input_noise_floor(r) for r in records]
    s_u = float(np.mean(input_floors)) if input_noise == "correct" else 0.0

    def problem(prior):
        return HTFProblem(records, n_harmonics, band_hz, windows, peak_exponents=prior,
                          input_noise_variance=s_u, solver=solver, solver_options=solver_options,
                          wide_band_hz=wide_band_hz, wide_output_hz=opts.wide_output_hz,
                          grid_step=opts.grid_step, drift=transient_drift(opts))

    # factored residues need residues that are the poles' own: the peak prior's zeros
    # would let the penalised rest take part of each pole (on the VHOP multisine the free
    # residues then miss the rank-one form by 2-26 %, against 0.1 % without the prior)
    no_prior = residue_form == "factored" and residues_expected
    prob = problem(None if no_prior else prior_exp)
    use_residues = floquet_multipliers is not None and (residues is True or (
        residues == "auto" and from_records and prob.grid_step == 1 and wide_band_hz is None
        and residue_bytes(prob, floquet_multipliers) <= RESIDUE_BYTES))
    if no_prior and not use_residues and prior_exp is not None:
        del prob  # the pilot's guess of the columns' size was short: the prior goes back
        prob = problem(prior_exp)
    elif no_prior:
        prior_exp = None
    if use_residues or (transient and poles is not None):
        prob.use_columns(prob.dense_columns(
            poles if transient else None,
            floquet_poles(floquet_multipliers, period, 0) if use_residues else None))
    try:
        fit = regularised_solve(prob, alpha, alphas, smoothness, seed)
    except np.linalg.LinAlgError:
        if not s_u:
            raise
        raise RecordError(f"input_noise='correct': the white input noise found (variance {s_u:.3g} "
                          "per sample) outweighs the input at some lines of the band, and the "
                          "corrected normal equations are no longer positive definite; narrow "
                          "band_hz to where the input stands above its noise, or use "
                          "input_noise='ignore'") from None
    alpha, theta, cr = fit.alpha, fit.theta, fit.cr
    prob.keep_only_factor(alpha)
    if use_residues and residue_form == "factored":
        cols = prob.columns
        T = factored_residue_map(cols.residue_labels, cols.residues(cr),
                                 prob.residue_covariance(alpha), cols.residue_exponents)
        if T is not None:  # the same alpha: the rest the penalty smooths is the same
            prob.use_columns(cols.mapped(T))
            theta, cr = prob.solve(alpha)
    unc = uncertainty(prob, alpha, theta, cr, n_probes=int(n_probes), seed=seed,
                      input_variances=input_floors,
                      output_variances=[output_noise_floor(r) for r in records])
    prob.release_factor()  # the last solve: the grid's arrays are made without the factor
    G = prob.to_grid(prob.values(theta, cr))  # after the probes: not beside their peak
    # the noise's part where the record tells it apart; a transient record's lumped residual
    # is mostly deterministic where no white noise is found, and overstates the spread it
    # gives (the reproduction's noise-free chirps: mean |error|^2 / G_std^2 0.02-0.09)
    spread = (unc.G_std_noise if unc.G_std_noise is not None
              else unc.G_std if prob.steady_rows.any() else None)
    if shrink and spread is not None:
        G = G * significance_weights(G, spread, prob.active, prob.df_hz)
    s2 = unc.total_variance[prob.fit_rows] / prob.norm
    lines = (line_report(prob, unc.noise_variance, band_hz=band_hz)
             if prob.steady_rows.any() else None)
    limit = (lines.limit if lines is not None else
             std_limit_statement(unc.G_std_noise, unc.G_std_nonlinear, prob.active)
             if unc.G_std_noise is not None else "")
    mus = [] if floquet_multipliers is None else [complex(m) for m in np.atleast_1d(floquet_multipliers)]
    info = EstimateInfo(alpha=alpha, band_hz=band_hz, n_windows=prob.n_windows,
                        window_s=prob.window_s, df_hz=prob.df_hz, n_unknowns=prob.n_unknowns,
                        solver=solver, grid_step=prob.grid_step, cv_alphas=fit.cv_alphas, cv_scores=fit.cv_scores,
                        floquet_multipliers=mus,
                        n_records=len(records), peak_prior=prior_exp is not None,
                        n_residues=prob.n_res,
                        n_residue_unknowns=prob.columns.n_residue_unknowns,
                        noise_rms_per_bin=float(np.sqrt(np.median(s2))),
                        effective_parameters=unc.trace_hat, bias_over_std=unc.bias_over_std,
                        input_noise_variance=s_u, separation=unc.separation,
                        limit=limit, indefinite_factors=prob.indefinite_factors)
    htf = HTF(prob.harmonics, prob.omega, G, period, prob.active,
              {"estimate": info.to_dict()}, G_std=unc.G_std, G_std_noise=unc.G_std_noise,
              G_std_nonlinear=unc.G_std_nonlinear, lines=lines)
    return htf, info
