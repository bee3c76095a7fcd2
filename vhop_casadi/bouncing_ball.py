"""A ball bouncing on a sinusoidally vibrating table: the second built-in hybrid model.

The table's height is ``s(t) = A sin(wp t)`` (m), ``wp = 2 pi / T``. The state
is relative to the table, ``x = [z, zd]``: the ball's height above the table
and its velocity relative to it (m, m/s). The input ``uc`` (N) is a vertical
force on the ball of mass ``m``; the output is ``y = z``.

- flight: ``zdd = -g - s''(t) + uc / m = -g + A wp^2 sin(wp t) + uc / m``;
- impact (flight -> flight): ``z`` crosses zero downward; Newton's
  restitution ``zd <- -e zd``.

With the clock ``c = [cos(wp t), sin(wp t)]`` every function is affine, so the
exact simulator and the closed-form model-based HTF apply. The period-1 orbit
(one impact per period, at phase ``phi = wp t_i``) has the table velocity
``A wp cos(phi) = (1 - e) g T / (2 (1 + e))`` at impact
(:func:`impact_phase`).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import casadi as ca
import numpy as np

from .hybrid import HybridModel, Mode, ParameterError, Transition, symbols

STATE_NAMES = ("z", "zd")


@dataclass(frozen=True)
class BallParams:
    """Parameters of the bouncing ball.

    Parameters
    ----------
    e : float
        Coefficient of restitution, in (0, 1).
    A : float
        Table amplitude (m).
    period : float
        Table period ``T`` (s).
    m : float
        Ball mass (kg); scales the input force only.
    g : float
        Gravity (m/s^2).
    """

    e: float = 0.5
    A: float = 0.08
    period: float = 0.5
    m: float = 1.0
    g: float = 9.81

    def __post_init__(self):
        for name in ("A", "period", "m", "g"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ParameterError(f"{name}={value} must be a finite number > 0")
        if not (np.isfinite(self.e) and 0 < self.e < 1):
            raise ParameterError(f"e={self.e} must be in (0, 1)")

    @property
    def omega_p(self) -> float:
        """Table angular frequency (rad/s)."""
        return 2.0 * np.pi / self.period

    def to_dict(self) -> dict:
        return asdict(self)


def ball_model(params: BallParams | None = None) -> HybridModel:
    """Build the bouncing ball as a :class:`HybridModel` (one mode, one self-transition)."""
    p = BallParams() if params is None else params
    x, uc, c = symbols(2)
    z, zd = x[0], x[1]
    args, names = [x, uc, c], ["x", "uc", "c"]
    flow = ca.vertcat(zd, -p.g + p.A * p.omega_p ** 2 * c[1] + uc / p.m)
    impact = Transition("impact", "flight", "flight",
                        ca.Function("g_impact", args, [z], names, ["g"]),
                        ca.Function("r_impact", [x], [ca.vertcat(z, -p.e * zd)], ["x"], ["x_plus"]))
    # a drop from 0.5 m at rest relative to the table reaches the period-1 orbit at the
    # defaults (from 0.2 m or 1 m it chatters: the ball comes to rest on the table)
    return HybridModel(name="bouncing-ball", state_names=STATE_NAMES,
                       modes=(Mode("flight", ca.Function("f_flight", args, [flow], names, ["xdot"])),),
                       transitions=(impact,), output=ca.Function("y", [x], [z], ["x"], ["y"]),
                       period=p.period, initial_state=(np.array([0.5, 0.0]), "flight"),
                       metadata={"params": p.to_dict()})


def impact_phase(params: BallParams | None = None) -> float:
    """Impact phase ``phi`` (rad, in (0, pi/2)) of the period-1 orbit, the table rising.

    Over one period the ball returns to the table (``v+ = g T / 2`` absolute)
    and restitution gives ``v+ - A wp cos(phi) = e g T / (1 + e)``, so
    ``cos(phi) = (1 - e) g T / (2 (1 + e) A wp)``. Of the two roots ``+-phi``
    the one with the table rising (``+phi``) can be stable.

    Raises ParameterError (a ValueError) when ``A`` is too small for a period-1 orbit (``cos phi > 1``).
    """
    p = BallParams() if params is None else params
    cos_phi = (1 - p.e) * p.g * p.period / (2 * (1 + p.e) * p.A * p.omega_p)
    if cos_phi > 1:
        raise ParameterError(f"A={p.A} m is too small for a period-1 orbit: it needs "
                         f"A >= {p.A * cos_phi:.6g} m")
    return float(np.arccos(cos_phi))


def period_one_state(params: BallParams | None = None) -> tuple:
    """``(x(0), t_i)``: the period-1 orbit's state at ``t = 0`` and its impact time (s).

    From the closed form of :func:`impact_phase`: the ball leaves the table at
    ``t_i - T`` with absolute velocity ``g T / 2`` and flies a parabola.
    """
    p = BallParams() if params is None else params
    phi = impact_phase(p)
    T, w = p.period, p.omega_p
    t_i = phi / w
    tau = T - t_i  # time since the last impact at t = 0
    v_plus = p.g * T / 2
    z0 = p.A * np.sin(phi) + v_plus * tau - p.g * tau ** 2 / 2
    zd0 = v_plus - p.g * tau - p.A * w
    return np.array([z0, zd0]), t_i
