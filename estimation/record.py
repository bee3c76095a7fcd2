"""One input-output experiment on a hopping system: ``t``, ``u``, ``y``, period ``T``.

Stored as ``.npz`` with keys ``t`` (s), ``u``, ``y``, ``period`` (s) and a
JSON sidecar (same stem, ``.json``) holding the metadata; read from CSV with
columns ``t,u,y`` (the period given separately).
"""
from __future__ import annotations

import io
import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .atomic import atomic_write
from .errors import FileError, VhopError


class RecordError(VhopError):
    """A record that cannot be used; the message names the problem."""


def read_json(path, what: str):
    """The JSON in ``path`` (a sidecar, a design), or FileError naming the file, the
    line and ``what`` it should hold."""
    try:
        return json.loads(Path(path).read_text())
    except json.JSONDecodeError as err:
        raise FileError(path, f"not JSON (line {err.lineno}, column {err.colno}: {err.msg}); "
                              f"expected {what}") from None
    except UnicodeDecodeError:
        raise FileError(path, f"not a text file; expected {what}") from None


def time_windows(value, what: str, error=None) -> tuple:
    """``value`` as a non-empty tuple of ``(start_s, stop_s)`` float pairs with ``start_s <
    stop_s``, or ``error`` (default RecordError) naming ``what`` and the value."""
    error = RecordError if error is None else error
    try:
        windows = tuple((float(a), float(b)) for a, b in value)
    except (TypeError, ValueError):
        raise error(f"{what} {value!r} must be (start_s, stop_s) pairs") from None
    if not windows or any(not b > a for a, b in windows):
        raise error(f"{what} {list(windows)} must be non-empty (start_s, stop_s) pairs with "
                    "start_s < stop_s")
    return windows


def csv_header(path) -> list:
    """The column names of the CSV ``path``'s first row, or FileError."""
    path = Path(path)
    if not path.exists():
        raise FileError(path, "no such file")
    text = path.read_text()
    if not text.strip():
        raise FileError(path, "the file is empty: expected a header row and data rows")
    return [c.strip() for c in text.lstrip().partition("\n")[0].split(",")]


def read_csv(path, names) -> dict:
    """``{name: column}`` of the CSV ``path`` for the column ``names`` (its header row
    names them, in any order), or FileError naming the file and what is wrong."""
    header = csv_header(path)
    lacking = [c for c in names if c not in header]
    if lacking:
        raise FileError(path, f"expected a header row with columns {','.join(names)}, got "
                              f"{','.join(header)!r} (no {', '.join(lacking)})")
    body = Path(path).read_text().lstrip().partition("\n")[2]
    if not body.strip():
        raise FileError(path, "a header but no data rows")
    try:
        data = np.loadtxt(io.StringIO(body), delimiter=",", ndmin=2,
                          usecols=[header.index(c) for c in names])
    except ValueError as err:
        raise FileError(path, f"rows of numbers under the header {','.join(names)} expected "
                              f"({err})") from None
    return {c: data[:, k].copy() for k, c in enumerate(names)}


STEADY_KEYS = ("steady_windows_s", "steady_realisations")  # the sidecar's keys of SteadyWindows


