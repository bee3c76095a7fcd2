"""Residues on the Floquet poles that factor as an LTP system's do (SPEC 11).

A Floquet mode of exponent ``lambda`` obeys ``z' = lambda z + b(t) u`` and
reaches the output as ``c(t) z``. With ``b(t) = sum_l b_l e^{j l wp t}`` and
``c(t) = sum_m c_m e^{j m wp t}``, an input at ``nu`` reaches the output at
``w = nu + k wp`` through

    sum_m c_m b_(k-m) / (j w - lambda - j m wp),

so the residue of ``G_k`` (a function of the output frequency ``w``) on the
pole ``lambda + j m wp`` is ``c_m b_(k-m)``: per exponent, the residues of
every ``(k, m)`` form a rank-one matrix in ``(m, l = k - m)``. The saltation
at an event makes ``b`` and ``c`` impulsive, not the product less so. Free
residues per ``(k, m)`` spend one complex unknown on each; the factored form
spends one on each ``c_m`` or ``b_l`` (on the VHOP's multisine at n_h 15, 45
residues inside their bands come down to 17 unknowns).

The factors are fitted to free residues, weighted by their variances, by
alternating least squares; the side with fewer values (here the ``b_l``:
the input reaches the mode through few harmonics) is then held, and the
estimate is solved again with the other side's values as unknowns, which
keeps it linear. Residues on poles outside their harmonic's band (the
``RESIDUE_MARGIN_HZ`` margin of :mod:`estimation.problem`) stand in for what
lies past the band as much as for the pole, and stay free.
"""
from __future__ import annotations

import numpy as np

ALS_ITERATIONS = 500  # alternating sweeps at most
ALS_TOLERANCE = 1e-12  # relative change of the fitted residues that ends them


def rank_one_factors(m, l, r, weights):
    """``(c, b)`` minimising ``sum w |r - c_m b_l|^2`` over the values ``(m, l)`` given.

    Parameters
    ----------
    m, l : array of int (n,)
        Each residue's output-side index ``m`` and input-side index ``l = k - m``.
    r : array of complex (n,)
        The residues.
    weights : array of float (n,)
        Their weights (inverse variances), > 0.

    Returns
    -------
    c, b : arrays of complex
        Indexed by ``np.unique(m)`` and ``np.unique(l)``; ``b`` is 1 at the ``l`` whose
        products carry the most weighted power.
    """
    ms, mi = np.unique(m, return_inverse=True)
    ls, li = np.unique(l, return_inverse=True)
    b = np.zeros(len(ls), complex)
    power = np.bincount(li, weights * np.abs(r) ** 2, len(ls))
    b[np.argmax(power)] = 1.0
    fit = np.zeros_like(r)
    for _ in range(ALS_ITERATIONS):
        c = (np.bincount(mi, (weights * np.conj(b[li]) * r).real, len(ms))
             + 1j * np.bincount(mi, (weights * np.conj(b[li]) * r).imag, len(ms)))
        c /= np.maximum(np.bincount(mi, weights * np.abs(b[li]) ** 2, len(ms)), 1e-300)
        b = (np.bincount(li, (weights * np.conj(c[mi]) * r).real, len(ls))
             + 1j * np.bincount(li, (weights * np.conj(c[mi]) * r).imag, len(ls)))
        b /= np.maximum(np.bincount(li, weights * np.abs(c[mi]) ** 2, len(ls)), 1e-300)
        top = np.argmax(np.bincount(li, weights * np.abs(b[li] * c[mi]) ** 2, len(ls)))
        c, b = c * b[top], b / b[top]
        new = c[mi] * b[li]
        done = np.linalg.norm(new - fit) <= ALS_TOLERANCE * np.linalg.norm(new)
        fit = new
        if done:
            break
    return c, b


