"""Dropped samples: the output a logger did not keep, as unknowns of the estimate (SPEC 13).

A record's missing samples (:attr:`~estimation.record.Record.missing`) have a known
input (the design's) and an unknown output. Taken as unknowns of the least squares,
their values at the optimum are the model's own output there: the fitted response
plus what the model leaves (noise, drift, offset) as it runs through the gap. The
estimate alternates the two (expectation-maximisation for a Gaussian least squares):
a first pass with the gaps bridged by straight lines, then each gap filled with the
first estimate's prediction plus the residual bridged across it, and a second pass.
The fill is never data: it only keeps the windows' DFTs whole, and after the second
pass it moves the estimate by less than its noise (0.1 % of the samples dropped in
bursts of 20 on the 440 s VHOP multisine).
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .record import Record, RecordError


def bridged(x: np.ndarray, missing: np.ndarray) -> np.ndarray:
    """``x`` with its ``missing`` samples on straight lines between the kept ones either
    side (the first and last kept value beyond the ends)."""
    i = np.arange(len(x))
    out = x.copy()
    out[missing] = np.interp(i[missing], i[~missing], x[~missing])
    return out


def check_inputs(records) -> None:
    """Refuse a record whose input is missing anywhere (its dropped samples' input must
    come from the design it was made with)."""
    for r in records:
        bad = np.flatnonzero(~np.isfinite(r.u))
        if bad.size:
            raise RecordError(f"the record drops {r.n_missing} samples and its input is unknown at "
                              f"{bad.size} of them (first at t={r.t[bad[0]]:.6g} s): match it to "
                              "its design (Record.load(..., design=...), vhop identify --design) so "
                              "the input there is the design's")


def first_fill(rec: Record) -> Record:
    """``rec`` with its dropped outputs bridged (:func:`bridged`), for the first pass."""
    if rec.missing is None:
        return rec
    return dataclasses.replace(rec, y=bridged(rec.y, rec.missing), missing=np.zeros_like(rec.missing))


def refill(rec: Record, missing: np.ndarray | None, htf) -> Record:
    """``rec`` (filled) with its ``missing`` outputs the prediction of ``htf`` plus the
    residual bridged across each gap."""
    if missing is None:
        return rec
    yhat = htf.predict(rec.u, fs=rec.fs, t0=rec.t[0])
    r = rec.y - yhat
    y = yhat + bridged(np.where(missing, np.nan, r), missing)
    return dataclasses.replace(rec, y=y)
