"""Identified against model-based HTF, harmonic by harmonic."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from estimation import HTF


@dataclass
class HarmonicError:
    """The error of one harmonic ``G_k``: the median of ``|G_id - G_ref| / |G_ref|`` and
    the largest ``|G_id - G_ref|`` divided by the peak of ``|G_ref,k|``."""

    k: int
    median_relative_error: float
    error_over_peak: float


@dataclass
class HTFComparison:
    """What :func:`compare_htfs` found: ``band_hz`` (input frequencies compared, Hz) and
    ``per_harmonic`` (:class:`HarmonicError`, in order of ``k``)."""

    band_hz: float
    per_harmonic: list = field(default_factory=list)

    def harmonic(self, k: int) -> HarmonicError:
        """The error of ``G_k``; KeyError if it was not compared."""
        for r in self.per_harmonic:
            if r.k == k:
                return r
        raise KeyError(f"harmonic {k} was not compared (|k| <= {len(self.per_harmonic) // 2})")

    def to_dict(self) -> dict:
        return {"band_hz": self.band_hz, "per_harmonic": [dataclasses.asdict(r) for r in self.per_harmonic]}


def compare_htfs(identified: HTF, reference: HTF, *, band_hz: float,
                 n_points: int = 2001) -> HTFComparison:
    """Relative error ``|G_id - G_ref| / |G_ref|`` over input frequencies ``|nu| <= band_hz``,
    for the harmonics both HTFs hold."""
    wp = 2 * np.pi / reference.period
    nu = 2 * np.pi * np.linspace(-band_hz, band_hz, n_points)
    N = min(identified.n_harmonics, reference.n_harmonics) // 2
    rows = []
    for k in range(-N, N + 1):
        w = nu + k * wp
        g_ref = reference.evaluate(k, w)
        g_id = identified.evaluate(k, w)
        ok = np.abs(g_ref) > 0
        err = np.abs(g_id - g_ref)
        rows.append(HarmonicError(k, float(np.median(err[ok] / np.abs(g_ref[ok]))),
                                  float(err.max() / np.abs(g_ref).max())))
    return HTFComparison(band_hz, rows)


def plot_comparison(identified: HTF, reference: HTF, *, band_hz: float, harmonics=(-1, 0, 1, 2),
                    ax=None, label="identified"):
    """``|G_k|`` of both over output frequency, and the relative error, per harmonic.

    ``ax``: a (2, len(harmonics)) array of axes to draw on. Returns the axes.
    """
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(2, len(harmonics), figsize=(3.4 * len(harmonics), 5.5), squeeze=False)
    wp = 2 * np.pi / reference.period
    nu = 2 * np.pi * np.linspace(-band_hz, band_hz, 2001)
    for c, k in enumerate(harmonics):
        w = nu + k * wp
        g_ref = reference.evaluate(k, w)
        g_id = identified.evaluate(k, w)
        f = w / (2 * np.pi)
        ax[0, c].semilogy(f, np.abs(g_ref), "k", lw=1.2, label="model-based")
        ax[0, c].semilogy(f, np.abs(g_id), "--", lw=1, label=label)
        ax[1, c].semilogy(f, np.abs(g_id - g_ref) / np.abs(g_ref), lw=0.8)
        ax[0, c].set_title(f"G_{k}")
        ax[1, c].set_xlabel("output frequency (Hz)")
    ax[0, 0].set_ylabel("|G_k| (m/N)")
    ax[1, 0].set_ylabel("relative error")
    ax[0, 0].legend(fontsize=8)
    return ax


def band_coverage(identified: HTF, reference: HTF, *, k_max: int = 2, f_lo_hz: float = 0.3,
                  f_hi_hz: float = 4.5, sigmas: float = 2.0, std: str = "total") -> float:
    """Fraction of ``reference`` values within ``sigmas G_std`` of ``identified``.

    Over the identified grid points of harmonics ``|k| <= k_max`` whose input
    frequency ``|w - k wp| / 2 pi`` lies in ``[f_lo_hz, f_hi_hz]``. For a
    complex Gaussian error of that std, 2 sigma covers ``1 - exp(-4) = 98.2 %``.
    ``std="noise"`` takes the noise's part ``G_std_noise`` instead of the total.
    """
    if std not in ("total", "noise"):
        raise ValueError(f"std={std!r} must be 'total' or 'noise'")
    G_std = identified.G_std if std == "total" else identified.G_std_noise
    if G_std is None:
        raise ValueError(f"the identified HTF has no G_std{'' if std == 'total' else '_noise'}")
    hits, n = 0, 0
    for k in range(-k_max, k_max + 1):
        i = k + identified.n_harmonics // 2
        nu = np.abs(identified.omega - k * identified.omega_p) / (2 * np.pi)
        sel = (nu >= f_lo_hz) & (nu <= f_hi_hz) & identified.identified[i]
        err = np.abs(identified.G[i, sel] - reference.evaluate(k, identified.omega[sel]))
        hits += int(np.sum(err <= sigmas * G_std[i, sel]))
        n += int(sel.sum())
    if n == 0:
        raise ValueError(f"no identified value of |k| <= {k_max} in {f_lo_hz}-{f_hi_hz} Hz")
    return hits / n
