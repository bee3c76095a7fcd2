"""Pseudo-arclength continuation of a periodic orbit, to go round a fold.

Natural continuation in a parameter ``lam`` stops at a fold, where the
branch turns back. Here the unknowns are the shooting unknowns ``w``
(segment states and event times, :class:`~vhop_casadi.limit_cycle.Shooting`)
and ``lam`` together, ``z = (w, lam / scale)``, and each step solves the
shooting equations bordered by the arclength condition
``t . (z - z_pred) = 0`` (``t`` the unit secant of the last two points,
``z_pred = z + ds t``) by Newton: ``dF/dw`` by CasADi's AD, ``dF/dlam`` by a
forward difference (a family is a function of a number, not a symbol). Past
the turn, the orbit at each requested parameter value is solved at that
value from the arclength predictor, so the rows of the branch beyond the
fold sit on the same grid as the others.
"""
from __future__ import annotations

import numpy as np

from .hybrid import ParameterError
from .limit_cycle import NO_ORBIT, LimitCycle, LimitCycleError, Shooting, recut

NEWTON_TOL = 1e-11  # largest shooting residual of a corrected point
MAX_NEWTON = 12


def _unknowns(lc: LimitCycle) -> np.ndarray:
    period = [lc.period] if lc.model.autonomous else []
    return np.concatenate([lc.segment_states.ravel(), [t for _, t in lc.events], period])


class _Branch:
    """The shooting equations of one mode sequence over a family, ``z = (w, lam / scale)``.

    The cycle is cut in the middle of the longest segment of the first orbit,
    not at phase 0: an event that crosses phase 0 on the way (the ball's
    impact at its fold) stays inside the unknowns' range. An orbit that keeps its own time
    keeps its cut at its restarting event, and its period is one more unknown.
    """

    def __init__(self, family, lc: LimitCycle, scale: float):
        self.family, self.periods, self.scale = family, lc.periods, scale
        self.autonomous = lc.model.autonomous
        b = lc.segment_bounds
        j = int(np.argmax(b[:, 1] - b[:, 0]))
        self.start = 0.0 if self.autonomous else float(0.5 * (b[j, 0] + b[j, 1]))
        self.modes = self.cut(lc)[0]
        self._cache = {}

    def cut(self, lc: LimitCycle):
        """``(modes, z without lam)`` of a standard orbit in this branch's cut."""
        if self.autonomous:
            return list(lc.modes), _unknowns(lc)
        modes, states, times = recut(lc.model, lc.modes, lc.segment_states,
                                     [t for _, t in lc.events], 0.0, self.start, lc.periods)
        return modes, np.concatenate([states.ravel(), times])

    def shooting(self, lam: float) -> Shooting:
        if lam not in self._cache:
            sh = Shooting(self.family(lam), self.modes, periods=self.periods, start=self.start)
            # the residual Function's own Jacobian (the same matrix as ca.jacobian of its
            # call, 25-31 ms against 36-50 ms to make on the VHOP: one per Newton iterate)
            jac = sh.residual.factory("J", ["i0"], ["jac:o0:i0"])
            self._cache = {lam: (sh, jac)}  # the last one only: each step moves lam
        return self._cache[lam]

    def residual(self, z):
        """``(F, dF/dz)`` of the shooting equations at ``z``; LimitCycleError where CasADi's
        integrator gives up on it, ParameterError where ``lam`` leaves the family."""
        lam = z[-1] * self.scale
        sh, jac = self.shooting(lam)
        w = z[:-1]
        h = 1e-7 * self.scale
        sh_h = Shooting(self.family(lam + h), self.modes, periods=self.periods, start=self.start)
        try:
            F = np.asarray(sh.residual(w), dtype=float).ravel()
            F_h = np.asarray(sh_h.residual(w), dtype=float).ravel()
            J = np.asarray(jac(w), dtype=float)
        except RuntimeError as err:  # CasADi's integrator gave up on this iterate
            raise LimitCycleError("the shooting residual failed inside CasADi: "
                                  + str(err).strip().splitlines()[-1][:200]) from None
        return F, np.column_stack([J, (F_h - F) / h * self.scale])

    def correct(self, z_pred, t):
        """Newton on ``F(z) = 0, t . (z - z_pred) = 0`` from ``z_pred``; None if it fails."""
        z = z_pred.copy()
        self.iterations = 0
        for _ in range(MAX_NEWTON):
            self.iterations += 1
            if not self.valid(z):  # an iterate with a negative segment: the step is too long
                return None
            try:
                F, J = self.residual(z)
            except NO_ORBIT:  # the integrator gave up, or lam left the family
                return None
            if not np.all(np.isfinite(F)):
                return None
            if np.max(np.abs(F)) < NEWTON_TOL and abs(t @ (z - z_pred)) < 1e-12:
                return z
            A = np.vstack([J, t])
            rhs = -np.concatenate([F, [t @ (z - z_pred)]])
            try:
                z = z + np.linalg.solve(A, rhs)
            except np.linalg.LinAlgError:
                return None
        if not self.valid(z):
            return None
        try:
            F, _ = self.residual(z)
        except NO_ORBIT:
            return None
        return z if np.max(np.abs(F)) < NEWTON_TOL else None

    def valid(self, z) -> bool:
        """Event times increasing inside the cycle ``(start, start + P T)``."""
        try:  # the clock period at this lam (the parameter may be the period itself)
            sh = self.shooting(z[-1] * self.scale)[0]
        except ParameterError:  # lam outside the family
            return False
        end = self.start + sh.period_of(z[:-1])
        times = sh.unpack(z[:-1])[1]
        return bool(np.all(np.diff(np.concatenate([[self.start], times, [end]])) > 0))

    def point_at(self, lam: float, z1, t, s_a: float, lam_a: float, s_b: float, z_b):
        """The branch's point at parameter ``lam`` on the step from ``z1`` to ``z_b =
        correct(z1 + s_b t)``, between arclength ``s_a`` (parameter ``lam_a``) and ``s_b``:
        ``s`` found by the secant method, each trial corrected, to ``1e-4 scale`` (a guess
        from which Newton at ``lam`` itself converges)."""
        lam_b = z_b[-1] * self.scale
        z = z_b
        for _ in range(30):
            if abs(lam_b - lam) < 1e-4 * self.scale:
                return z
            s = s_b + (lam - lam_b) * (s_b - s_a) / (lam_b - lam_a)
            z = self.correct(z1 + s * t, t)
            if z is None:
                return None
            s_a, lam_a, s_b, lam_b = s_b, lam_b, s, z[-1] * self.scale
        return z

    def orbit_at(self, lam: float, z_guess) -> LimitCycle | None:
        """The orbit at ``lam`` exactly, by natural Newton (cut at phase 0 again) from the
        unknowns of ``z_guess``."""
        sh, _ = self.shooting(lam)
        w = np.asarray(z_guess[:-1], dtype=float)
        states, times = sh.unpack(w)
        if self.autonomous:  # cut at its event already
            try:
                return sh.solve(states, times, period=sh.period_of(w))
            except NO_ORBIT:
                return None
        PT = self.periods * sh.model.period
        modes, states, times = recut(sh.model, self.modes, states, times, self.start, PT,
                                     self.periods)
        try:
            return Shooting(sh.model, modes, periods=self.periods).solve(states, times - PT)
        except NO_ORBIT:
            return None


