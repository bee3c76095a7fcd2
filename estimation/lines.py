"""What the output lines of a periodic experiment hold: linear response, noise, distortion.

On a steady-state odd multisine every output line is one of (see
:func:`estimation.spectra.line_reach`): a line the model fits (linear
response of a harmonic ``|k| <= N``, plus noise and odd distortion), a line
only harmonics beyond the model reach (truncation), a detection line (odd,
no input reaches it: noise and odd-order distortion), or an even line
(noise and even-order distortion); lines reached only through unknowns
outside the band (a wide band's ends) are in none of these. Their levels
per frequency band say what limits an estimate (SPEC 11): noise (average
more, raise the amplitude), nonlinear distortion (lower the amplitude, add
realisations) or truncation (more harmonics).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .problem import HTFProblem
from .spectra import DETECTION, EVEN, FIT, TRUNCATED

LEVELS = ("linear", "noise", "odd", "even", "truncated")
ADVICE = {"noise": "average more (more periods or a longer record) or raise the amplitude",
          "odd distortion": "lower the amplitude; realisations average it, periods do not",
          "truncation": "raise n_h (with n_h auto, its cap n_harmonics_max)",
          "noise and odd distortion": "record P >= 2 blocks per realisation to tell them apart",
          "distortion": "lower the amplitude, or raise n_h if the model truncates (the residual "
                        "less the white noise: distortion, truncation, noise that is not white)"}


@dataclass
class LineReport:
    """Rms line amplitudes (output units, e.g. m) per output-frequency band.

    Attributes
    ----------
    f_hz : ndarray
        Band centres (Hz), bands ``bin_hz`` wide.
    linear : ndarray
        Lines the model fits: linear response (plus noise and odd distortion).
    noise : ndarray
        Noise from block-to-block differences; NaN when not separated.
    odd : ndarray
        Detection lines: noise plus odd-order distortion.
    even : ndarray
        Even lines: noise plus even-order distortion.
    truncated : ndarray
        Lines only harmonics beyond the model reach.
    band_hz : float
        Input band: the limit statement looks at output frequencies below it.
    limit : str
        One line: which level limits the estimate, and what to change.
    """

    f_hz: np.ndarray
    linear: np.ndarray
    noise: np.ndarray
    odd: np.ndarray
    even: np.ndarray
    truncated: np.ndarray
    band_hz: float
    limit: str = ""

    def to_arrays(self) -> dict:
        """``lines_*`` arrays for an ``.npz``."""
        out = {f"lines_{k}": getattr(self, k) for k in ("f_hz",) + LEVELS}
        out["lines_band_hz"] = self.band_hz
        out["lines_limit"] = self.limit
        return out

    @classmethod
    def from_arrays(cls, f) -> "LineReport":
        return cls(*(np.asarray(f[f"lines_{k}"], float) for k in ("f_hz",) + LEVELS),
                   float(f["lines_band_hz"]), str(f["lines_limit"]))

    def plot(self, ax=None):
        """The levels over frequency on a log scale; returns the axes."""
        import matplotlib.pyplot as plt

        if ax is None:
            _, ax = plt.subplots(figsize=(8, 4))
        styles = {"linear": ("k", "linear response (fitted lines)"),
                  "noise": ("C0", "noise (block-to-block)"),
                  "odd": ("C3", "detection lines: noise + odd distortion"),
                  "even": ("C1", "even lines: noise + even distortion"),
                  "truncated": ("C2", "lines only harmonics beyond n_h reach")}
        for name, (color, label) in styles.items():
            v = getattr(self, name)
            if np.any(np.isfinite(v) & (v > 0)):
                ax.semilogy(self.f_hz, v, ".-", color=color, ms=3, lw=1, label=label)
        ax.axvline(self.band_hz, color="0.7", lw=0.8)
        ax.set_xlabel("output frequency (Hz)")
        ax.set_ylabel("rms line amplitude")
        import textwrap
        ax.set_title("\n".join(textwrap.wrap(self.limit, 110)), fontsize=8)
        ax.legend(fontsize=7)
        return ax


def line_report(prob: HTFProblem, noise_variance=None, *, bin_hz: float = 0.25,
                band_hz: float | None = None) -> LineReport:
    """The :class:`LineReport` of the steady windows of ``prob``.

    ``noise_variance``: per-row noise variance (scaled bin units) from
    :func:`estimation.uncertainty.period_noise`, or None. ``band_hz``: the
    input band (default: the highest fitted line of harmonic 0).
    """
    if not (np.isfinite(bin_hz) and bin_hz > 0):
        raise ValueError(f"bin_hz={bin_hz} must be > 0 (Hz)")
    kinds, f, amp2, noise2, reach = [], [], [], [], []
    offset = 0
    for w in prob.windows:
        m = len(w.Y)
        if w.steady:
            scale = 4.0 / (prob.norm * w.L ** 2)  # |Ys|^2 -> squared sinusoid amplitude
            kinds.append(w.kind)
            reach.append(w.reach)
            f.append(np.arange(m) * prob.fs / w.L)
            amp2.append(np.abs(prob.Ys[offset:offset + m]) ** 2 * scale)
            noise2.append(np.full(m, np.nan) if noise_variance is None
                          else noise_variance[offset:offset + m] * scale)
        offset += m
    if not kinds:
        raise ValueError("a line report needs steady-state windows (a periodic experiment)")
    kinds, f, amp2, noise2, reach = map(np.concatenate, (kinds, f, amp2, noise2, reach))
    if band_hz is None:
        band_hz = float(np.max(f[(kinds == FIT) & (reach == 0)], initial=f.max()))
    edges = np.arange(0.0, f.max() + bin_hz, bin_hz)
    idx = np.digitize(f, edges) - 1
    n = len(edges) - 1

    def banded(values, sel):
        s = np.bincount(idx[sel], values[sel], minlength=n)[:n]
        c = np.bincount(idx[sel], minlength=n)[:n]
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.sqrt(np.where(c > 0, s / np.maximum(c, 1), np.nan))

    finite = np.isfinite(noise2)
    levels = dict(linear=banded(amp2, kinds == FIT),
                  noise=banded(np.where(finite, noise2, 0), finite & (kinds == FIT)) if finite.any()
                  else np.full(n, np.nan),
                  odd=banded(amp2, kinds == DETECTION), even=banded(amp2, kinds == EVEN),
                  truncated=banded(amp2, kinds == TRUNCATED))
    rep = LineReport(0.5 * (edges[:-1] + edges[1:]), *(levels[k] for k in LEVELS), float(band_hz))
    rep.limit = limit_statement(rep)
    return rep


def limit_statement(rep: LineReport) -> str:
    """One line naming what limits the estimate: the largest of noise, odd distortion
    (detection level less the noise), medians over the input band, and truncation, the
    rms excess of the truncated lines over the detection lines of the same bands
    (harmonics beyond ``N`` put their output near ``k / T``, far above the input band)."""
    inb = rep.f_hz <= rep.band_hz

    def med(v, sel=inb):
        v = v[sel & np.isfinite(v)]
        return float(np.median(v)) if v.size else float("nan")

    lin, noise, odd, even = (med(getattr(rep, k)) for k in LEVELS[:4])
    # truncated lines hold noise and odd distortion too: what stands above the detection
    # lines of the same band is the output the model leaves out
    # (powers pooled over those bands before the floor is taken off: band by band the
    # difference of two noisy levels would be biased upwards)
    both = np.isfinite(rep.truncated) & np.isfinite(rep.odd)
    trunc = (float(np.sqrt(max(np.mean(rep.truncated[both] ** 2) - np.mean(rep.odd[both] ** 2), 0.0)))
             if both.any() else float("nan"))
    if np.isfinite(noise):
        nl = float(np.sqrt(max(odd ** 2 - noise ** 2, 0.0))) if np.isfinite(odd) else float("nan")
        cands = {"noise": noise, "odd distortion": nl, "truncation": trunc}
    else:
        cands = {"noise and odd distortion": odd, "truncation": trunc}
    cands = {k: v for k, v in cands.items() if np.isfinite(v)}
    if not cands:
        return "no detection or truncation lines: nothing to say what limits the estimate"
    worst = max(cands, key=cands.get)
    parts = ", ".join(f"{k} {v:.2g}" for k, v in cands.items())
    return (f"limited by {worst} (median line rms below {rep.band_hz:.3g} Hz: linear {lin:.2g}, "
            f"{parts}, even distortion + noise {even:.2g}): {ADVICE[worst]}")


def std_limit_statement(G_std_noise, G_std_nonlinear, identified) -> str:
    """One line naming the larger part of ``G_std`` where no line report says it (a
    transient record with white noise measured above its band): medians over the
    ``identified`` values, and what to change."""
    noise = float(np.median(G_std_noise[identified]))
    other = float(np.median(G_std_nonlinear[identified]))
    worst = "noise" if noise >= other else "distortion"
    return (f"limited by {worst} (median G_std: white noise {noise:.2g}, the rest of the "
            f"residual {other:.2g}): {ADVICE[worst]}")
