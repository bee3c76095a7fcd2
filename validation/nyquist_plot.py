"""The harmonic Nyquist plot of a feedback around an HTF: the eigenloci of ``H(nu) D(nu)``."""
from __future__ import annotations

import numpy as np

from estimation.closed_loop import controller_matrices, harmonic_matrices


def plot_nyquist(htf, controller, *, gain=None, critical=None, n_nu: int = 400, ax=None):
    """The eigenvalues of ``H(nu) D(nu)`` for ``nu`` over ``[0, wp)`` (``controller``'s gain
    taken as 1), the points ``-1/K`` of ``gain`` and of the :class:`CriticalGain` list
    ``critical``: a locus through ``-1/K`` is a closed-loop multiplier ``exp(j nu T)`` on the
    unit circle. Returns the axes."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(6, 5))
    d = controller.with_gain(1.0)
    nu = htf.omega_p * np.arange(n_nu) / n_nu
    L = harmonic_matrices(htf, nu) * controller_matrices(htf, d, nu)[:, None, :]
    lam = np.linalg.eigvals(L)
    big = np.abs(lam) > 1e-3 * np.max(np.abs(lam))  # the loci near 0 crowd the plot
    sc = ax.scatter(lam.real[big], lam.imag[big], c=np.broadcast_to(nu[:, None] / (2 * np.pi),
                    lam.shape)[big], s=2, cmap="viridis")
    plt.colorbar(sc, ax=ax, label="nu (Hz)")
    for c in critical or []:
        ax.plot(-1 / c.gain, 0, "rx", ms=9)
        ax.annotate(f"K = {c.gain:.4g}", (-1 / c.gain, 0), textcoords="offset points",
                    xytext=(4, 6), color="r", fontsize=8)
    if gain:
        ax.plot(-1 / gain, 0, "k+", ms=12, label=f"-1/K, K = {gain:g}")
        ax.legend(loc="best", fontsize=8)
    ax.axhline(0, color="0.7", lw=0.5)
    ax.axvline(0, color="0.7", lw=0.5)
    ax.set_xlabel("Re eig(H D)")
    ax.set_ylabel("Im eig(H D)")
    ax.set_title("harmonic Nyquist plot")
    return ax
