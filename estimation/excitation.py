"""Excitations as files: the input samples a robot plays, with their whole design beside them.

An :class:`Excitation` is written as the samples (``t,u`` in a ``.csv`` or a
``.npz``) and a JSON sidecar of the same stem holding the design: the kind
(multisine or chirp), period, rate, lines, detection lines, steady windows,
lead-ins, realisations, seed and the version that wrote it. A record measured
while the robot played it is matched to that design (:func:`match_design`):
same rate, long enough, and its input the design's samples up to noise, from
the same first sample. Its metadata then holds the steady windows and lines
exactly as a simulated multisine's does, so the estimate uses them.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Literal, get_args

import numpy as np

from .atomic import atomic_write
from .errors import FileError
from .record import Record, RecordError, SteadyWindows, read_json
from .signals import WIDE_DENSE_FRACTION, chirp_train, multisine

ExcitationKind = Literal["multisine", "chirp"]
EXCITATIONS = get_args(ExcitationKind)
MIN_CORRELATION = 0.5  # a record's input against its design's: below this it is another input


def package_version() -> str:
    """The installed vhop-htf version ("unknown" when run from a source tree)."""
    try:
        return importlib_metadata.version("vhop-htf")
    except importlib_metadata.PackageNotFoundError:
        return "unknown"


@dataclass
class Excitation:
    """Input samples and their design.

    Attributes
    ----------
    t, u : ndarray
        Sample times (s, from 0) and input samples (N for the VHOP).
    design : dict
        Plain JSON: ``kind``, ``period`` (s), ``fs`` (Hz), ``n_samples``,
        ``settings`` (the generator's arguments, seed included), ``version``;
        for a multisine also ``lines`` and ``detection_lines`` (of one block),
        ``block_s``, ``lead_in_s``, ``steady_windows_s`` and
        ``steady_realisations``.
    """

    t: np.ndarray
    u: np.ndarray
    design: dict

    def save(self, path) -> Path:
        """Write the samples (``.csv`` with header ``t,u``, or ``.npz``) and the design
        (``.json``, same stem); returns the samples' path."""
        path = Path(path)
        if path.suffix not in (".csv", ".npz"):
            raise ValueError(f"{path}: an excitation is written as .csv or .npz")
        if path.suffix == ".csv":
            atomic_write(path, lambda fh: np.savetxt(fh, np.c_[self.t, self.u], delimiter=",",
                                                     header="t,u", comments="", fmt="%.17g"))
        else:
            atomic_write(path, lambda fh: np.savez(fh, t=self.t, u=self.u))
        text = json.dumps(self.design, indent=1)
        atomic_write(path.with_suffix(".json"), lambda fh: fh.write(text.encode()))
        return path


def make_excitation(kind: ExcitationKind, *, period: float, fs: float, duration_s: float,
                    f_max_hz: float | None = None, rms: float | None = None,
                    realisations: int = 1, periods: int = 1, seed: int = 0,
                    shape=None) -> Excitation:
    """The identification input of ``kind`` for a robot of ``period`` (s) sampled at ``fs`` (Hz).

    ``"multisine"``: :func:`~estimation.signals.multisine` over ``duration_s``
    (lead-ins included) to ``f_max_hz`` (default 4.5 Hz) at ``rms`` (default
    0.0707); ``realisations`` and ``periods`` as there (a band past 10 Hz
    is a wide design: 70 % of the lines evenly below 5 Hz, the rest
    log-spaced above). ``"chirp"``: the
    jump-free chirp train of 20 s copies, as many as ``duration_s`` holds
    (at least 2), to ``f_max_hz`` (default 5 Hz) at amplitude ``sqrt(2) rms``
    (default 0.1). Bad values are refused with the reason (a period that is
    not a whole number of samples, a band past Nyquist, a duration too short).
    ``shape``: the multisine's line amplitudes (see :func:`~estimation.signals.multisine`;
    :func:`~estimation.plan.noise_shape` makes one from a quiet record), kept in the
    design's settings so that the design regenerates its input.
    """
    if shape is not None and kind != "multisine":
        raise ValueError("shape: only a multisine's lines can be shaped (a chirp has no lines)")
    if kind not in EXCITATIONS:
        raise ValueError(f"excitation {kind!r} must be one of {EXCITATIONS}")
    for name, value in (("period", period), ("fs", fs), ("duration_s", duration_s)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name}={value} must be a finite number > 0")
    n_per = period * fs
    if abs(n_per - round(n_per)) > 1e-6 * n_per:
        raise ValueError(f"period {period:g} s at {fs:g} Hz is {n_per:.6g} samples: it must be a "
                         "whole number (choose fs so that T fs is an integer)")
    design = {"kind": kind, "period": float(period), "fs": float(fs), "version": package_version()}
    if kind == "multisine":
        ms = multisine(period=period, duration_s=duration_s, f_max_hz=f_max_hz or 4.5,
                       rms=rms if rms is not None else 0.1 / np.sqrt(2), fs=fs, seed=seed,
                       realisations=realisations, periods=periods, shape=shape)
        design.update(settings=ms.settings, lines=ms.lines.tolist(),
                      detection_lines=ms.detection_lines.tolist(), block_s=ms.block_s,
                      lead_in_s=ms.lead_in_s, steady_windows_s=[list(w) for w in ms.steady_windows_s],
                      steady_realisations=list(ms.steady_realisations), n_samples=len(ms.u))
        return Excitation(ms.t, ms.u, design)
    if realisations != 1 or periods != 1:
        raise ValueError("realisations and periods apply to a multisine only")
    chirp_s = 20.0
    n_copies = int(duration_s // (chirp_s + period))
    if n_copies < 2:
        raise ValueError(f"duration_s={duration_s:g} holds {n_copies} chirp(s) of {chirp_s:g} s "
                         "(each with its pause): at least 2 are needed")
    amplitude = 0.1 if rms is None else float(rms) * np.sqrt(2)
    c = chirp_train(period=period, f1_hz=f_max_hz or 5.0, fs=fs, amplitude=amplitude,
                    duration_s=chirp_s, n_copies=n_copies, layout="jump-free")
    design.update(settings=dict(c.settings, seed=int(seed)), starts_s=c.starts_s.tolist(),
                  n_samples=len(c.u))
    return Excitation(c.t, c.u, design)


DESIGN_NUMBERS = ("fs", "period", "n_samples")  # top-level numbers every design holds
SETTINGS_KEYS = {"multisine": ("period", "duration_s", "f_max_hz", "rms", "fs", "lead_in_s", "odd",
                               "seed", "realisations", "periods", "detection_every"),
                 "chirp": ("period", "f1_hz", "fs", "amplitude", "duration_s", "n_copies", "layout",
                           "gap_s", "taper_s", "alternate_sign", "tail_s")}


def check_design(design, source="the design") -> dict:
    """``design`` if it is an excitation design as :meth:`Excitation.save` writes it, else
    FileError naming ``source`` (its file) and the field at fault."""
    if not isinstance(design, dict):
        raise FileError(source, f"an excitation design is a JSON object, got a "
                                f"{type(design).__name__} (vhop excite writes it)")
    if design.get("kind") not in EXCITATIONS:
        raise FileError(source, f"{design.get('kind')!r} must be one of {EXCITATIONS}: not an "
                                "excitation design (written by vhop excite)", "kind")
    for name in DESIGN_NUMBERS:
        value = design.get(name)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
            raise FileError(source, f"{value!r} must be a number > 0", name)
    if not float(design["n_samples"]).is_integer():
        raise FileError(source, f"{design['n_samples']!r} must be a whole number", "n_samples")
    settings = design.get("settings")
    if not isinstance(settings, dict):
        raise FileError(source, f"{settings!r} must be a JSON object of the design's settings",
                        "settings")
    missing = [k for k in SETTINGS_KEYS[design["kind"]] if k not in settings]
    if missing:
        raise FileError(source, f"a {design['kind']} design's settings lack {missing}", "settings")
    if design["kind"] == "multisine":
        windows = design.get("steady_windows_s")
        try:
            ok = len(windows) > 0 and all(len(w) == 2 and w[0] < w[1] for w in windows)
        except TypeError:
            ok = False
        if not ok:
            raise FileError(source, f"{windows!r} must be a list of [start_s, stop_s] pairs",
                            "steady_windows_s")
        if "steady_realisations" not in design:
            raise FileError(source, "missing", "steady_realisations")
    return design


def load_design(path) -> dict:
    """The design of an excitation: its ``.json`` sidecar (``path`` the sidecar or the
    samples' file beside it), checked by :func:`check_design`."""
    path = Path(path)
    side = path if path.suffix == ".json" else path.with_suffix(".json")
    if not side.exists():
        raise FileError(side, "no such design file: vhop excite writes it beside the samples")
    return check_design(read_json(side, "an excitation design (written by vhop excite)"), side)


def design_input(design: dict) -> np.ndarray:
    """The design's input samples, generated again from its settings."""
    s = design["settings"]
    if design["kind"] == "multisine":
        u = multisine(period=s["period"], duration_s=s["duration_s"], f_max_hz=s["f_max_hz"],
                      rms=s["rms"], fs=s["fs"], lead_in_s=s["lead_in_s"], odd=s["odd"],
                      seed=s["seed"], realisations=s["realisations"], periods=s["periods"],
                      detection_every=s["detection_every"], dense_hz=s.get("dense_hz"),
                      dense_fraction=s.get("dense_fraction", WIDE_DENSE_FRACTION),
                      shape=s.get("shape")).u
    else:
        u = chirp_train(period=s["period"], f1_hz=s["f1_hz"], fs=s["fs"], amplitude=s["amplitude"],
                        duration_s=s["duration_s"], n_copies=s["n_copies"], layout=s["layout"],
                        gap_s=s["gap_s"], taper_s=s["taper_s"], alternate_sign=s["alternate_sign"],
                        tail_s=s["tail_s"]).u
    if len(u) != design["n_samples"]:
        raise RecordError(f"the design's settings give {len(u)} samples, its file says "
                          f"{design['n_samples']}: written by another version ({design.get('version')})")
    return u


def input_lag(u_record, u_design) -> tuple:
    """``(lag, correlation)``: the lag (samples) at which ``u_record`` best matches
    ``u_design``, positive when the record starts late (its first sample is the design's
    sample ``lag``), and the normalised correlation there (-1..1)."""
    n = len(u_design) + len(u_record)
    nfft = 1 << int(np.ceil(np.log2(n)))
    xc = np.fft.irfft(np.fft.rfft(u_record, nfft) * np.conj(np.fft.rfft(u_design, nfft)), nfft)
    k = int(np.argmax(np.abs(xc)))
    corr = float(xc[k] / (np.linalg.norm(u_record) * np.linalg.norm(u_design)))
    return -(k if k < nfft // 2 else k - nfft), corr


def match_design(record: Record, design: dict) -> Record:
    """``record`` with the metadata of its ``design``, after checking it was made by it.

    The design's time 0 is the record's first sample. Refused (RecordError,
    one line naming what differs): another period or
    sample rate, a record shorter than the design, or an input that is not the
    design's from its first sample (a record that starts late or early, or
    whose input correlates below ``MIN_CORRELATION`` with the design's).
    """
    fs, T = design["fs"], design["period"]
    if abs(record.fs - fs) > 1e-6 * fs:
        raise RecordError(f"the record is sampled at {record.fs:.6g} Hz, its design at {fs:g} Hz")
    if abs(record.period - T) > 1e-9 * T:
        raise RecordError(f"the record's period is {record.period:g} s, its design's {T:g} s")
    n = design["n_samples"]
    if len(record.u) < n:
        raise RecordError(f"the record holds {len(record.u)} samples ({len(record.u) / fs:g} s), "
                          f"its design {n} ({n / fs:g} s): it must cover the whole design")
    u_d = design_input(design)
    u = record.u
    if record.missing is not None:
        # the dropped samples' input is the design's (their output stays unknown)
        late = np.flatnonzero(record.missing[n:])
        if late.size:
            raise RecordError(f"the record drops samples after its design's end, first at "
                              f"t={record.t[n + late[0]]:.6g} s: its input there is unknown")
        u = np.where(record.missing, np.concatenate([u_d, u[n:]]), u)
    u_r = u[:n] - np.mean(u[:n])
    lag, corr = input_lag(u_r, u_d)
    if lag and abs(corr) >= MIN_CORRELATION:
        raise RecordError(f"the record's input matches its design {abs(lag) / fs:g} s "
                          f"{'late' if lag > 0 else 'early'} ({lag:+d} samples): trim or pad the "
                          "record so that its first sample is the design's first")
    corr = float(np.dot(u_r, u_d) / (np.linalg.norm(u_r) * np.linalg.norm(u_d)))
    if corr < MIN_CORRELATION:
        raise RecordError(f"the record's input correlates {corr:.2f} with its design's (at least "
                          f"{MIN_CORRELATION} expected): it is not this design's record")
    meta = dict(record.metadata, design=design)
    steady = None
    if design["kind"] == "multisine":
        meta.update(multisine=design["settings"])
        # the design's time 0 is the record's first sample
        steady = SteadyWindows(design["steady_windows_s"],
                               design["steady_realisations"]).shifted(float(record.t[0]))
    else:
        meta.update(chirp=design["settings"])
    return Record(record.t, u, record.y, record.period, meta, steady, record.missing)