def exponent_families(exponents) -> np.ndarray:
    """A family index per exponent (rad/s): exponents closer than half their decay
    rate ``|Re lambda|`` are one mode. A real multiplier estimated with a small
    imaginary part puts its pole and the mirror image a hair apart, and their two
    columns are one pole to the data: only their sum is fitted."""
    lam = np.asarray(exponents, complex)
    family = np.arange(len(lam))
    for a in range(len(lam)):
        for b in range(a):
            if abs(lam[a] - lam[b]) < 0.5 * min(abs(lam[a].real), abs(lam[b].real)):
                family[family == family[a]] = family[b]
    return np.unique(family, return_inverse=True)[1]


def factored_residue_map(labels, residues, covariance, exponents):
    """The map ``T`` (n_res, n_unknowns) of the factored residues, ``r = T p``, or None.

    Parameters
    ----------
    labels : array of int (n_res, 4)
        Per residue: harmonic ``k``, exponent index (into ``exponents``), pole index
        ``m`` (the pole is ``lambda + j m wp``), and 1 if the pole lies inside the
        harmonic's band.
    residues : array of complex (n_res,)
        Free residues of an estimate.
    covariance : array of float (2 n_res, 2 n_res)
        The covariance of their (Re, Im) pairs (any common scale).
    exponents : array of complex
        The Floquet exponents (rad/s) the labels index.

    Returns
    -------
    T : array of complex, or None
        Per mode (see :func:`exponent_families`; the residues of one mode's
        coinciding poles are fitted as their sum and share it equally), the side of
        ``(c_m, b_l)`` with fewer values is held at its fitted values and the other
        becomes the unknowns; residues outside their band keep a free unknown each.
        None where nothing would factor (no mode with more residues inside than its
        two sides have values).
    """
    labels = np.asarray(labels, int).reshape(-1, 4)
    r = np.asarray(residues, complex)
    C = np.asarray(covariance, float)
    if not (len(labels) == len(r) and C.shape == (2 * len(r), 2 * len(r))):
        raise ValueError(f"labels ({len(labels)} rows), residues ({len(r)}) and covariance "
                         f"({C.shape}) must describe the same residues")
    k, e, m, inside = labels.T
    family = exponent_families(exponents)[e]
    rows, cols, vals = [], [], []
    n = 0
    for fam in np.unique(family):
        sel = np.flatnonzero((family == fam) & (inside == 1))
        # one entry per (k, m): the sum over the mode's coinciding poles
        keys, group = np.unique(np.c_[k[sel], m[sel]], axis=0, return_inverse=True)
        group = group.ravel()
        if len(keys) <= len(np.unique(keys[:, 1])) + len(np.unique(keys[:, 0] - keys[:, 1])) - 1:
            continue  # no fewer unknowns than entries: they stay free
        R = np.zeros(len(keys), complex)
        np.add.at(R, group, r[sel])
        var = np.zeros(len(keys))
        for g in range(len(keys)):
            j = sel[group == g]
            idx = np.concatenate([2 * j, 2 * j + 1])
            var[g] = C[np.ix_(idx, idx)].sum() - 2 * C[np.ix_(2 * j, 2 * j + 1)].sum()
        if np.any(~np.isfinite(var)) or np.any(var <= 0):
            raise ValueError("the residues' variances must be finite and > 0")
        mm, ll = keys[:, 1], keys[:, 0] - keys[:, 1]
        c, b = rank_one_factors(mm, ll, R, 1.0 / var)
        mi = np.unique(mm, return_inverse=True)[1]
        li = np.unique(ll, return_inverse=True)[1]
        share = 1.0 / np.bincount(group)[group]
        if len(b) <= len(c):  # b held, the c_m unknown
            cols.append(n + mi[group]), vals.append(b[li[group]] * share)
            n += len(c)
        else:
            cols.append(n + li[group]), vals.append(c[mi[group]] * share)
            n += len(b)
        rows.append(sel)
    if not rows:
        return None
    done = np.zeros(len(r), bool)
    done[np.concatenate(rows)] = True
    free = np.flatnonzero(~done)
    rows.append(free), cols.append(n + np.arange(len(free))), vals.append(np.ones(len(free)))
    n += len(free)
    T = np.zeros((len(r), n), complex)
    T[np.concatenate(rows), np.concatenate(cols)] = np.concatenate(vals)
    return T
