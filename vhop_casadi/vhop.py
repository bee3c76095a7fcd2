"""The vertical hopper (VHOP) of the paper, eqs. 13-16 and Table 1.

State ``x = [h, ht, hd, htd]``: body height, toe height and their velocities
(m, m/s). Actuator ``u(t) = a cos(wp t) + uc(t)`` (N). Leg force on the body
``F = k (l0 - (h - ht)) - d (hd - htd) + u``.

- flight: ``M hdd = -M g + F``, ``m htdd = -m g - F``;
- stance (toe pinned, ``ht = htd = 0``): ``M hdd = -M g + F``, toe at rest;
- liftoff (stance -> flight): the ground reaction on the toe ``F + m g``
  crosses zero downward (``liftoff_guard="paper"`` uses ``F`` as the paper does);
- touchdown (flight -> stance): ``ht`` crosses zero downward; plastic impact,
  ``ht, htd <- 0``.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from functools import lru_cache
from typing import Literal

import casadi as ca
import numpy as np

from .hybrid import HybridModel, Mode, ParameterError, Transition, symbols

STATE_NAMES = ("h", "ht", "hd", "htd")


@dataclass(frozen=True)
class VhopParams:
    """VHOP parameters (Table 1 defaults).

    Parameters
    ----------
    M : float
        Body mass (kg).
    m : float
        Toe mass (kg).
    k : float
        Leg stiffness (N/m).
    d : float
        Leg damping (N s/m).
    a : float
        Pumping magnitude (N).
    period : float
        Pumping period ``T`` (s); ``wp = 2 pi / T``.
    g : float
        Gravity (m/s^2).
    l0 : float
        Leg rest length (m).
    liftoff_guard : {"reaction", "paper"}
        ``"reaction"``: liftoff when ``F + m g`` crosses zero (default, the
        vector field is continuous at liftoff); ``"paper"``: when ``F`` does.
    clock : {"time", "touchdown"}
        ``"time"``: the drive is ``a cos(wp t)``, an external clock (the paper's). ``"touchdown"``:
        the drive ``a cos(wp (t - t_td) + phi_td)`` restarts at every touchdown ``t_td``, so the
        hopper keeps its own time (SPEC 14; :func:`~vhop_casadi.own_time.own_time`).
    phi_td : float or None
        With ``clock="touchdown"``, the drive's phase just after touchdown (rad); None: the
        touchdown phase ``wp t_td`` of the clock-driven orbit of the same parameters, which
        keeps that orbit.
    """

    M: float = 2.7
    m: float = 0.05
    k: float = 6500.0
    d: float = 12.0
    a: float = 75.0
    period: float = 0.33
    g: float = 9.81
    l0: float = 0.2
    liftoff_guard: Literal["reaction", "paper"] = "reaction"
    clock: Literal["time", "touchdown"] = "time"
    phi_td: float | None = None

    def __post_init__(self):
        for name in ("M", "m", "k", "period", "l0", "g"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ParameterError(f"{name}={value} must be a finite number > 0")
        for name in ("d", "a"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ParameterError(f"{name}={value} must be a finite number >= 0")
        if self.liftoff_guard not in ("reaction", "paper"):
            raise ParameterError(
                f"liftoff_guard={self.liftoff_guard!r} must be 'reaction' or 'paper'")
        if self.clock not in ("time", "touchdown"):
            raise ParameterError(f"clock={self.clock!r} must be 'time' or 'touchdown'")
        if self.phi_td is not None and (self.clock != "touchdown" or not np.isfinite(self.phi_td)):
            raise ParameterError(f"phi_td={self.phi_td} must be a finite phase (rad), and is given "
                                 "with clock='touchdown' only")

    @property
    def omega_p(self) -> float:
        """Pumping angular frequency (rad/s)."""
        return 2.0 * np.pi / self.period

    def to_dict(self) -> dict:
        return asdict(self)


def vhop_model(params: VhopParams | None = None) -> HybridModel:
    """Build the VHOP as a :class:`HybridModel` with CasADi expressions; with
    ``clock="touchdown"`` the drive's clock is two more states, restarted at touchdown."""
    p = VhopParams() if params is None else params
    if p.clock == "touchdown":
        from .own_time import own_time

        phase = default_touchdown_phase(p) if p.phi_td is None else p.phi_td
        return own_time(vhop_model(replace(p, clock="time", phi_td=None)), "touchdown", phase)
    x, uc, c = symbols(4)
    h, ht, hd, htd = x[0], x[1], x[2], x[3]
    u = p.a * c[0] + uc
    force = p.k * (p.l0 - (h - ht)) - p.d * (hd - htd) + u

    flight = ca.vertcat(hd, htd, -p.g + force / p.M, -p.g - force / p.m)
    stance = ca.vertcat(hd, 0, -p.g + force / p.M, 0)
    liftoff = force + p.m * p.g if p.liftoff_guard == "reaction" else force
    args = [x, uc, c]
    names = ["x", "uc", "c"]
    modes = (
        Mode("stance", ca.Function("f_stance", args, [stance], names, ["xdot"]), pinned=(1, 3)),
        Mode("flight", ca.Function("f_flight", args, [flight], names, ["xdot"])),
    )
    transitions = (
        Transition("liftoff", "stance", "flight",
                   ca.Function("g_liftoff", args, [liftoff], names, ["g"]),
                   ca.Function("r_liftoff", [x], [x], ["x"], ["x_plus"])),
        Transition("touchdown", "flight", "stance",
                   ca.Function("g_touchdown", args, [ht], names, ["g"]),
                   ca.Function("r_touchdown", [x], [ca.vertcat(h, 0, hd, 0)], ["x"], ["x_plus"])),
    )
    output = ca.Function("y", [x], [h], ["x"], ["y"])
    return HybridModel(name="vhop", state_names=STATE_NAMES, modes=modes,
                       transitions=transitions, output=output, period=p.period,
                       initial_state=(drop_state(p), "flight"), metadata={"params": p.to_dict()})


@lru_cache(maxsize=64)
def default_touchdown_phase(params: VhopParams) -> float:
    """The drive's phase ``wp t_td`` (rad) at touchdown on the clock-driven orbit of
    ``params`` (its clock and ``phi_td`` aside)."""
    from .limit_cycle import find_limit_cycle
    from .own_time import reset_phase

    clocked = replace(params, clock="time", phi_td=None)
    return reset_phase(find_limit_cycle(vhop_model(clocked)), "touchdown")


def with_touchdown_phase(params: VhopParams) -> VhopParams:
    """``params`` with ``phi_td`` set where ``clock="touchdown"`` leaves it to its default: a
    family varying other parameters keeps the controller's phase fixed."""
    if params.clock != "touchdown" or params.phi_td is not None:
        return params
    return replace(params, phi_td=default_touchdown_phase(params))


def drop_state(params: VhopParams | None = None, clearance: float = 0.1) -> np.ndarray:
    """Initial state for a drop: leg at rest length, toe ``clearance`` (m) up, at rest (with
    ``clock="touchdown"`` the drive's states at phase 0 after it)."""
    p = VhopParams() if params is None else params
    if not clearance > 0:
        raise ValueError(f"clearance={clearance} must be > 0 (m)")
    return np.array([p.l0 + clearance, clearance, 0.0, 0.0] + _drive_at_zero(p))


def rest_state(params: VhopParams | None = None) -> np.ndarray:
    """Static equilibrium in stance with ``u = 0``: ``h = l0 - M g / k``."""
    p = VhopParams() if params is None else params
    return np.array([p.l0 - p.M * p.g / p.k, 0.0, 0.0, 0.0] + _drive_at_zero(p))


def _drive_at_zero(p: VhopParams) -> list:
    return [1.0, 0.0] if p.clock == "touchdown" else []
