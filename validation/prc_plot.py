"""The phase response curve of a hopper that keeps its own time."""
from __future__ import annotations

import matplotlib.pyplot as plt


def plot_prc(prc, lc=None, ax=None):
    """Draw ``prc`` (:class:`~vhop_casadi.own_time.PhaseResponse`): the asymptotic advance (ms
    per N s of impulse) against the time since touchdown (s), with the orbit ``lc``'s events."""
    if ax is None:
        ax = plt.figure(figsize=(7, 3.5)).add_subplot()
    ax.plot(prc.time_since_reset_s, 1e3 * prc.phase_shift_s_per_Ns, color="C0")
    ax.axhline(0.0, color="0.6", lw=0.8)
    if lc is not None:
        for kind, t in lc.events:
            ax.axvline(t, color="C3", ls="--", lw=0.8)
            ax.annotate(kind, (t, 0), xytext=(3, 5), textcoords="offset points", color="C3")
    ax.set_xlim(0, prc.period)
    ax.set_xlabel("time since touchdown (s)")
    ax.set_ylabel("phase advance (ms per N s)")
    ax.set_title(f"phase response, period {prc.period:.4f} s")
    return ax
