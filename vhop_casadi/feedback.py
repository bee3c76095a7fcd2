"""A digital output feedback around a hybrid orbit: the closed loop's simulation, its period
map and its Floquet multipliers, and the gains where the orbit loses stability.

The controller samples the output deviation ``y[n] = C x(t_n) - y_lc(t_n)`` at the
simulator's rate and sets

    u[n] = r[n] - gain * y[n - delay_samples],

held first-order between samples like any input of :class:`~vhop_casadi.simulate.Simulator`
(``u`` on ``[t_n, t_{n+1}]`` runs from ``u[n]`` to ``u[n+1]``, which needs ``y[n + 1 - d]``
at ``t_n``: hence ``delay_samples >= 1``). On the orbit ``y = 0``, so the closed loop keeps
the open loop's orbit and only its multipliers move. The controller's memory (the last
``delay_samples`` outputs) is part of the closed loop's state: the period map acts on
``(x, y[n-1], ..., y[n-d])`` and has ``n_x + d`` multipliers.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import scipy.optimize

from .limit_cycle import LimitCycle
from .simulate import Simulator, Trajectory


@dataclass(frozen=True)
class OutputFeedback:
    """``u[n] = r[n] - gain * y[n - delay_samples]`` (``gain`` in N/m for the VHOP)."""

    gain: float
    delay_samples: int = 1

    def __post_init__(self):
        if not np.isfinite(self.gain):
            raise ValueError(f"gain={self.gain} must be finite")
        if not (isinstance(self.delay_samples, (int, np.integer)) and self.delay_samples >= 1):
            raise ValueError(f"delay_samples={self.delay_samples} must be an integer >= 1 (the "
                             "first-order hold needs the next sample's input one sample ahead)")


def samples_per_period(lc: LimitCycle, fs: float) -> int:
    """``P T fs`` as an int, or ValueError: a sampled controller is periodic with the orbit
    only when a period holds a whole number of samples."""
    n = lc.period * fs
    if abs(n - round(n)) > 1e-9 * n:
        raise ValueError(f"the orbit's period {lc.period} s holds {n:.6g} samples at fs={fs} Hz: "
                         "a sampled feedback is periodic with the orbit only for a whole number")
    return int(round(n))


class ClosedLoop:
    """The orbit ``lc`` under ``feedback``, simulated at ``fs`` (Hz).

    Parameters
    ----------
    lc : LimitCycle
        The open loop's orbit (also the closed loop's).
    feedback : OutputFeedback
    fs : float
        The controller's (and the simulator's) sample rate (Hz).
    """

    def __init__(self, lc: LimitCycle, feedback: OutputFeedback, fs: float = 1000.0):
        self.lc = lc
        self.feedback = feedback
        self.sim = Simulator(lc.model, fs)
        self.fs = self.sim.fs
        self.n_period = samples_per_period(lc, self.fs)
        t = np.arange(self.n_period) / self.fs
        self.y_orbit = lc.output_reference(t)  # one period, phase 0 first

    def simulate(self, n_samples: int, r=None, *, x0=None, mode: str | None = None,
                 memory=None) -> Trajectory:
        """``n_samples`` samples from phase 0 (``t = 0``), the reference ``r`` (N, samples).

        ``x0``, ``mode``: the state at ``t = 0`` (default: the orbit's); ``memory``: the
        controller's last outputs ``y[-1], ..., y[-d]`` (m, default 0). The trajectory's
        ``uc`` is the input the plant received.
        """
        d, K = self.feedback.delay_samples, self.feedback.gain
        n_samples = int(n_samples)
        if n_samples < 2:
            raise ValueError(f"n_samples={n_samples} must be >= 2")
        r = np.zeros(n_samples) if r is None else np.asarray(r, dtype=float)
        if r.shape != (n_samples,) or not np.all(np.isfinite(r)):
            raise ValueError(f"r must hold {n_samples} finite samples, got shape {r.shape}")
        x = self.lc.state0.copy() if x0 is None else np.asarray(x0, dtype=float).copy()
        mode = self.lc.modes[0] if mode is None else mode
        past = np.zeros(d) if memory is None else np.asarray(memory, dtype=float)
        if past.shape != (d,):
            raise ValueError(f"memory must hold delay_samples={d} outputs, got shape {past.shape}")
        C = self.lc.model.output_row
        h = 1.0 / self.fs
        # y[n - d] for n = 0..n_samples-1: the memory first (y[-d] .. y[-1]), then the samples
        ys = np.concatenate([past[::-1], np.zeros(n_samples)])
        X = np.empty((n_samples, self.lc.model.n_x))
        modes = np.empty(n_samples, dtype=np.int8)
        u = np.empty(n_samples)
        events = []
        X[0], modes[0] = x, self.lc.model.mode_index(mode)
        ys[d] = x @ C - self.y_orbit[0]
        u[0] = r[0] - K * ys[0]
        for n in range(n_samples - 1):
            u[n + 1] = r[n + 1] - K * ys[n + 1]
            step = self.sim.simulate(x, mode, 2, u[n:n + 2], t0=n * h)
            x, mode = step.x[-1], step.final_mode
            events.extend(step.events)
            X[n + 1], modes[n + 1] = x, self.lc.model.mode_index(mode)
            ys[d + n + 1] = x @ C - self.y_orbit[(n + 1) % self.n_period]
        t = np.arange(n_samples) * h
        return Trajectory(t, X, modes, u, events, self.lc.model.mode_names,
                          self.lc.model.state_names, mode)

    def with_feedback(self, feedback: OutputFeedback) -> "ClosedLoop":
        """The same orbit, simulator and rate under another ``feedback``."""
        other = copy.copy(self)
        other.feedback = feedback
        return other

    def output_deviation(self, traj: Trajectory) -> np.ndarray:
        """``y = C x - y_lc`` (m) of a closed-loop trajectory from phase 0."""
        idx = np.arange(len(traj.t)) % self.n_period
        return traj.x @ self.lc.model.output_row - self.y_orbit[idx]

    def period_map(self, z) -> np.ndarray:
        """``z = (x, y[-1], ..., y[-d])`` at phase 0 to the same one period later."""
        n_x, d = self.lc.model.n_x, self.feedback.delay_samples
        z = np.asarray(z, dtype=float)
        traj = self.simulate(self.n_period + 1, x0=z[:n_x], mode=self.lc.modes[0],
                             memory=z[n_x:])
        y = self.output_deviation(traj)
        return np.concatenate([traj.x[-1], y[-2:-2 - d:-1]])

    def monodromy(self, eps: float = 1e-6) -> np.ndarray:
        """The period map's Jacobian at the orbit by central differences of step ``eps``
        (m, m/s; relative to the state's scale 1), shape ``(n_x + d, n_x + d)``.

        States the orbit's first mode pins (``Mode.pinned``: the VHOP's toe in stance)
        cannot be perturbed: their columns are left zero (their multipliers are 0), as
        :func:`~vhop_casadi.stability.stability` projects them out.
        """
        n_x, d = self.lc.model.n_x, self.feedback.delay_samples
        z0 = np.concatenate([self.lc.state0, np.zeros(d)])
        free = np.ones(n_x + d, bool)
        free[list(self.lc.model.mode(self.lc.modes[0]).pinned)] = False
        J = np.zeros((n_x + d, n_x + d))
        for i in np.flatnonzero(free):
            e = np.zeros(n_x + d)
            e[i] = eps
            J[:, i] = (self.period_map(z0 + e) - self.period_map(z0 - e)) / (2 * eps)
        return J

    def multipliers(self, eps: float = 1e-6) -> np.ndarray:
        """The closed loop's Floquet multipliers, by decreasing modulus."""
        mu = np.linalg.eigvals(self.monodromy(eps))
        return mu[np.argsort(-np.abs(mu), kind="stable")]


@dataclass
class FeedbackSweep:
    """The closed loop over a grid of gains: ``rows`` (``gain``, ``multipliers`` by
    decreasing modulus, ``spectral_radius``, ``stable``) and the ``crossings`` located
    between them (see :func:`feedback_sweep`)."""

    rows: list
    crossings: list

    def to_dict(self) -> dict:
        from .continuation import multiplier_pairs

        rows = [dict(r, multipliers=multiplier_pairs(r["multipliers"])) for r in self.rows]
        cross = [dict(c, multiplier=c["multiplier"] if np.isreal(c["multiplier"])
                      else [c["multiplier"].real, c["multiplier"].imag]) for c in self.crossings]
        return {"rows": rows, "critical_gains": cross}


def feedback_sweep(lc: LimitCycle, gains, *, delay_samples: int = 1, fs: float = 1000.0,
                   xtol: float = 1e-6) -> FeedbackSweep:
    """The closed loop's multipliers at each of ``gains`` (an increasing grid) and the gains
    between them where a multiplier crosses the unit circle.

    The orbit is the same at every gain (the feedback of a deviation vanishes on it): the
    continuation in the gain is of the multipliers alone. A real multiplier crossing +1
    (``det(M - I)`` changes sign) or -1 (``det(M + I)``) is located by Brent's method to
    ``xtol`` relative; a complex pair (the spectral radius passes 1 with no real crossing)
    by the same on ``rho - 1``. Each crossing is a dict ``gain``, ``multiplier`` (1, -1 or
    the complex one) and ``stable_below`` (whether the orbit is stable on the lower side).
    """
    gains = np.asarray(gains, dtype=float)
    if gains.ndim != 1 or len(gains) < 2 or np.any(np.diff(gains) <= 0):
        raise ValueError(f"gains {gains} must be an increasing grid of at least 2 values")

    loop = ClosedLoop(lc, OutputFeedback(0.0, delay_samples), fs)  # the orbit's samples once

    def mono(K):
        return loop.with_feedback(OutputFeedback(float(K), delay_samples)).monodromy()

    def det_minus(K, s):
        M = mono(K)
        return float(np.linalg.det(M - s * np.eye(len(M))))

    def radius(K):
        return float(np.max(np.abs(np.linalg.eigvals(mono(K))))) - 1.0

    Ms = [mono(K) for K in gains]
    rows = []
    for K, M in zip(gains, Ms):
        mu = np.linalg.eigvals(M)
        mu = mu[np.argsort(-np.abs(mu), kind="stable")]
        rows.append({"gain": float(K), "multipliers": mu,
                     "spectral_radius": float(np.abs(mu[0])), "stable": bool(np.abs(mu[0]) < 1)})
    I = np.eye(len(Ms[0]))
    out = []
    for a, b, ra, rb, Ma, Mb in zip(gains[:-1], gains[1:], rows[:-1], rows[1:], Ms[:-1], Ms[1:]):
        found = False
        tol = xtol * max(abs(a), abs(b))
        for s in (1.0, -1.0):
            if np.linalg.det(Ma - s * I) * np.linalg.det(Mb - s * I) < 0:
                K = scipy.optimize.brentq(det_minus, a, b, args=(s,), xtol=tol)
                out.append({"gain": K, "multiplier": s, "stable_below": ra["stable"]})
                found = True
        if not found and ra["stable"] != rb["stable"]:
            K = scipy.optimize.brentq(radius, a, b, xtol=tol)
            mu = np.linalg.eigvals(mono(K))
            out.append({"gain": K, "multiplier": complex(mu[np.argmax(np.abs(mu))]),
                        "stable_below": ra["stable"]})
    return FeedbackSweep(rows, out)


def critical_feedback_gains(lc: LimitCycle, gains, *, delay_samples: int = 1,
                            fs: float = 1000.0, xtol: float = 1e-6) -> list:
    """The crossings of :func:`feedback_sweep` over ``gains``."""
    return feedback_sweep(lc, gains, delay_samples=delay_samples, fs=fs, xtol=xtol).crossings