def round_fold(family, before: LimitCycle, last: LimitCycle, lam_before: float, lam_last: float,
               values, *, scale: float, max_steps: int = 200):
    """Go round the fold past ``(lam_last, last)`` (coming from ``(lam_before, before)``, the
    same mode sequence) and return ``[(value, orbit), ...]`` on the branch beyond it.

    ``values``: the parameter values to report on the way back, in the order they are met
    (the branch beyond a fold runs back over the values already visited). Stops when the
    branch leaves the values' span, a step cannot be corrected at 1e-6 of the first step,
    the mode sequence stops being valid, or after ``max_steps``. Returns also the turning
    point's parameter value (from a parabola through the points around the turn), or NaN
    if no turn was passed.
    """
    br = _Branch(family, last, scale)
    z0 = np.append(br.cut(before)[1], lam_before / scale)
    z1 = np.append(br.cut(last)[1], lam_last / scale)
    ds0 = float(np.linalg.norm(z1 - z0))
    ds = ds0
    t = (z1 - z0) / ds0
    direction = np.sign(t[-1])
    turned, turn_lam = False, float("nan")
    pending = [float(v) for v in values]
    lo, hi = min(pending + [lam_last]), max(pending + [lam_last])
    out = []
    for _ in range(max_steps):
        z2 = br.correct(z1 + ds * t, t)
        if z2 is None:
            ds /= 2
            if ds < 1e-6 * ds0:
                break
            continue
        t2 = (z2 - z1) / np.linalg.norm(z2 - z1)
        s_a, lam_a = 0.0, z1[-1] * scale
        if not turned and np.sign(t2[-1]) != direction:
            # the turn is inside this step: only its part past the turn is the branch beyond
            turned = True
            s_turn, turn_lam = _turning_point(z0, z1, z2, scale)
            s_a, lam_a = min(max(s_turn - np.linalg.norm(z1 - z0), 0.0), ds), turn_lam
        if turned:
            a, b = lam_a, z2[-1] * scale
            while pending and min(a, b) <= pending[0] <= max(a, b):
                v = pending.pop(0)
                z = br.point_at(v, z1, t, s_a, lam_a, ds, z2)
                # near the turn Newton may fall back on the branch before it: refuse the
                # orbits known there, then try from the step's end
                known = [u for lam, u in ((lam_before, before), (lam_last, last)) if lam == v]
                for guess in ([z] if z is not None else []) + [z2]:
                    lc = br.orbit_at(v, guess)
                    if lc is not None and not any(_same(lc, u) for u in known):
                        out.append((v, lc))
                        break
            if not pending or not lo <= z2[-1] * scale <= hi:
                break
        z0, z1, t = z1, z2, t2
        ds = min(2 * ds, 4 * ds0)
    return out, turn_lam


def _same(a: LimitCycle, b: LimitCycle) -> bool:
    """Whether two orbits of one mode sequence are the same (unknowns to 1e-6)."""
    wa, wb = _unknowns(a), _unknowns(b)
    return a.modes == b.modes and wa.shape == wb.shape and bool(np.max(np.abs(wa - wb)) < 1e-6)


def _turning_point(z0, z1, z2, scale) -> tuple:
    """``(s, lam)`` of the extreme of the parabola ``lam(s)`` through three points, ``s``
    their arclength from ``z0``."""
    s = np.array([0.0, np.linalg.norm(z1 - z0), np.linalg.norm(z1 - z0) + np.linalg.norm(z2 - z1)])
    c = np.polyfit(s, np.array([z0[-1], z1[-1], z2[-1]]) * scale, 2)
    if c[0] == 0:
        return float(s[1]), float(z1[-1] * scale)
    s_star = -c[1] / (2 * c[0])
    return float(s_star), float(np.polyval(c, s_star))
