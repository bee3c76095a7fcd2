"""Figure 5 of the paper: the VHOP limit cycle, stance and flight coloured."""
from __future__ import annotations

import numpy as np


def orbit_title(lc) -> str:
    """``"VHOP limit cycle, T = 0.33 s (hopping)"`` for a :class:`~vhop_casadi.LimitCycle`."""
    return f"VHOP limit cycle, T = {lc.period:g} s ({lc.orbit})"


def plot_orbit(traj, ax=None, title: str = "VHOP limit cycle"):
    """Draw one period of an orbit, ``traj = lc.trajectory(fs)``, as ``(h, hd)`` and ``h, ht(t)``.

    Stance is red and flight blue, as in the paper. ``ax``: two axes.
    Returns the axes.
    """
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(1, 2, figsize=(10, 4))
    colours = {"stance": "tab:red", "flight": "tab:blue"}
    for name in traj.mode_names:
        sel = np.where(traj.mode == traj.mode_names.index(name), 1.0, np.nan)
        c = colours.get(name)
        ax[0].plot(traj.state("h") * sel, traj.state("hd") * sel, color=c, label=name)
        ax[1].plot(traj.t, traj.state("h") * sel, color=c, label=f"h ({name})")
        ax[1].plot(traj.t, traj.state("ht") * sel, color=c, ls="--")
    ax[0].set_xlabel("body height h (m)")
    ax[0].set_ylabel("body velocity dh/dt (m/s)")
    ax[0].legend()
    ax[1].set_xlabel("time in cycle (s)")
    ax[1].set_ylabel("h (solid), toe height ht (dashed) (m)")
    ax[0].set_title(title)
    return ax
