"""Excitation files with their design, and records matched to them."""
import json

import numpy as np
import pytest

import ltp_reference as L
from estimation import Record, RecordError, estimate_htf
from estimation.excitation import design_input, load_design, make_excitation, match_design
from validation.cli import main

FS = 200.0  # T fs = 66 samples


@pytest.fixture(scope="module")
def design_files(tmp_path_factory):
    """A 60 s multisine for the test system written as CSV, and the test system's record."""
    d = tmp_path_factory.mktemp("excite")
    assert main(["excite", "--period", str(L.T), "--fs", str(FS), "--duration-s", "60",
                 "--f-max-hz", "3", "--periods", "2", "--out", str(d / "u.csv")]) == 0
    t, u = np.loadtxt(d / "u.csv", delimiter=",", skiprows=1).T
    y = L.simulate(t, u)
    np.savetxt(d / "rec.csv", np.c_[t, u, y], delimiter=",", header="t,u,y", comments="",
               fmt="%.17g")
    return d, t, u, y


def test_excite_writes_samples_and_their_whole_design(design_files):
    d, t, u, _ = design_files
    design = load_design(d / "u.json")
    assert design["kind"] == "multisine" and design["period"] == L.T and design["fs"] == FS
    assert design["n_samples"] == len(u) and t[1] - t[0] == pytest.approx(1 / FS)
    # the design regenerates its samples exactly (CSV written with 17 digits)
    np.testing.assert_array_equal(design_input(design), u)
    # its lines are where the input's power is: a block's DFT, excited lines against the rest
    a, b = (int(round(x * FS)) for x in design["steady_windows_s"][0])
    P = np.abs(np.fft.rfft(u[a:b])) ** 2
    lines, detect = np.array(design["lines"]), np.array(design["detection_lines"])
    assert P[lines].min() > 1e6 * np.delete(P, lines).max()
    assert len(detect) and P[detect].max() < 1e-20 * P[lines].min()
    assert len(design["steady_windows_s"]) == 2 and design["steady_realisations"] == [0, 0]
    assert design["settings"]["seed"] == 0 and "version" in design


@pytest.mark.parametrize("kw, message", [
    (dict(period=0.33, fs=1001.0, duration_s=440.0), "330.33 samples: it must be a whole number"),
    (dict(period=0.33, fs=1000.0, duration_s=440.0, f_max_hz=600.0), "below the Nyquist"),
    (dict(period=0.33, fs=1000.0, duration_s=15.0), "at least 4 are needed"),
])
def test_designs_the_input_cannot_serve_are_refused(kw, message):
    with pytest.raises(ValueError, match=message):
        make_excitation("multisine", **kw)


def test_chirp_excitation_refuses_a_duration_below_two_chirps():
    with pytest.raises(ValueError, match="holds 1 chirp"):
        make_excitation("chirp", period=0.33, fs=1000.0, duration_s=30.0)
    ex = make_excitation("chirp", period=0.33, fs=1000.0, duration_s=100.0)
    assert ex.design["settings"]["n_copies"] == 4 and len(ex.u) == ex.design["n_samples"]


def test_records_that_do_not_match_their_design_are_refused(design_files):
    d, t, u, y = design_files
    design = load_design(d / "u.json")
    n = int(0.25 * FS)
    late = Record(t, np.r_[u[n:], np.zeros(n)], y, L.T)
    with pytest.raises(RecordError, match=r"matches its design 0.25 s late \(\+50 samples\)"):
        match_design(late, design)
    with pytest.raises(RecordError, match="sampled at 100 Hz, its design at 200 Hz"):
        match_design(Record(t[::2], u[::2], y[::2], L.T), design)
    with pytest.raises(RecordError, match="it must cover the whole design"):
        match_design(Record(t[:-10], u[:-10], y[:-10], L.T), design)
    with pytest.raises(RecordError, match="correlates -1.00"):
        match_design(Record(t, -u, y, L.T), design)
    with pytest.raises(RecordError, match="period is 0.5 s, its design's 0.33 s"):
        match_design(Record(t, u, y, 0.5), design)
    # measured with input noise at SNR 12.5 it is still this design's record
    noisy = u + np.random.default_rng(0).normal(0, np.sqrt(np.mean(u ** 2) / 12.5), len(u))
    rec = match_design(Record(t + 5.0, noisy, y, L.T), design)
    # the design's time 0 is the record's first sample
    assert rec.kind == "steady"
    assert rec.steady.windows_s[0][0] == pytest.approx(design["steady_windows_s"][0][0] + 5)


def test_a_record_with_its_design_is_estimated_on_its_steady_blocks(design_files):
    d, t, u, y = design_files
    with_design = Record.load(d / "rec.csv", design=d / "u.json")
    assert with_design.period == L.T  # a CSV's period from its design
    kw = dict(alpha=1e-8, band_hz=3.5, floquet_multipliers=[np.exp(-L.A0 * L.T)])
    htf, info = estimate_htf(with_design, 5, **kw)
    assert info.n_windows == 2 and htf.lines is not None and "P >= 2" in info.separation
    # against the known HTF at the excited lines' frequencies, |k| <= 2 (noise-free: the
    # error is the truncation at n_h 5, measured 0.8e-4 to 6.8e-4 of the peak)
    design = load_design(d / "u.json")
    nu = 2 * np.pi * np.array(design["lines"]) / design["block_s"]
    for k in range(-2, 3):
        ref = L.htf_harmonic_balance(k, nu + k * L.WP)
        err = np.abs(htf.evaluate(k, nu + k * L.WP) - ref).max() / np.abs(ref).max()
        assert err < 2e-3, (k, err)
    # the same CSV without its design is a transient record, and still identifies
    plain, info_plain = estimate_htf(Record.load(d / "rec.csv", period=L.T), 5, **kw)
    assert info_plain.n_windows == 1 and plain.lines is None
    ref = L.htf_harmonic_balance(0, nu)
    assert np.abs(plain.evaluate(0, nu) - ref).max() < 2e-3 * np.abs(ref).max()  # measured 1.9e-4


def test_identify_with_design_on_the_command_line(design_files, capsys, tmp_path):
    d = design_files[0]
    assert main(["identify", "--data", str(d / "rec.csv"), "--design", str(d / "u.json"),
                 "--n-harmonics", "5", "--band-hz", "3.5", "--floquet-multipliers",
                 f"{np.exp(-L.A0 * L.T):.12f}", "--out", str(tmp_path / "h.npz"), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "noise from block-to-block differences" in out
    meta = json.loads(str(np.load(tmp_path / "h.npz")["metadata"]))
    assert meta["estimate"]["n_windows"] == 2
    with pytest.raises(SystemExit):
        main(["identify", "--design", str(d / "u.json"), "--out", str(tmp_path / "h.npz")])
    assert "--design goes with --data" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["excite", "--period", "0.33", "--fs", "1000", "--out", str(tmp_path / "u.txt")])
    assert "written as .csv or .npz" in capsys.readouterr().err
