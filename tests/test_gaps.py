"""Dropped samples (SPEC 13): a log with gaps, its time axis, and the estimate with the
missing outputs as unknowns, on the synthetic LTP system of ``ltp_reference``."""
import numpy as np
import pytest

import ltp_reference as L
import estimation.estimator as estimator
from estimation import Record, estimate_htf, multisine
from estimation.record import RecordError
from test_drift import g0_error

FS = 1000.0
NOISE = 2e-3


@pytest.fixture(scope="module")
def complete():
    ms = multisine(period=L.T, duration_s=120.0, f_max_hz=3.0, rms=1.0, fs=FS, lead_in_s=5.0)
    y = L.simulate(ms.t, ms.u) + np.random.default_rng(7).normal(0.0, NOISE, len(ms.t))
    return ms, y


def bursts(n, count=6, length=20, seed=3):
    """0.1 % of ``n`` samples dropped in ``count`` bursts of ``length``."""
    keep = np.ones(n, bool)
    for s in np.random.default_rng(seed).choice(np.arange(2000, n - 2000), count, replace=False):
        keep[s:s + length] = False
    return keep


def steady(ms):
    return {"steady_windows_s": ms.steady_windows_s, "steady_realisations": ms.steady_realisations}


def test_a_gapped_time_axis_is_put_on_its_grid():
    t = np.arange(20) / FS
    keep = np.r_[np.ones(5, bool), np.zeros(3, bool), np.ones(12, bool)]
    rec = Record(t[keep], np.arange(20.0)[keep], np.arange(20.0)[keep], 0.33)
    np.testing.assert_allclose(rec.t, t, atol=1e-15)
    np.testing.assert_array_equal(rec.missing, ~keep)
    assert rec.n_missing == 3 and rec.fs == pytest.approx(FS, rel=1e-12)
    assert np.all(np.isnan(rec.y[~keep])) and np.all(rec.y[keep] == np.arange(20.0)[keep])


def test_gaps_survive_a_save(tmp_path):
    t = np.arange(40) / FS
    keep = np.ones(40, bool)
    keep[10:14] = False
    rec = Record(t[keep], np.sin(t[keep]), np.cos(t[keep]), 0.33)
    back = Record.load(rec.save(tmp_path / "r.npz"))
    np.testing.assert_array_equal(back.missing, rec.missing)
    np.testing.assert_array_equal(back.y[keep], rec.y[keep])


def test_a_gap_longer_than_a_steady_block_is_refused():
    t = np.arange(3000) / FS
    keep = np.ones(3000, bool)
    keep[1200:2300] = False  # 1.1 s, the block is 1 s
    with pytest.raises(RecordError, match=r"a gap of 1.1 s at t=1.2 s is longer than a steady block"):
        Record(t[keep], np.zeros(keep.sum()), np.zeros(keep.sum()), 0.25,
               {"steady_windows_s": [[0.5, 1.5], [1.5, 2.5]]})


def test_an_unknown_input_at_the_gaps_is_refused(complete):
    ms, y = complete
    keep = bursts(len(ms.t))
    rec = Record(ms.t[keep], ms.u[keep], y[keep], L.T, steady(ms))
    with pytest.raises(RecordError, match="drops 120 samples and its input is unknown"):
        estimate_htf(rec, 9, floquet_multipliers=None)


def test_dropped_outputs_cost_little(complete, monkeypatch):
    # 0.5 % in 12 bursts of 50 ms: the smooth system's output is nearly straight over
    # 20 ms bursts, where bridging alone costs 1.5 % (the VHOP's: 2-2.7 times)
    ms, y = complete
    keep = bursts(len(ms.t), count=12, length=50)
    full = g0_error(estimate_htf(Record(ms.t, ms.u, y, L.T, steady(ms)), 9,
                                 floquet_multipliers=None)[0])
    gapped = Record(ms.t, ms.u, np.where(keep, y, np.nan), L.T, steady(ms), missing=~keep)
    htf, info = estimate_htf(gapped, 9, floquet_multipliers=None)
    assert info.missing_samples == [600]
    assert g0_error(htf) < 1.15 * full  # 0.99 measured
    # the gaps bridged by straight lines and left so (no unknowns): 1.43 times measured
    monkeypatch.setattr(estimator, "refill", lambda rec, missing, htf: rec)
    bridged = g0_error(estimate_htf(gapped, 9, floquet_multipliers=None)[0])
    assert bridged > 1.25 * full


def test_the_design_gives_the_input_at_the_gaps(tmp_path):
    from vhop_cli import main as vhop

    assert vhop(["excite", "--excitation", "multisine", "--period", "0.33", "--fs", "1000",
                 "--duration-s", "30", "--out", str(tmp_path / "u.csv")]) == 0
    t, u = np.loadtxt(tmp_path / "u.csv", delimiter=",", skiprows=1).T
    keep = bursts(len(t), count=5, length=10, seed=1)
    y = np.sin(2 * np.pi * t)
    np.savetxt(tmp_path / "rec.csv", np.c_[t, u, y][keep], delimiter=",", header="t,u,y",
               comments="", fmt="%.17g")
    rec = Record.load(tmp_path / "rec.csv", design=tmp_path / "u.json")
    assert rec.n_missing == 50 and rec.kind == "steady"
    np.testing.assert_allclose(rec.u, u, rtol=0, atol=1e-15)  # the design's where dropped
    assert np.all(np.isnan(rec.y[~keep]))  # the output is not invented
