"""The estimator's options: one frozen, validated object that every caller shares.

:func:`~estimation.estimate_htf`, :class:`validation.IdentConfig` and ``vhop identify``
all make an :class:`EstimatorOptions`; each option is checked once, where the object is
made, and the defaults live here only. What depends on the records (the bands a design
implies, ``grid_step="auto"``, multipliers ``"auto"``) is resolved by the estimator,
which makes a resolved copy with :meth:`EstimatorOptions.replace`.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np

from .harmonics import N_HARMONICS_MAX
from .record import time_windows
from .regularisation import SMOOTHNESS, Smoothness
from .solvers import Solver, check_solver

InputNoise = Literal["ignore", "correct"]
INPUT_NOISE = get_args(InputNoise)
ResidueForm = Literal["factored", "free"]
RESIDUE_FORMS = get_args(ResidueForm)


def _positive_or_none(name: str, value):
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)) \
            or not (np.isfinite(value) and value > 0):
        raise ValueError(f"{name}={value!r} must be a number > 0 (Hz) or None")
    return float(value)


def _multipliers(value):
    """``None``, ``"auto"`` or a tuple of complex multipliers with ``0 < |mu| < 1``."""
    if value is None:
        return None
    if isinstance(value, str):
        if value != "auto":
            raise ValueError(f"floquet_multipliers={value!r} must be 'auto', None or a list of "
                             "complex multipliers")
        return value
    try:
        mu = tuple(complex(m) for m in np.atleast_1d(np.asarray(value, dtype=complex)))
    except (TypeError, ValueError):
        raise ValueError(f"floquet_multipliers={value!r} must be 'auto', None or a list of complex "
                         "multipliers") from None
    bad = [m for m in mu if not 0 < abs(m) < 1]
    if not mu or bad:
        raise ValueError(f"floquet_multipliers {list(mu)} must be non-empty with 0 < |mu| < 1 "
                         "(a stable orbit); None drops the free-response term")
    return mu


@dataclass(frozen=True, kw_only=True)
class EstimatorOptions:
    """How :func:`~estimation.estimate_htf` estimates (every option keyword-only).

    Frequencies in Hz, ``alpha`` in Hz^4. The meaning of each option is documented
    at :func:`~estimation.estimate_htf`; this object holds and checks them.

    Attributes
    ----------
    alpha : float >= 0 or "auto"
    band_hz, wide_band_hz, wide_output_hz : float > 0 or None
    windows : None, int >= 1 or sequence of (start_s, stop_s)
    solver : {"banded", "casadi"}
    solver_options : dict or None
    alphas : sequence of float > 0 or None
    floquet_multipliers : None, "auto" or tuple of complex
    transient, peak_prior, shrink, drift : bool
    drift_transient : True, False or "auto"
    drift_harmonics : int >= 0 or None
        With ``drift_transient``, the orbit harmonics of a transient record's drift
        columns; None: all within the fitted output band (see
        :class:`~estimation.problem.HTFProblem`'s ``drift``). The drift test sets it to
        the harmonics it finds (``DriftEstimate.transient_harmonics``).
    transient_harmonics : int >= 0
    input_noise : {"ignore", "correct"}
    smoothness : {"relative", "uniform"}
    n_probes : int >= 4
    seed : int
    n_harmonics_max : odd int >= 1
    grid_step : int >= 1 or "auto"
    residues : True, False or "auto"
    residue_form : {"factored", "free"}
    """

    alpha: float | str = "auto"
    band_hz: float | None = None
    windows: object = None
    solver: Solver = "banded"
    solver_options: dict | None = None
    alphas: tuple | None = None
    floquet_multipliers: object = None
    transient: bool = True
    peak_prior: bool = True
    transient_harmonics: int = 5
    input_noise: InputNoise = "ignore"
    smoothness: Smoothness = "relative"
    n_probes: int = 32
    seed: int = 0
    n_harmonics_max: int = N_HARMONICS_MAX
    wide_band_hz: float | None = None
    wide_output_hz: float | None = None
    grid_step: int | str = "auto"
    residues: bool | str = "auto"
    shrink: bool = True
    residue_form: ResidueForm = "factored"
    drift: bool = True
    drift_transient: bool | str = "auto"
    drift_harmonics: int | None = None

    def __post_init__(self):
        def put(name, value):
            object.__setattr__(self, name, value)

        if isinstance(self.alpha, str):
            if self.alpha != "auto":
                raise ValueError(f"alpha={self.alpha!r} must be a number >= 0 or 'auto'")
        elif isinstance(self.alpha, bool) or not (np.isfinite(self.alpha) and self.alpha >= 0):
            raise ValueError(f"alpha={self.alpha} must be >= 0 (Hz^4) or 'auto'")
        else:
            put("alpha", float(self.alpha))
        for name in ("band_hz", "wide_band_hz", "wide_output_hz"):
            put(name, _positive_or_none(name, getattr(self, name)))
        if self.wide_output_hz is not None and self.wide_band_hz is None:
            raise ValueError(f"wide_output_hz={self.wide_output_hz} needs wide_band_hz")
        w = self.windows
        if isinstance(w, (int, np.integer)) and not isinstance(w, bool):
            if w < 1:
                raise ValueError(f"windows={w} must be >= 1")
            put("windows", int(w))
        elif w is not None:
            if not hasattr(w, "__iter__"):
                raise ValueError(f"windows={w!r} must be None, an int >= 1 or a list of "
                                 "(start_s, stop_s)")
            put("windows", time_windows(w, "windows", ValueError))
        check_solver(self.solver, self.solver_options)
        if self.alphas is not None:
            a = np.asarray(self.alphas, dtype=float).ravel()
            if not a.size or not np.all(np.isfinite(a) & (a > 0)):
                raise ValueError(f"alphas={self.alphas!r} must be a non-empty list of numbers > 0")
            put("alphas", tuple(float(x) for x in a))
        put("floquet_multipliers", _multipliers(self.floquet_multipliers))
        if self.drift_transient not in (True, False, "auto"):
            raise ValueError(f"drift_transient={self.drift_transient!r} must be True, False or 'auto'")
        if self.drift_harmonics is not None and not (
                isinstance(self.drift_harmonics, (int, np.integer))
                and not isinstance(self.drift_harmonics, bool) and self.drift_harmonics >= 0):
            raise ValueError(f"drift_harmonics={self.drift_harmonics!r} must be None or an "
                             "integer >= 0")
        for name in ("transient", "peak_prior", "shrink", "drift"):
            if getattr(self, name) not in (True, False):
                raise ValueError(f"{name}={getattr(self, name)!r} must be True or False")
        if self.residues not in (True, False, "auto"):
            raise ValueError(f"residues={self.residues!r} must be True, False or 'auto'")
        for name, allowed in (("input_noise", INPUT_NOISE), ("smoothness", SMOOTHNESS),
                              ("residue_form", RESIDUE_FORMS)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name}={getattr(self, name)!r} must be one of {allowed}")
        for name, low in (("transient_harmonics", 0), ("n_probes", 4), ("n_harmonics_max", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise ValueError(f"{name}={value!r} must be an integer >= {low}")
        if self.n_harmonics_max % 2 == 0:
            raise ValueError(f"n_harmonics_max={self.n_harmonics_max} must be odd")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)):
            raise ValueError(f"seed={self.seed!r} must be an integer")
        g = self.grid_step
        if not (g == "auto" or (isinstance(g, (int, np.integer)) and not isinstance(g, bool)
                                and g >= 1)):
            raise ValueError(f"grid_step={g!r} must be an integer >= 1 (bins between nodes) or "
                             "'auto'")

    def replace(self, **changes) -> "EstimatorOptions":
        """A copy with ``changes``, checked as a new one is."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """The options as JSON-ready values (complex multipliers as ``[re, im]`` pairs)."""
        out = dataclasses.asdict(self)
        mu = self.floquet_multipliers
        if isinstance(mu, tuple):
            out["floquet_multipliers"] = [[m.real, m.imag] for m in mu]
        for name in ("windows", "alphas"):
            if isinstance(out[name], tuple):
                out[name] = [list(w) if isinstance(w, tuple) else w for w in out[name]]
        return out
