"""The simulator's event loop in C, for models whose modes, guards and resets are affine.

``event_loop.c`` is compiled once per machine (:mod:`clibrary`) and called
through ``ctypes``. Without a compiler :func:`event_loop` returns None and
the simulator keeps its Python loop (same results, about 10 times slower).
"""
from __future__ import annotations

import ctypes
import functools
from pathlib import Path

import numpy as np
import scipy.linalg

from clibrary import load

SOURCE = Path(__file__).with_name("event_loop.c")
ZENO, EVENTS_FULL, BAD_SIZE = 1, 2, 3  # event_loop.c's statuses (0: done)
NA_MAX = 64  # state size limit of event_loop.c (n_x + 5)


@functools.cache  # clibrary.load's result is the process's: its function set up once
def event_loop():
    """The compiled ``event_loop`` (a ctypes function), or None where it cannot be built
    (warned once, with the compiler's reason)."""
    lib = load(SOURCE, "the simulator's compiled event loop",
               "the Python loop is used (same results, slower)")
    if lib is None:
        return None
    fn = lib.event_loop
    # arrays go as addresses (``a.ctypes.data``, each array's dtype checked where it is
    # made): a closed loop calls this once per sample, and ``data_as`` took 45 % of that
    p = ctypes.c_void_p
    fn.restype = ctypes.c_int
    fn.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int, p, p, p, p, p, p, p, p, p, p,
                   ctypes.c_int, ctypes.c_double, ctypes.c_double, ctypes.c_double,
                   ctypes.c_double, ctypes.c_int, p, p, ctypes.c_int, p, p, p, p, p, p]
    return fn


class CompiledLoop:
    """A model's matrices laid out for ``event_loop.c``.

    ``props``: the simulator's exact propagators (by mode name), each with
    ``E = expm(Abar h)``, ``Abar`` and its guard rows; ``resets``: ``(R, r)``
    of each transition's affine reset, by kind.
    """

    def __init__(self, model, props, resets):
        names = model.mode_names
        n = model.n_x
        self.model = model
        self.n = n
        self.E = np.ascontiguousarray([props[m].E for m in names], dtype=float)
        # Abar = D B D^-1 with B balanced: its Taylor series converges in a few terms
        balanced = [scipy.linalg.matrix_balance(props[m].Abar, permute=False, separate=True)
                    for m in names]
        self.B = np.ascontiguousarray([b for b, _ in balanced], dtype=float)
        self.scale = np.ascontiguousarray([sc for _, (sc, _) in balanced], dtype=float)
        self.norm = np.ascontiguousarray([np.max(np.sum(np.abs(b), axis=1)) for b in self.B])
        trs = list(model.transitions)
        self.kinds = [tr.kind for tr in trs]
        self.src = np.array([names.index(tr.source) for tr in trs], dtype=np.int32)
        self.dst = np.array([names.index(tr.target) for tr in trs], dtype=np.int32)
        self.L = np.ascontiguousarray([props[tr.source].guards[tr.kind] for tr in trs], dtype=float)
        self.R = np.ascontiguousarray([resets[tr.kind][0] for tr in trs], dtype=float)
        self.r = np.ascontiguousarray([resets[tr.kind][1] for tr in trs], dtype=float)
        # the model's arrays' addresses, fixed while this object holds them
        self._model_args = (self.E.ctypes.data, self.B.ctypes.data, self.scale.ctypes.data,
                            self.norm.ctypes.data, self.src.ctypes.data, self.dst.ctypes.data,
                            self.L.ctypes.data, self.R.ctypes.data, self.r.ctypes.data)

    def run(self, x0, mode_index: int, u, h: float, t0: float, max_events_per_period: int):
        """``(status, X, modes, events, k_stop)``: ``events`` a list of ``(kind, time,
        x_minus, x_plus)``; with status ZENO the samples up to ``k_stop`` are valid."""
        fn = event_loop()
        n_samples, n = len(u), self.n
        u = np.ascontiguousarray(u, dtype=float)
        X = np.empty((n_samples, n))
        X[0] = x0
        modes = np.empty(n_samples, dtype=np.int8)
        modes[0] = mode_index
        period = float(self.model.period)
        n_periods = (n_samples - 1) * h / period
        max_events = int(max_events_per_period * (np.ceil(n_periods) + 2))
        ev_t = np.empty(max_events)
        ev_q = np.empty(max_events, dtype=np.int32)
        ev_xm = np.empty((max_events, n))
        ev_xp = np.empty((max_events, n))
        counts = np.zeros(2, dtype=np.int32)  # events found, the last valid sample
        status = fn(n, len(self.E), len(self.kinds), *self._model_args, u.ctypes.data,
                    n_samples, h, t0, float(self.model.omega_p), period,
                    int(max_events_per_period), X.ctypes.data, modes.ctypes.data, max_events,
                    ev_t.ctypes.data, ev_q.ctypes.data, ev_xm.ctypes.data, ev_xp.ctypes.data,
                    counts.ctypes.data, counts[1:].ctypes.data)
        n_ev, k_stop = int(counts[0]), int(counts[1])
        if status in (EVENTS_FULL, BAD_SIZE):
            raise RuntimeError(f"event_loop.c returned status {status}")
        events = [(self.kinds[ev_q[e]], float(ev_t[e]), ev_xm[e].copy(), ev_xp[e].copy())
                  for e in range(n_ev)]
        return status, X, modes, events, k_stop