@dataclass(frozen=True)
class SteadyWindows:
    """The steady-state blocks of a periodic experiment (a multisine in steady state).

    Attributes
    ----------
    windows_s : tuple of (start_s, stop_s)
        Each block's times (s, absolute, as the record's ``t``); every block is a
        whole number of the design's periods, so its DFT has no leakage.
    realisations : tuple of int
        The random-phase realisation each block belongs to (blocks of one realisation
        share their input; several realisations separate noise from distortion).
    unfit_lines : tuple of int
        Lines (bins of a block's DFT) whose output is not to be trusted, left out of the
        fit and of the noise: where a slow drift taken off the record
        (:func:`estimation.drift.remove_drift`) stood far above the noise. Made by the
        estimator, not read from or written to a sidecar.
    """

    windows_s: tuple
    realisations: tuple
    unfit_lines: tuple = ()

    def __post_init__(self):
        windows = time_windows(self.windows_s, "steady windows")
        owners = tuple(int(o) for o in self.realisations)
        if len(owners) != len(windows):
            raise RecordError(f"{len(owners)} realisations given for {len(windows)} steady windows")
        lines = tuple(int(q) for q in self.unfit_lines)
        if any(q < 0 for q in lines):
            raise RecordError(f"unfit_lines {list(lines)} must be DFT bins >= 0")
        object.__setattr__(self, "windows_s", windows)
        object.__setattr__(self, "realisations", owners)
        object.__setattr__(self, "unfit_lines", lines)

    def shifted(self, t0: float) -> "SteadyWindows":
        """The same blocks ``t0`` seconds later (a design's blocks on a record's clock)."""
        return SteadyWindows(tuple((a + t0, b + t0) for a, b in self.windows_s), self.realisations,
                             self.unfit_lines)

    def to_metadata(self) -> dict:
        """The sidecar's form: lists under ``STEADY_KEYS``."""
        return {"steady_windows_s": [list(w) for w in self.windows_s],
                "steady_realisations": list(self.realisations)}


