"""The noise level of the data and the standard deviation it gives the estimate.

Steady-state windows (periodic experiments) separate what a transient record
cannot, as the best-linear-approximation school does (SPEC 11):

- the *total* variance of each line, noise plus odd-order nonlinear
  distortion, from the detection lines (odd lines no input line reaches);
- the *noise* variance from the block-to-block differences of one
  realisation (``P >= 2`` steady blocks of the same input);
- the *nonlinear* variance as their difference. Distortion repeats with the
  input, so its probes are shared by the blocks of one realisation, while
  noise probes are independent per block.

A transient record (chirps) has one residual. Its white noise is measured
above the band, where neither the input nor the response has anything
(:func:`~estimation.preprocess.white_noise_floor` of ``u`` and ``y``):

- input noise reaches the residual through the estimate itself,
  ``G u_noise``, one input bin in every harmonic's output line; its probes
  are drawn as input noise and sent through the estimate, so that they carry
  that correlation (on the reproduction's chirps at input SNR 12.5 they
  predict the estimate's spread to 0.97-1.8 of its mean square);
- output noise is probed as white bin noise;
- the rest of the residual is taken for distortion (``G_std_nonlinear``).
  It is deterministic, and probing it as noise overstates its effect (the
  reproduction's noise-free chirps: mean ``|error|^2 / G_std^2`` 0.02-0.09).

Where the white noise found is below ``NOISE_SHARE`` of the residual, the
residual stays lumped and ``G_std_noise`` / ``G_std_nonlinear`` are None.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .problem import HTFProblem
from .record import RecordError
from .regularisation import hat_applied, noise_probes
from .spectra import modulated_spectra

NOISE_SHARE = 1e-2  # of the residual's power: white noise below it is left out (under 10 % of G_std)


@dataclass
class Uncertainty:
    """Standard deviations of an estimate on the HTF grid, and the noise levels behind them.

    Attributes
    ----------
    G_std : ndarray (n_h, n_bins)
        Total: noise and nonlinear distortion.
    G_std_noise, G_std_nonlinear : ndarray (n_h, n_bins) or None
        The parts from measurement noise and from stochastic nonlinear
        distortion, where the experiment separates them (steady blocks with
        ``P >= 2``); None otherwise.
    total_variance, noise_variance : ndarray (n_rows,)
        Per-row variance (scaled bin units) of noise plus distortion and of
        noise alone (None when not separated).
    trace_hat : float
        ``tr H``, the effective number of parameters.
    bias_over_std : float
        Median of the penalty's plug-in bias over ``G_std``.
    separation : str
        What the data let apart, in words.
    """

    G_std: np.ndarray
    G_std_noise: np.ndarray | None
    G_std_nonlinear: np.ndarray | None
    total_variance: np.ndarray
    noise_variance: np.ndarray | None
    trace_hat: float
    bias_over_std: float
    separation: str


def line_noise(prob: HTFProblem) -> np.ndarray:
    """Noise-and-distortion variance per row of steady-state windows, from their detection lines.

    The mean ``|Y|^2`` of the noise rows (unexcited odd lines of an odd
    design: noise and odd-order distortion) within ``NOISE_SMOOTH_HZ``.
    """
    y2 = np.where(prob.noise_rows, np.abs(prob.Ys) ** 2, 0.0)
    num = prob.smooth_rows(y2)
    den = prob.smooth_rows(prob.noise_rows.astype(float))
    if not prob.noise_rows.any():
        raise RecordError("the steady-state windows have no unexcited lines to measure the noise on")
    overall = float(np.mean(np.abs(prob.Ys[prob.noise_rows]) ** 2))
    s2 = np.where(den > 1e-9, num / np.maximum(den, 1e-9), overall)
    return np.maximum(s2, 1e-30 * max(overall, 1e-300))


def window_groups(prob: HTFProblem) -> dict:
    """``{group: [row offset of each window]}`` of the steady windows: the windows of one
    group are blocks of one realisation (the same periodic input)."""
    groups, offset = {}, 0
    for w in prob.windows:
        if w.steady:
            groups.setdefault(w.group, []).append(offset)
        offset += len(w.Y)
    return groups


def period_noise(prob: HTFProblem) -> np.ndarray | None:
    """Noise variance per row (scaled bin units) from block-to-block differences, or None.

    For each realisation with ``P >= 2`` blocks, the sample variance of
    ``Y`` over its blocks at each line (``P - 1`` degrees of freedom), pooled
    over realisations and smoothed over ``NOISE_SMOOTH_HZ``; every steady
    row gets the value of its line.
    """
    groups = {g: offs for g, offs in window_groups(prob).items() if len(offs) >= 2}
    if not groups:
        return None
    m = len(prob.windows[0].Y)
    if any(len(w.Y) != m for w in prob.windows if w.steady):
        return None
    num, dof = np.zeros(m), 0
    for offs in groups.values():
        Yg = np.array([prob.Ys[o:o + m] for o in offs])
        num += np.sum(np.abs(Yg - Yg.mean(axis=0)) ** 2, axis=0)
        dof += len(offs) - 1
    per_line = num / dof
    s2 = np.zeros(prob.n_rows)
    offset = 0
    for w in prob.windows:
        if w.steady:
            s2[offset:offset + m] = per_line
        offset += len(w.Y)
    return np.where(prob.steady_rows, prob.smooth_rows(s2), 0.0)


def _shared_probes(prob: HTFProblem, n: int, seed: int):
    """Unit complex probes equal on the blocks of one realisation, independent across them."""
    rng = np.random.default_rng(seed)
    z = np.zeros((prob.n_rows, n), complex)
    for offs in window_groups(prob).values():
        m = len(prob.windows[0].Y)
        draw = (rng.standard_normal((m, n)) + 1j * rng.standard_normal((m, n))) / np.sqrt(2)
        for o in offs:
            z[o:o + m] = draw
    return z


def window_gains(prob: HTFProblem, g, w):
    """``G`` of the values ``g`` at the bins of window ``w`` as its design reads it
    (:meth:`HTFProblem.window_reads`): (n_h, m), row ``i`` multiplying harmonic ``i``'s
    input value of each bin."""
    Gw = np.zeros((len(prob.harmonics), len(w.Y)), complex)
    for i, sel, idx, _, c in prob.window_reads(w):
        Gw[i, sel] += c * g[idx]
    return Gw


def white_spectra(rng, w, harmonics, wp: float, fs: float, m: int) -> np.ndarray:
    """The modulated spectra (:func:`modulated_spectra`) of one draw of unit white noise on
    window ``w``'s samples, (n_h, m). On a whole number of periods the DFT bins of white
    noise are drawn directly (independent, variance ``L``, ``N[-q] = conj N[q]``): only
    the bins the shift reads, not an FFT of the window."""
    L = w.L
    P = L * wp / (fs * 2 * np.pi)
    if abs(P - round(P)) >= 1e-9 * max(1.0, P):
        t = w.t0 + np.arange(L) / fs
        return modulated_spectra(rng.standard_normal(L), t, harmonics, wp, m)
    q = (np.arange(m)[None, :] - np.asarray(harmonics)[:, None] * int(round(P))) % L
    q = np.where(q > L // 2, q - L, q)  # the bin's signed frequency index
    n_pos = int(np.abs(q).max()) + 1
    N = np.sqrt(L / 2) * (rng.standard_normal(n_pos) + 1j * rng.standard_normal(n_pos))
    N[0] = np.sqrt(L) * rng.standard_normal()
    if L % 2 == 0 and n_pos > L // 2:
        N[L // 2] = np.sqrt(L) * rng.standard_normal()
    U = np.where(q >= 0, N[np.abs(q)], np.conj(N[np.abs(q)]))
    return np.exp(1j * np.asarray(harmonics) * wp * w.t0)[:, None] * U


def input_noise_response(prob: HTFProblem, g, variances, n: int, seed: int) -> np.ndarray:
    """The estimate's response on the window bins (scaled, n_rows x n) to ``n`` draws of
    white input noise.

    Parameters
    ----------
    prob : HTFProblem
    g : ndarray (n_values,)
        The estimate's ``Gt`` (:meth:`HTFProblem.values`).
    variances : sequence of float
        Per record, the input noise variance per sample (input units squared).
    n : int
        Draws.
    seed : int

    Returns
    -------
    ndarray (n_rows, n)
        ``A_noise Gt`` in the scaled units of ``prob.Ys``: for each draw, white
        noise of each record's variance on its windows' samples, its modulated
        spectra (as the input's) through the estimate; 0 on steady windows.
    """
    rng = np.random.default_rng(seed)
    wp = 2 * np.pi / prob.period
    out = np.zeros((prob.n_rows, n), complex)
    offset = 0
    for w in prob.windows:
        m, var = len(w.Y), float(variances[w.group[0]])
        if var > 0 and not w.steady:
            Gw = window_gains(prob, g, w)
            scale = np.sqrt(var * prob.norm)
            for p in range(n):
                U = white_spectra(rng, w, prob.harmonics, wp, prob.fs, m)
                out[offset:offset + m, p] = scale * np.einsum("im,im->m", U, Gw)
        offset += m
    return out


def input_noise_level(prob: HTFProblem, g, variances) -> np.ndarray:
    """The expected ``|.|^2`` of :func:`input_noise_response` per row (n_rows,):
    ``s^2 L norm sum_i |G_i|^2``, the harmonics' input bins being independent."""
    out = np.zeros(prob.n_rows)
    offset = 0
    for w in prob.windows:
        m, var = len(w.Y), float(variances[w.group[0]])
        if var > 0 and not w.steady:
            Gw = window_gains(prob, g, w)
            out[offset:offset + m] = var * w.L * prob.norm * np.sum(np.abs(Gw) ** 2, axis=0)
        offset += m
    return out


def white_noise_parts(prob: HTFProblem, g, s2, input_variances, output_variances, n: int,
                      seed: int):
    """The white noise's part of a transient record's residual level ``s2`` (n_rows,),
    or None where it is below ``NOISE_SHARE`` of it.

    Returns
    -------
    e_in : ndarray (n_rows, n) or None
        Input-noise probes through the estimate ``g`` (:func:`input_noise_response`).
    s2_in, s2_out : ndarray (n_rows,)
        Per-row variance (scaled bin units) of the input noise's response
        (:func:`input_noise_level`) and of the white output noise (``L s^2`` per
        bin of an ``L``-sample window); the output floor only where the model's
        lines stay below a quarter of the sample rate (above, the floor holds
        response too).
    """
    fit = prob.fit_rows
    zero = np.zeros(prob.n_rows)
    s2_in = zero
    if input_variances is not None and max(input_variances) > 0:
        # smoothed as the residual's level is, which it is taken from
        s2_in = prob.smooth_rows(input_noise_level(prob, g, input_variances)) * fit
    s2_out = zero.copy()
    if output_variances is not None and prob.omega[-1] / (2 * np.pi) < prob.fs / 4:
        offset = 0
        for w in prob.windows:
            s2_out[offset:offset + len(w.Y)] = w.L * float(output_variances[w.group[0]]) * prob.norm
            offset += len(w.Y)
        s2_out *= fit
    level = np.mean(s2[fit])
    if np.mean(s2_in[fit]) < NOISE_SHARE * level:
        s2_in = zero
    if np.mean(s2_out[fit]) < NOISE_SHARE * level:
        s2_out = zero
    if not (s2_in.any() or s2_out.any()):
        return None
    e_in = (input_noise_response(prob, g, input_variances, n, seed) * fit[:, None]
            if s2_in.any() else None)
    return e_in, s2_in, s2_out


PROBE_CHUNK = 8  # probes pushed through at a time: their solutions are n_unknowns long


def _propagate(prob, alpha, z, scale):
    """Variance of ``G`` on the grid from bin perturbations ``z * scale[:, None]`` (n_rows,
    n) pushed through."""
    total = 0.0
    for a in range(0, z.shape[1], PROBE_CHUNK):
        zs = z[:, a:a + PROBE_CHUNK] * scale[:, None]
        th, ch = prob.solve(alpha, prob.rhs(zs), overwrite_rhs=True)
        total = total + prob.value_power(th, ch)
        del th  # before the next chunk's right-hand sides are made
    var = total / z.shape[1]
    return grid_variance(prob, var), var


def uncertainty(prob: HTFProblem, alpha: float, theta, cr, *, n_probes: int = 32, seed: int = 0,
                input_variances=None, output_variances=None) -> Uncertainty:
    """The standard deviations of the estimate ``theta`` (see the module docstring).

    The noise level of transient windows comes from the residual, divided
    by the fraction of a pure-noise record the fit leaves; the spread from
    random bin noise of that level pushed through the solver. With
    ``input_variances`` and ``output_variances`` (per record, white noise per
    sample on ``u`` and ``y``, their units squared; see
    :func:`white_noise_parts`) a transient record's noise and distortion are
    told apart.
    """
    # plug-in size of the penalty's bias: alpha K^-1 D^T D theta, the dense columns
    # eliminated; first, before the grid's variances (n_h x n_bins each) are made
    th_b, c_b = prob.solve(alpha, (alpha * prob.penalty_times(theta), np.zeros(2 * prob.n_c)),
                           overwrite_rhs=True)
    bias = prob.values(th_b, c_b)
    del th_b
    fit = prob.fit_rows
    probes = noise_probes(prob, max(8, n_probes // 4), seed + 1) * fit[:, None]
    Hz, tr = hat_applied(prob, alpha, probes, fit)
    leave = np.mean(np.abs(probes - Hz) ** 2, axis=1)  # diag (I - H)(I - H)^H
    del probes, Hz  # each set of probes goes once used: the solves' peak is without them
    r = (prob.Ys - prob.fitted(theta, cr)) * fit
    s2 = prob.smooth_rows(np.abs(r) ** 2) / np.maximum(prob.smooth_rows(leave), 1e-12)
    s2_noise = None
    steady = prob.steady_rows.any()
    if steady:
        s2 = np.where(prob.steady_rows, line_noise(prob), s2)
        s2_noise = period_noise(prob) if not (~prob.steady_rows & fit).any() else None
    s2 = np.where(fit & np.isfinite(s2), s2, 0.0)
    z = noise_probes(prob, n_probes, seed + 2)
    floors = (None if steady else
              white_noise_parts(prob, prob.values(theta, cr), s2, input_variances,
                                output_variances, n_probes, seed + 4))
    if floors is not None:
        e_in, s2_in, s2_out = floors
        s2_noise = s2_in + s2_out
        V_n = np.zeros(prob.active.shape)
        var_n = np.zeros(prob.n_values)
        if e_in is not None:
            V, v = _propagate(prob, alpha, e_in, np.ones(prob.n_rows))
            V_n += V
            var_n, V, e_in = var_n + v, None, None
        if s2_out.any():
            V, v = _propagate(prob, alpha, z, np.sqrt(s2_out))
            V_n += V
            var_n, V = var_n + v, None
        z = None
        V_nl, var_nl = _propagate(prob, alpha, noise_probes(prob, n_probes, seed + 3),
                                  np.sqrt(np.maximum(s2 - s2_noise, 0.0)))
        G_std, var = np.sqrt(V_n + V_nl), var_n + var_nl
        G_noise, G_nl = np.sqrt(V_n, out=V_n), np.sqrt(V_nl, out=V_nl)  # the grid's size each
        s2_noise = np.minimum(s2_noise, s2)
        separation = ("transient record: white noise measured above the band (input noise "
                      "probed through the estimate, output noise), the rest of the residual "
                      "taken for distortion")
    elif s2_noise is None:
        V, var = _propagate(prob, alpha, z, np.sqrt(s2))
        G_std, G_noise, G_nl = np.sqrt(V, out=V), None, None
        separation = ("steady blocks, one per realisation: noise and odd distortion measured "
                      "together on the detection lines, not apart (P >= 2 blocks separate them)"
                      if steady else "transient record: noise and distortion lumped in one residual")
    else:
        s2_noise = np.where(fit, s2_noise, 0.0)
        V_n, var_n = _propagate(prob, alpha, z, np.sqrt(s2_noise))
        s2_nl = np.maximum(s2 - s2_noise, 0.0)
        zs = _shared_probes(prob, n_probes, seed + 3)
        V_nl, var_nl = _propagate(prob, alpha, zs, np.sqrt(s2_nl))
        G_std, var = np.sqrt(V_n + V_nl), var_n + var_nl
        G_noise, G_nl = np.sqrt(V_n, out=V_n), np.sqrt(V_nl, out=V_nl)
        separation = ("steady blocks with P >= 2 per realisation: noise from block-to-block "
                      "differences, odd distortion from the detection lines less the noise")
    ok = var > 0
    bias_over_std = float(np.median(np.abs(bias[ok]) / np.sqrt(var[ok]))) if ok.any() else float("nan")
    return Uncertainty(G_std, G_noise, G_nl, s2, s2_noise, tr, bias_over_std, separation)


def grid_variance(prob, var):
    """Variance of ``G = Gt / d`` on the grid from the variance of ``Gt``."""
    V = np.zeros(prob.active.shape)
    V[prob.active] = var[prob.fine_index[prob.active]]
    return V / np.abs(prob.prior[None, :]) ** 2