@dataclass
class Record:
    """A uniformly sampled experiment, perhaps with dropped samples.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Sample times (s), uniform and increasing. A time axis given with gaps (steps
        that are whole multiples of the sample step: a logger that dropped samples) is
        put on the uniform grid, the dropped samples NaN in ``u`` and ``y`` and marked in
        :attr:`missing`.
    u : ndarray, shape (n,)
        Input ``uc`` (N for the VHOP).
    y : ndarray, shape (n,)
        Output relative to the limit cycle (m for the VHOP).
    period : float
        Period ``T`` of the limit cycle (s); time 0 is cycle phase 0.
    metadata : dict
        JSON-serialisable extra information (design, source, ...).
    steady : SteadyWindows or None
        The record's steady-state blocks where it is a periodic experiment in steady
        state (``kind`` "steady"), else None (``kind`` "transient": chirps, any other
        record, estimated with its free response). A sidecar's ``steady_windows_s`` and
        ``steady_realisations`` are read into it; any other metadata key starting with
        ``steady`` is refused (a typo would silently change the estimate).
    missing : ndarray of bool, shape (n,), or None
        The samples the log does not hold (None: none). Their ``y`` is never invented:
        the estimator takes them as unknowns (:mod:`estimation.gaps`); their ``u`` is
        the design's where the record is matched to one.
    """

    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    period: float
    metadata: dict = field(default_factory=dict)
    steady: SteadyWindows | None = None
    missing: np.ndarray | None = None

    def __post_init__(self):
        meta = dict(self.metadata)
        unknown = [k for k in meta if k.startswith("steady") and k not in STEADY_KEYS]
        if unknown:
            raise RecordError(f"metadata keys {unknown} are not read by the estimator: a "
                              f"record's steady blocks are its {STEADY_KEYS} (Record.steady)")
        if any(k in meta for k in STEADY_KEYS):
            if self.steady is not None:
                raise RecordError("steady windows given twice: as Record.steady and in metadata")
            if "steady_windows_s" not in meta:
                raise RecordError("metadata has steady_realisations but no steady_windows_s")
            windows = meta.pop("steady_windows_s")
            owners = meta.pop("steady_realisations", None)
            self.steady = SteadyWindows(windows, range(len(windows)) if owners is None else owners)
        elif self.steady is not None and not isinstance(self.steady, SteadyWindows):
            raise RecordError(f"steady={self.steady!r} must be a SteadyWindows or None")
        self.metadata = meta
        self.t = np.asarray(self.t, dtype=float)
        self.u = np.asarray(self.u, dtype=float)
        self.y = np.asarray(self.y, dtype=float)
        self.period = float(self.period)
        for name in ("t", "u", "y"):
            a = getattr(self, name)
            if a.ndim != 1:
                raise RecordError(f"{name} must be one-dimensional, got shape {a.shape}")
        if not (len(self.t) == len(self.u) == len(self.y)):
            raise RecordError(f"lengths differ: t {len(self.t)}, u {len(self.u)}, y {len(self.y)}")
        if len(self.t) < 2:
            raise RecordError(f"a record needs at least 2 samples, got {len(self.t)}")
        if not (np.isfinite(self.period) and self.period > 0):
            raise RecordError(f"period={self.period:g} must be > 0 (s)")
        bad = np.flatnonzero(~np.isfinite(self.t))
        if bad.size:
            raise RecordError(f"t has {bad.size} NaN/inf values, first at index {bad[0]}")
        if self.missing is None:
            self.regrid()
        else:
            self.missing = np.asarray(self.missing, dtype=bool)
            if self.missing.shape != self.t.shape:
                raise RecordError(f"missing has shape {self.missing.shape}, t {self.t.shape}")
        given = np.zeros(len(self.t), bool) if self.missing is None else ~self.missing
        for name in ("u", "y"):
            bad = np.flatnonzero(~np.isfinite(getattr(self, name)) & (given | (self.missing is None)))
            if bad.size:
                raise RecordError(f"{name} has {bad.size} NaN/inf values, first at index {bad[0]} "
                                  f"(t={self.t[bad[0]]:.9g} s)")
        if self.missing is not None and not self.missing.any():
            self.missing = None
        if self.missing is not None and self.steady is not None:
            self.check_gaps()

    def regrid(self):
        """Check the time axis and put a gapped one on its uniform grid (:attr:`missing`)."""
        dt = np.diff(self.t)
        if np.any(dt <= 0):
            i = int(np.flatnonzero(dt <= 0)[0])
            raise RecordError(f"time runs backwards at index {i + 1}: t={self.t[i + 1]:.9g} s "
                              f"after {self.t[i]:.9g} s")
        h = float(np.median(dt))
        steps = np.rint(dt / h)
        dev = np.abs(dt - steps * h)
        if np.max(dev) > 1e-6 * h + 1e-9 * max(1.0, abs(self.t[-1])):
            i = int(np.argmax(dev))
            raise RecordError(f"time is not uniform: step {dt[i]:.6g} s at index {i} against "
                              f"the sample step {h:.6g} s (nor a whole number of steps: a gap); "
                              "resample onto a uniform grid first")
        if np.all(steps == 1):
            return
        index = np.concatenate([[0], np.cumsum(steps.astype(np.int64))])
        n = int(index[-1]) + 1
        t = self.t[0] + (self.t[-1] - self.t[0]) * np.arange(n) / (n - 1)
        u, y = np.full(n, np.nan), np.full(n, np.nan)
        u[index], y[index] = self.u, self.y
        missing = np.ones(n, bool)
        missing[index] = False
        self.t, self.u, self.y, self.missing = t, u, y, missing

    def check_gaps(self):
        """Refuse a gap longer than a steady block (no block would be whole)."""
        edges = np.diff(np.concatenate([[0], self.missing.astype(np.int8), [0]]))
        starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
        longest = int(np.argmax(stops - starts))
        gap_s = (stops[longest] - starts[longest]) * self.dt
        block_s = min(b - a for a, b in self.steady.windows_s)
        if gap_s >= block_s:
            raise RecordError(f"a gap of {gap_s:g} s at t={self.t[starts[longest]]:.6g} s is longer "
                              f"than a steady block ({block_s:g} s): record that block again")

    @property
    def n_missing(self) -> int:
        """Samples the log does not hold."""
        return 0 if self.missing is None else int(self.missing.sum())

    @classmethod
    def from_arrays(cls, u, y, *, fs: float, period: float, t0: float = 0.0, metadata=None):
        """A record from samples at rate ``fs`` (Hz) starting at ``t0`` (s)."""
        if not (np.isfinite(fs) and fs > 0):
            raise RecordError(f"fs={fs} must be > 0 (Hz)")
        u = np.asarray(u, dtype=float)
        return cls(t0 + np.arange(len(u)) / fs, u, y, period, dict(metadata or {}))

    @property
    def kind(self) -> str:
        """``"steady"`` (a periodic experiment's steady blocks, :attr:`steady`) or
        ``"transient"``."""
        return "transient" if self.steady is None else "steady"

    @property
    def fs(self) -> float:
        """Sample rate (Hz)."""
        return (len(self.t) - 1) / (self.t[-1] - self.t[0])

    @property
    def dt(self) -> float:
        return 1.0 / self.fs

    @property
    def duration_s(self) -> float:
        return len(self.t) / self.fs

    @property
    def omega_p(self) -> float:
        return 2 * np.pi / self.period

    def check_for(self, *, n_harmonics: int, band_hz: float):
        """Refuse a record too short or too coarsely sampled for an estimate."""
        if self.duration_s < 2 * self.period:
            raise RecordError(f"record of {self.duration_s:g} s is shorter than two periods "
                              f"(2 T = {2 * self.period:g} s)")
        N = (n_harmonics - 1) // 2
        f_top = N / self.period + band_hz
        if self.fs / 2 <= f_top:
            raise RecordError(
                f"sample rate {self.fs:g} Hz is too low for n_harmonics={n_harmonics}: output "
                f"frequencies reach {f_top:g} Hz (N/T + band), Nyquist is {self.fs / 2:g} Hz")

    def window(self, start_s: float, stop_s: float) -> "Record":
        """The samples with ``start_s <= t < stop_s`` (times kept absolute)."""
        sel = (self.t >= start_s) & (self.t < stop_s)
        return Record(self.t[sel], self.u[sel], self.y[sel], self.period, dict(self.metadata),
                      self.steady, None if self.missing is None else self.missing[sel])

    def save(self, path) -> Path:
        """Write ``path`` (``.npz``) and its JSON sidecar; returns the npz path."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_suffix(".npz")
        kept = slice(None) if self.missing is None else ~self.missing  # gaps stay gaps
        atomic_write(path, lambda fh: np.savez(fh, t=self.t[kept], u=self.u[kept], y=self.y[kept],
                                               period=self.period))
        meta = {**self.metadata, **({} if self.steady is None else self.steady.to_metadata())}
        text = json.dumps(meta, indent=1, default=float)
        atomic_write(path.with_suffix(".json"), lambda fh: fh.write(text.encode()))
        return path

    @classmethod
    def load(cls, path, *, period: float | None = None, design=None) -> "Record":
        """Read a ``.npz`` record (with optional sidecar) or a ``.csv`` with columns t,u,y.

        ``design``: the excitation the record was measured under (the path of
        its ``.json`` written by ``vhop excite``, or that design as a dict);
        the record is matched to it (:func:`~estimation.excitation.match_design`)
        and carries its steady windows and lines. A CSV's period then defaults
        to the design's.
        """
        if design is not None:
            from .excitation import check_design, load_design, match_design

            design = check_design(design) if isinstance(design, dict) else load_design(design)
            rec = cls.load(path, period=design["period"] if period is None else period)
            return match_design(rec, design)
        path = Path(path)
        if not path.exists():
            raise FileError(path, "no such record file")
        if path.suffix == ".csv":
            if period is None:
                raise FileError(path, "a CSV record needs the period (--period T, s)")
            columns = read_csv(path, ("t", "u", "y"))
            return cls(columns["t"], columns["u"], columns["y"], period, {"source": str(path)})
        if path.suffix != ".npz":
            raise FileError(path, "a record is a .npz or a .csv file")
        if not zipfile.is_zipfile(path):
            raise FileError(path, "not a .npz archive (Record.save and vhop identify "
                                  "--record-out write them)")
        with np.load(path) as f:
            missing = {"t", "u", "y", "period"} - set(f.files)
            if missing - ({"period"} if period is not None else set()):
                raise FileError(path, f"not a record: it lacks keys {sorted(missing)}")
            T = float(f["period"]) if "period" in f.files else float(period)
            if period is not None and abs(float(period) - T) > 1e-9 * T:
                raise FileError(path, f"recorded with period {T:g} s, not the {float(period):g} s "
                                      "asked for", "period")
            t, u, y = f["t"], f["u"], f["y"]
        side = path.with_suffix(".json")
        meta = read_json(side, "the record's metadata") if side.exists() else {}
        if not isinstance(meta, dict):
            raise FileError(side, f"a JSON object of metadata expected, got a {type(meta).__name__}")
        return cls(t, u, y, T, meta)
